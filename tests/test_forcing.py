"""Forcing model: the square-wave lines a_n(d) and their exact edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from advisor.forcing import (
    GPU_CATALOGUE,
    harmonic_amplitude_w,
    harmonic_orders,
    sin_n_pi_d,
    swing_per_gpu_w,
)


def test_h100_in_catalogue_as_in_table1():
    assert (GPU_CATALOGUE["H100"].tdp_w, GPU_CATALOGUE["H100"].idle_w) == (700.0, 100.0)


def test_even_duty_has_only_odd_harmonics():
    n = harmonic_orders(10)
    a = harmonic_amplitude_w(n, 0.5, 1.0)
    assert np.all(a[1::2] == 0.0)  # exactly zero, not 1e-17
    # odd harmonics fall as 1/n at d = 0.5 (sin(nπ/2) = ±1)
    assert np.allclose(a[0::2] * n[0::2], 2 / np.pi, rtol=1e-15)


@pytest.mark.parametrize(
    ("duty", "vanished"),
    [(0.8, [5, 10]), (0.25, [4, 8]), (0.1, [10]), (0.6, [5, 10]), (0.3, [10])],
)
def test_vanished_harmonics_are_exactly_absent(duty, vanished):
    n = harmonic_orders(10)
    s = sin_n_pi_d(n, duty)
    assert sorted(n[s == 0.0].tolist()) == vanished
    assert np.all(s[s != 0] > 1e-3)


def test_sin_n_pi_d_is_accurate_at_large_orders():
    # the reduction keeps |sin(nπd)| accurate where sin(π·n·d) at a large argument would not
    n = np.arange(1, 1001)
    expected = np.abs(np.sin(np.pi * np.mod(n * 0.37, 2.0)))
    assert np.allclose(sin_n_pi_d(n, 0.37), expected, atol=1e-12)


@given(st.floats(0.01, 0.99), st.integers(1, 50))
def test_amplitude_formula(duty, n):
    # a_n(d) = (2/π)(P_TDP - P_idle)|sin(nπd)|/(n η), paper Sec. III-D
    a = float(harmonic_amplitude_w(n, duty, swing_per_gpu_w(700.0, 100.0, 0.9)))
    expected = (2 / np.pi) * 600.0 * abs(np.sin(n * np.pi * duty)) / (n * 0.9)
    assert a == pytest.approx(expected, rel=1e-9, abs=1e-9)


@given(st.floats(0.01, 0.99))
def test_fundamental_peaks_at_even_duty(duty):
    assert harmonic_amplitude_w(1, duty, 1.0) <= harmonic_amplitude_w(1, 0.5, 1.0)


def test_swing_rejects_unphysical_inputs():
    with pytest.raises(ValueError, match="idle_w"):
        swing_per_gpu_w(100.0, 200.0, 0.9)
    with pytest.raises(ValueError, match="efficiency"):
        swing_per_gpu_w(700.0, 100.0, 1.2)
    with pytest.raises(ValueError, match="harmonics"):
        harmonic_orders(0)
