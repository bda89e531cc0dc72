"""Grid model: modal gain, participation, tie line, build-up."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from advisor.grid import (
    ModalGrid,
    angle_amplitude_rad,
    crossing_time_s,
    frequency_gain_hz_per_w,
    synchronizing_coefficient_w_per_rad,
    tie_line_swing_w,
    time_constant_s,
)

positive = st.floats(0.05, 5.0)
zeta = st.floats(0.005, 0.5)


def three_area_grid() -> ModalGrid:
    return ModalGrid.from_groups(
        {"a": 10e9, "b": 30e9, "c": 20e9, "d": 5e9},
        [("m1", 0.3, 0.05, ["a"], ["b", "c"]), ("m2", 0.7, 0.08, ["d"], ["b"])],
    )


def test_participation_from_group_energies():
    g = three_area_grid()
    # mode m1: group 1 = {a} (10 GW s), group 2 = {b, c} (50 GW s)
    assert g.participation[0].tolist() == pytest.approx([50 / 60, -10 / 60, -10 / 60, 0.0])
    assert g.equivalent_energy_j[0] == pytest.approx(10e9 * 50e9 / 60e9)
    # mode m2 does not reach a or c: b = 0 exactly
    assert g.participation[1, 0] == 0.0
    assert g.participation[1, 2] == 0.0


def test_area_outside_mode_has_zero_gain():
    g = three_area_grid()
    gain = g.gain_hz_per_w(np.array([0.3, 0.7]), injection_area=0, observed_area=3)
    assert np.all(gain[1] == 0.0)  # m2 does not reach area a
    assert np.all(gain[0] == 0.0)  # m1 does not reach area d


@given(positive, zeta, st.floats(1e9, 1e11), st.floats(0.01, 0.99))
def test_resonance_gives_eq6(fk, z, e_eq, b):
    # at f = f_k the radical is exactly 2ζ f_k² and eq. (5) becomes eq. (6)
    g = float(frequency_gain_hz_per_w(fk, fk, z, e_eq, b, b, 60.0))
    assert g == pytest.approx(b * b * 60.0 / (8 * math.pi * e_eq * z * fk), rel=1e-13)


@given(positive, positive, zeta)
def test_tie_line_equals_ts_times_angle(f, fk, z):
    # T_s |δ| computed the long way (paper Sec. III-A) equals the closed form
    e_eq, b, p = 18e9, 0.64, 25e6
    ts = synchronizing_coefficient_w_per_rad(fk, e_eq)
    delta = angle_amplitude_rad(f, fk, z, e_eq, b, p)
    assert float(ts * delta) == pytest.approx(float(tie_line_swing_w(f, fk, z, b, p)), rel=1e-12)


@given(positive, zeta)
def test_tie_line_at_resonance_is_q_b_p(fk, z):
    assert float(tie_line_swing_w(fk, fk, z, 0.6, 1.0)) == pytest.approx(0.6 / (2 * z), rel=1e-12)


@given(positive, positive, zeta)
def test_frequency_is_b_times_relative_speed(f, fk, z):
    # Δf_o = |b_o| f |δ| (centre-of-inertia decomposition, Sec. III-A)
    e_eq, b_in, b_obs, p = 18e9, 0.64, -0.36, 25e6
    df = float(frequency_gain_hz_per_w(f, fk, z, e_eq, b_in, b_obs) * p)
    delta = float(angle_amplitude_rad(f, fk, z, e_eq, b_in, p))
    assert df == pytest.approx(abs(b_obs) * f * delta, rel=1e-12)


def test_crossing_time():
    tau = float(time_constant_s(0.6, 0.03))
    assert float(crossing_time_s(0.1, 0.05, 0.6, 0.03)) == pytest.approx(tau * math.log(2))
    assert math.isinf(float(crossing_time_s(0.05, 0.05, 0.6, 0.03)))  # reaches it only at t = ∞
    assert math.isinf(float(crossing_time_s(0.0, 0.05, 0.6, 0.03)))
