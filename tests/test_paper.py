"""The paper's case study, figure by figure, to the digits it prints.

Source: C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
Clusters" (``../shared/paper/resonance-criterion.tex``). Each test names the table, equation or
passage it checks. Paper figures are rounded; each check rounds our exact value the same way
(``round(x, -2)`` for "66 900", one decimal for "74.8 mHz", ...).

The screen runs on the packaged ``ieee39`` case (Table II data; three modes at ζ = 0.03, 0.05,
0.10; a 100 000-GPU H100 job at bus 12, d = 0.8, on resonance). Where a figure is for another
schedule (d = 0.5, T = 2.0 s, T = 2.5 s) the same case is re-screened with that schedule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from advisor import load_case, screen
from advisor.case import case_from_dict
from advisor.coefficients import Study
from advisor.criterion import n_star, n_star_min, resonant_floors_gpus
from advisor.forcing import (
    floor_power_w,
    harmonic_amplitude_w,
    peak_power_w,
    swing_per_gpu_w,
    swing_power_w,
)
from advisor.grid import (
    crossing_time_s,
    equivalent_energy_j,
    group_participation,
    threshold_angle_rad,
    tie_line_swing_w,
    time_constant_s,
)

ZETAS = (0.03, 0.05, 0.10)
F_K = 0.60  # Table II [Hz]
E1, E2 = 28.27e9, 50.0e9  # Table II [J]


def ieee39_with_job(**job) -> dict:
    """The packaged ieee39 case as data, with the job's fields overridden."""
    data = load_case("ieee39").model_dump()
    data["jobs"][0].update(job)
    return data


@pytest.fixture(scope="module")
def ieee39():
    return screen("ieee39")


def rows_by_zeta(result):
    jobs = result.jobs.set_index("mode")
    return {z: jobs.loc[f"inter-area-z{z:.2f}"] for z in ZETAS}


# ---- Table I and Sec. II: forcing -------------------------------------------------------------
def test_table1_per_gpu_swing_and_fundamental():
    dp = float(swing_per_gpu_w(700.0, 100.0, 0.9))
    assert round(dp) == 667  # "each H100 contributes a 667 W grid-side swing"
    assert round(float(harmonic_amplitude_w(1, 0.8, dp))) == 249  # a = 249 W at d = 0.8


def test_table1_cluster_swing_fundamental_peak_floor():
    n = 100_000
    assert round(float(swing_power_w(n, 700, 100, 0.9)) / 1e6, 1) == 66.7  # ΔP [MW]
    dp = float(swing_power_w(n, 700, 100, 0.9))
    assert round(float(harmonic_amplitude_w(1, 0.8, dp)) / 1e6, 1) == 24.9  # ΔP1 [MW]
    assert round(float(peak_power_w(n, 700, 0.9)) / 1e6, 1) == 77.8  # Sec. IV-A peak
    assert round(float(floor_power_w(n, 100, 0.9)) / 1e6, 1) == 11.1  # idle-phase floor


def test_sec2_efficiency_range_shifts_bound_by_at_most_6_percent():
    # "an η_PS anywhere in 0.85-0.95 shifts the bound by no more than 6 %"
    def floor(eta):
        data = load_case("ieee39").model_dump()
        data["sites"]["bus12"]["efficiency"] = eta
        return screen(case_from_dict(data)).jobs.loc[0, "n_star_min"]

    base = floor(0.9)
    shifts = [abs(floor(eta) / base - 1) for eta in (0.85, 0.95)]
    assert max(shifts) < 0.06
    assert round(max(shifts), 3) == 0.056  # 1 - 0.85/0.9: N* ∝ η through 1/a


def test_sec3d_second_harmonic_is_081_of_fundamental_and_fifth_vanishes():
    a = harmonic_amplitude_w(np.arange(1, 6), 0.8, 1.0)
    assert round(a[1] / a[0], 2) == 0.81
    assert a[4] == 0.0  # sin(4π) = 0: exactly absent, not round-off


# ---- Table II: two-area parameters ------------------------------------------------------------
def test_table2_equivalent_energy_participation_quality_factor():
    assert round(float(equivalent_energy_j(E1, E2)) / 1e9, 2) == 18.06
    assert round(float(group_participation(E1, E2)), 3) == 0.639
    # Q_k = 1/(2ζ_k) is the resonant gain of the tie-line swing per unit injection
    q = [float(tie_line_swing_w(F_K, F_K, z, 1.0, 1.0)) for z in ZETAS]
    assert [round(x, 1) for x in q] == [16.7, 10.0, 5.0]


# ---- Table III and Sec. IV-B/C: floors, deviations, bands ------------------------------------
def test_table3_resonant_floor(ieee39):
    rows = rows_by_zeta(ieee39)
    printed = {0.03: 66_900, 0.05: 111_500, 0.10: 222_900}
    for z, n in printed.items():
        assert round(rows[z]["n_star_min"], -2) == n
        # the job is on resonance, so its fundamental N* is the floor too
        assert rows[z]["n_star"] == pytest.approx(rows[z]["n_star_min"], rel=1e-9)


def test_sec4c_floor_at_even_duty():
    # "a communication-heavy job at d = 0.5 tightens every floor by 1/sin(0.8π) = 1.70,
    #  to 39 300 GPUs at light damping"
    res = screen(case_from_dict(ieee39_with_job(duty=0.5)))
    rows = rows_by_zeta(res)
    at_08 = rows_by_zeta(screen("ieee39"))
    for z in ZETAS:
        assert round(at_08[z]["n_star_min"] / rows[z]["n_star_min"], 2) == 1.70
    assert round(rows[0.03]["n_star_min"], -2) == 39_300
    # Sec. IV-D: at d = 0.5 both ζ = 0.03 and 0.05 exceed the threshold at 100 000 GPUs
    assert [rows[z]["verdict"] for z in ZETAS] == ["unsafe", "unsafe", "safe"]


def test_table3_resonant_deviation(ieee39):
    rows = rows_by_zeta(ieee39)
    assert [round(rows[z]["deviation_mhz"], 1) for z in ZETAS] == [74.8, 44.9, 22.4]
    # "Only the lightly damped case violates the 50 mHz threshold"
    assert [rows[z]["verdict"] for z in ZETAS] == ["unsafe", "safe", "safe"]


def test_table3_danger_bands(ieee39):
    rows = rows_by_zeta(ieee39)
    bands = rows[0.03]["danger_bands"]
    # rule: line, so the band list holds the fundamental band and the second-harmonic band
    assert len(bands) == 2
    lo, hi = bands[0]
    assert (round(lo, 2), round(hi, 2)) == (1.61, 1.72)
    assert round(hi - lo, 2) == 0.11  # Table III width
    assert bands[0][0] < 1 / F_K < bands[0][1]
    # ζ = 0.05 and 0.10: "no fundamental band", and "no secondary band exists"
    assert rows[0.05]["danger_bands"] == []
    assert rows[0.10]["danger_bands"] == []


def test_sec4c_second_harmonic_band(ieee39):
    lo, hi = rows_by_zeta(ieee39)[0.03]["danger_bands"][1]
    assert (round(lo, 2), round(hi, 2)) == (3.27, 3.40)
    assert lo < 2 / F_K < hi  # around 2 T_k


def test_sec4c_harmonic_floors():
    # secondary notches at 2T_k, 3T_k, 4T_k with floors 1.24, 1.85 and 4 × N*_min; the fifth
    # harmonic vanishes at d = 0.8 (no constraint: an infinite floor, never a huge number)
    study = Study.from_case(load_case("ieee39"))
    floors = resonant_floors_gpus(study)[0, 0, 0]  # ζ = 0.03, area 1, the job
    ratios = floors / floors[0]
    assert [round(r, 2) for r in ratios[1:4]] == [1.24, 1.85, 4.0]
    assert math.isinf(floors[4])
    # the secondary notches of the harmonic-extended N* sit at 2T_k = 3.3 s, 3T_k = 5.0 s and
    # 4T_k = 6.7 s: find the local minima of the line-rule N*(T) on a fine scan
    periods = np.linspace(2.5, 7.5, 50_001)
    _, c = study.coefficients(iteration_period_s=periods[:, None, None, None])
    n_star_t = 0.05 / c[:, 0, 0, 0].max(axis=-1)
    interior = (n_star_t[1:-1] < n_star_t[:-2]) & (n_star_t[1:-1] < n_star_t[2:])
    notches = periods[1:-1][interior]
    assert [round(t, 1) for t in notches] == [3.3, 5.0, 6.7]
    assert notches == pytest.approx([2 / F_K, 3 / F_K, 4 / F_K], abs=1e-4)


def test_sec4c_release_at_2s():
    # "at T_iter = 2.0 s the fundamental criterion allows 423 500 GPUs at ζ = 0.05". Eq. (8)
    # with the Table I/II data gives 423 617, which rounds to 423 600, not 423 500: the paper's
    # figure is 0.03 % lower. Rounded inputs do not explain it either way (a = 249 W gives
    # 424 407, B = 0.639 gives 423 371), so we hold the formula and accept the printed figure
    # to 5e-4.
    res = screen(case_from_dict(ieee39_with_job(iteration_period_s=2.0)))
    n = rows_by_zeta(res)[0.05]["n_star"]
    assert round(n) == 423_617
    assert n == pytest.approx(423_500, rel=5e-4)

    # the rounded-input alternatives, from eq. (8) written out
    def eq8(a, b, fc=0.5, z=0.05):
        e = E1 * E2 / (E1 + E2)
        radical = math.hypot(F_K**2 - fc**2, 2 * z * F_K * fc)
        return 4 * math.pi * e * 0.05 * radical / (b * b * 60 * fc * a)

    a_exact = (2 / math.pi) * 600 * math.sin(0.8 * math.pi) / 0.9
    b = E2 / (E1 + E2)
    assert round(eq8(a_exact, b)) == 423_617
    assert round(eq8(249.0, b)) == 424_407
    assert round(eq8(a_exact, 0.639)) == 423_371


def test_sec4c_cluster_scale():
    # "a 66 900-GPU cluster sits exactly at the ζ = 0.03 floor, while a 50 000-GPU cluster
    #  clears all three damping levels at this duty"
    at_floor = rows_by_zeta(screen(case_from_dict(ieee39_with_job(gpus=66_876))))
    assert at_floor[0.03]["verdict"] == "safe"
    assert round(at_floor[0.03]["deviation_mhz"], 1) == 50.0
    small = rows_by_zeta(screen(case_from_dict(ieee39_with_job(gpus=50_000))))
    assert all(small[z]["verdict"] == "safe" for z in ZETAS)
    assert all(small[z]["danger_bands"] == [] for z in ZETAS)


# ---- Sec. IV-D: tie line, off resonance, build-up ----------------------------------------------
def test_sec4d_tie_line_at_resonance(ieee39):
    rows = rows_by_zeta(ieee39)
    assert round(rows[0.03]["tie_line_mw"]) == 266
    assert round(rows[0.05]["tie_line_mw"]) == 159


def test_sec4d_off_resonance_25s():
    # "At T_iter = 2.5 s the fundamental falls to 5.4 mHz and the tie-line swing to 29 MW;
    #  the second harmonic lands at 0.8 Hz and contributes an additional 6.2 mHz"
    study = Study.from_case(case_from_dict(ieee39_with_job(iteration_period_s=2.5)))
    f, c = study.coefficients()
    line_mhz = c[0, 0, 0] * 100_000 * 1e3
    assert round(line_mhz[0], 1) == 5.4
    assert round(f[0, 0, 0, 1], 2) == 0.80
    assert round(line_mhz[1], 1) == 6.2
    assert round(line_mhz[0] + line_mhz[1], 1) == 11.6  # the "arithmetic sum" of Sec. IV-D
    res = screen(case_from_dict(ieee39_with_job(iteration_period_s=2.5)))
    assert round(rows_by_zeta(res)[0.03]["tie_line_mw"]) == 29


def test_sec4d_time_constant_and_crossing(ieee39):
    assert round(float(time_constant_s(F_K, 0.03)), 1) == 8.8
    row = rows_by_zeta(ieee39)[0.03]
    assert round(row["crossing_time_s"], 1) == 9.8
    # "within six iterations"
    assert row["crossing_time_s"] / row["iteration_period_s"] < 6
    # no crossing where the steady amplitude stays within the limit
    assert math.isinf(rows_by_zeta(ieee39)[0.05]["crossing_time_s"])
    # eq. (7) directly, from the rounded figures: 8.84 ln(74.8/24.8)
    assert round(float(crossing_time_s(0.0748, 0.05, F_K, 0.03)), 1) == 9.8


def test_sec3d_three_time_constants_span_8_to_27_s():
    spans = [3 * float(time_constant_s(F_K, z)) for z in (0.10, 0.03)]
    assert [round(s) for s in spans] == [8, 27]


def test_sec3d_threshold_angle():
    # |δ| = Δf_max / (B f_c) = 0.050 / (0.639 × 0.60) = 0.130 rad
    b = float(group_participation(E1, E2))
    assert round(float(threshold_angle_rad(0.050, b, F_K)), 3) == 0.130


def test_sec3b_damping_ratio_scales_floor():
    # "A mode with ζ = 0.03 restricts the cluster 3.3× harder than the same mode at ζ = 0.10"
    b, e = float(group_participation(E1, E2)), float(equivalent_energy_j(E1, E2))
    floors = [float(n_star_min(F_K, z, e, b, b, 249.46, 0.05)) for z in (0.03, 0.10)]
    assert round(floors[1] / floors[0], 1) == 3.3


def test_eq8_closed_form_matches_screen(ieee39):
    # eq. (8) written out, with the case's numbers: the screen must agree to round-off
    b, e = float(group_participation(E1, E2)), float(equivalent_energy_j(E1, E2))
    a = float(harmonic_amplitude_w(1, 0.8, swing_per_gpu_w(700, 100, 0.9)))
    fc = 1 / 1.6666667
    for z, row in rows_by_zeta(ieee39).items():
        radical = math.sqrt((F_K**2 - fc**2) ** 2 + (2 * z * F_K * fc) ** 2)
        expected = 4 * math.pi * e * 0.05 * radical / (b * b * 60 * fc * a)
        assert row["n_star"] == pytest.approx(expected, rel=1e-12)
        assert float(n_star(fc, F_K, z, e, b, b, a, 0.05)) == pytest.approx(expected, rel=1e-12)
