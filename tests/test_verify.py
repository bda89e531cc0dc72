"""``advisor verify``: a job's trace against its declared schedule and the modes.

References: the screening core (``advisor.screen``) on the case as declared, or with the job's
period set to the one the trace runs at; the ideal lines a_n = (2/π) ΔP |sin(nπd)| / n of the
paper's Sec. III-D; and, for held-out traces of other shapes, the exact Fourier series of one
noiseless period of the wave (an FFT of 2^16 samples of that period), put through the two-area
gain of eq. (5). ieee39's ``frontier`` job: 100 000 H100 at bus 12 (η = 0.9), d = 0.8, declared
at T = 1/0.6 s; its grid-side swing is 100 000 · 600 W / 0.9 = 66.67 MW over an 11.11 MW floor.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from advisor import load_case, screen, verify
from advisor.case import case_from_dict, packaged_cases
from advisor.cli import app
from advisor.errors import CaseError
from advisor.grid import frequency_gain_hz_per_w
from advisor.synth import nvidia_smi_csv, synthesize
from advisor.telemetry import Trace
from tests import paper_reference as ref_paper

runner = CliRunner()
T_DECL, D = 1.6666667, 0.8
SWING, FLOOR = 100_000 * 600 / 0.9, 100_000 * 100 / 0.9  # grid side [W]


def write_trace(path, df: pd.DataFrame):
    df.to_csv(path, index=False)
    return path


def ieee39_with(**job) -> dict:
    """The packaged ieee39 case as data, with fields of its one job changed."""
    data = yaml.safe_load(packaged_cases()["ieee39"].read_text(encoding="utf-8"))
    data["jobs"][0].update(job)
    return data


def write_case(tmp_path, data: dict, name: str = "case.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_ideal_trace_at_the_declared_schedule_matches_the_screen(tmp_path):
    trace = write_trace(tmp_path / "t.csv", synthesize(T_DECL, D, SWING, FLOOR, 300, 20, seed=1))
    res = verify(trace, "ieee39", "frontier")
    assert res.conforms
    ref = screen("ieee39").jobs
    # the measured lines are the ideal ones, so the case's rule on them is the screen's (74.76
    # mHz at ζ = 0.03 by the line rule, Sec. IV-C), within the fit's accuracy
    assert res.modes["deviation_lines_mhz"].to_numpy() == pytest.approx(
        ref["deviation_mhz"].to_numpy(), rel=3e-3
    )
    # what the mode sees is every line together: the periodic steady peak of the ideal wave
    # (the Fourier series of tests/paper_reference.py), within 3 % (the meter samples an
    # ideal wave with instantaneous edges at 20 Hz: its harmonics above 10 Hz fold back).
    # The meter is in step (33.3 samples a period, the edges at three phases), so the record
    # proves no ramp and each edge may lie anywhere in its 50 ms between samples: a power with
    # these samples, every rise just before its first high sample and every fall just after
    # its last one, drives the ζ = 0.03 mode 1.121 times as hard as the edges at their
    # intervals' middles (lsim of both, measured when verify's in-step figure was made to
    # bound it; issue 15), 1.112 and 1.098 at ζ = 0.05 and 0.1. The upper figure must cover
    # it: 1.138 of the exact response measured, so the ceiling is 1.16 (1.10 before, when the
    # in-step figure was the samples' own and could be below such a power's response)
    for row, m in zip(res.modes.itertuples(), load_case("ieee39").modes, strict=True):
        exact = 1e3 * ref_paper.steady_peak_fourier_hz(T_DECL, D, 100_000, 0.6, m.damping_ratio)
        assert row.deviation_trace_mhz == pytest.approx(exact, rel=0.03)
        assert exact <= row.deviation_upper_mhz <= 1.16 * exact
    assert res.modes["declared_deviation_mhz"].to_numpy() == pytest.approx(
        ref["deviation_mhz"].to_numpy(), rel=1e-12
    )
    # 74.8, 44.9, 22.4 mHz by the rule; the ζ = 0.05 mode sees 45.5 mHz, but the power above
    # with the same samples drives it to 50.7 (1.112 times), over the 50 mHz limit: these
    # samples cannot prove it safe (it was "safe" before, an optimistic verdict in step)
    assert list(res.modes["verdict"]) == ["unsafe", "inconclusive", "safe"]
    assert not res.safe
    assert res.verdict == "conforms, unsafe"
    # 33.3 samples a period: the edges fall at three phases only, lines to 0.3 % of the first
    assert res.lines["amplitude_w"].to_numpy() == pytest.approx(
        res.lines["declared_w"].to_numpy(), abs=3e-3 * res.lines["declared_w"][0]
    )
    # the bound of any power in the declared envelope: (2/π) ΔP
    assert res.lines["bound_w"].to_numpy() == pytest.approx(2 / math.pi * SWING, rel=1e-12)


def test_nvidia_smi_node_trace_is_scaled_to_the_job_at_the_grid_side(tmp_path):
    # one 8-GPU node's board power (700 W compute, 100 W communication): scaled by
    # 100 000 / 8 and divided by η = 0.9 it is the job's grid-side wave
    board = synthesize(T_DECL, D, 600.0, 100.0, 300, 20, seed=2)
    path = tmp_path / "smi.csv"
    path.write_text(nvidia_smi_csv(board, 8, spread_w=2.0, seed=2))
    res = verify(path, "ieee39", "frontier")
    assert res.trace.gpus == 8
    assert res.scale == pytest.approx(100_000 / 8 / 0.9)
    assert res.estimate.mean_w == pytest.approx(8 * (100 + 0.8 * 600), rel=1e-3)
    # 33.3 samples a period: the edges fall at three phases only, lines to 0.3 % of the first
    assert res.lines["amplitude_w"].to_numpy() == pytest.approx(
        res.lines["declared_w"].to_numpy(), abs=3e-3 * res.lines["declared_w"][0]
    )
    # the bound of any power in the declared envelope: (2/π) ΔP
    assert res.lines["bound_w"].to_numpy() == pytest.approx(2 / math.pi * SWING, rel=1e-12)
    assert res.conforms


def test_a_job_at_another_period_fails_the_check_and_is_judged_on_its_real_lines(tmp_path):
    t_run = 2.4137
    trace = write_trace(tmp_path / "t.csv", synthesize(t_run, D, SWING, FLOOR, 300, 10, seed=3))
    res = verify(trace, "ieee39", "frontier")
    checks = res.checks.set_index("check")["passed"]
    assert not checks["period"]
    assert checks["duty"]
    assert checks["lines"]
    assert checks["swing"]
    # reference: the screen with the job declared at the period it runs at
    ref = screen(case_from_dict(ieee39_with(iteration_period_s=t_run))).jobs
    assert res.modes["deviation_lines_mhz"].to_numpy() == pytest.approx(
        ref["deviation_mhz"].to_numpy(), rel=3e-3
    )
    assert res.safe
    assert res.verdict == "does not conform, safe"


def test_more_power_than_declared_fails_the_lines_and_the_swing(tmp_path):
    # 1.8 times the swing: the fundamental (2/π) 1.8 ΔP sin(0.8π) = 1.06 (2/π) ΔP is over the
    # bound of any wave within the declared envelope
    trace = write_trace(
        tmp_path / "t.csv", synthesize(T_DECL, D, 1.8 * SWING, FLOOR, 300, 20, seed=4)
    )
    res = verify(trace, "ieee39", "frontier")
    checks = res.checks.set_index("check")["passed"]
    assert not checks["lines"]
    assert not checks["swing"]
    assert not checks["power level"]  # mean 11.1 + 0.8 * 120 MW over the 77.8 MW peak
    assert checks["period"]
    assert checks["duty"]


def test_jittered_trace_is_fitted_at_its_mean_period():
    # 1 % period jitter: the fit's period is the mean of the periods the record holds
    jitter, seed, duration = 0.01, 11, 600.0
    df = synthesize(T_DECL, D, SWING, FLOOR, duration, 20, jitter=jitter, seed=seed)
    rng = np.random.default_rng(seed)  # the generator's own draws
    periods = T_DECL * (1 + jitter * rng.standard_normal(int(duration / T_DECL) + 2))
    starts = np.concatenate([[0.0], np.cumsum(periods)])
    whole = periods[starts[1:] <= duration]
    res = verify(Trace(df.time_s.to_numpy(), df.power_w.to_numpy(), "jitter"), "ieee39", "frontier")
    assert res.estimate.period_s == pytest.approx(whole.mean(), rel=5e-4)
    assert res.conforms


def _exact_lines(wave, n_harm: int) -> np.ndarray:
    """Line amplitudes of one period of a wave sampled at 2^16 points: |2 X_n / M|."""
    spec = np.fft.rfft(wave)
    return 2 * np.abs(spec[1 : n_harm + 1]) / wave.size


def _reference_deviation_mhz(case_name: str, period_s: float, lines_w: np.ndarray) -> np.ndarray:
    """Per mode: the job's deviation under the line rule from given lines, eq. (5)."""
    case = load_case(case_name)
    e1, e2 = case.areas["new_england"].kinetic_energy_gws, case.areas["new_york"].kinetic_energy_gws
    b = e2 / (e1 + e2)
    e_eq = e1 * e2 / (e1 + e2) * 1e9
    n = np.arange(1, lines_w.size + 1)
    out = []
    for m in case.modes:
        g = frequency_gain_hz_per_w(n / period_s, m.frequency_hz, m.damping_ratio, e_eq, b, b)
        out.append(1e3 * float(np.max(g * lines_w)))
    return np.array(out)


def _three_level(t_s, period_s):
    """Forward pass at 70 % power for the first third of compute, backward at 100 %."""
    x = np.mod(t_s, period_s) / period_s
    return np.where(x < D / 3, 0.7, np.where(x < D, 1.0, 0.0))


def _unequal_ramps(t_s, period_s):
    """A trapezoid rising in 0.05 T and falling in 0.15 T (fast start, slow drain)."""
    x = np.mod(t_s, period_s) / period_s
    rise = np.clip(x / 0.05, 0, 1)
    fall = np.clip(1 - (x - D) / 0.15, 0, 1)
    return np.where(x < D, rise, fall)


@pytest.mark.parametrize("shape", [_three_level, _unequal_ramps], ids=["three-level", "ramps"])
@pytest.mark.parametrize("period_s", [2.1137, 3.3071])  # not in step with the meter
def test_held_out_shapes_through_the_command(tmp_path, shape, period_s):
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 400.0, 0.05)
    p = FLOOR + SWING * shape(t, period_s) + 0.3e6 * rng.standard_normal(t.size)
    path = write_trace(tmp_path / "h.csv", pd.DataFrame({"time_s": t, "power_mw": p / 1e6}))
    out = runner.invoke(
        app, ["verify", str(path), "--case", "ieee39", "--job", "frontier", "-f", "json"]
    )
    assert out.exit_code == 1  # it does not run at the declared 1.667 s
    got = json.loads(out.stdout)
    assert got["estimate"]["iteration_period_s"] == pytest.approx(period_s, rel=1e-4)
    one = SWING * shape(np.arange(2**16) / 2**16 * period_s, period_s)
    exact = _exact_lines(one, 10)
    lines = np.array([r["amplitude_w"] for r in got["lines"]])
    assert lines[:4] == pytest.approx(exact[:4], rel=0.01, abs=0.01 * exact[0])
    dev = np.array([r["deviation_lines_mhz"] for r in got["modes"]])
    assert dev == pytest.approx(_reference_deviation_mhz("ieee39", period_s, exact), rel=0.01)
    upper = np.array([r["deviation_upper_mhz"] for r in got["modes"]])
    assert np.all(upper >= dev)


def test_smoothed_trace_lines_follow_the_first_order_lag(tmp_path):
    tau = 0.1
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, smooth_s=tau, seed=6)
    res = verify(write_trace(tmp_path / "s.csv", df), "ieee39", "frontier")
    n = np.arange(1, 5)
    expected = res.lines["declared_w"].to_numpy()[:4] / np.abs(1 + 2j * math.pi * n * tau / T_DECL)
    assert res.lines["amplitude_w"].to_numpy()[:4] == pytest.approx(
        expected, rel=0.01, abs=2e-3 * expected[0]
    )
    # smoothing lowers the lines: the job passes the lines check, and its resonant deviation
    # falls by the lag's gain at the fundamental
    assert res.checks.set_index("check")["passed"]["lines"]
    lag = 1 / abs(1 + 2j * math.pi * tau / T_DECL)
    ref = screen("ieee39").jobs["deviation_mhz"].to_numpy()
    assert res.modes["deviation_mhz"].to_numpy()[0] == pytest.approx(lag * ref[0], rel=0.01)


def test_exit_codes_and_the_safe_conforming_job(tmp_path):
    case = write_case(tmp_path, ieee39_with(iteration_period_s=2.5))
    trace = write_trace(tmp_path / "t.csv", synthesize(2.5, D, SWING, FLOOR, 300, 10, seed=7))
    out = runner.invoke(app, ["verify", str(trace), "--case", str(case), "--job", "frontier"])
    assert out.exit_code == 0, out.stdout
    assert "conforms, safe" in out.stdout
    got = json.loads(
        runner.invoke(
            app, ["verify", str(trace), "--case", str(case), "--job", "frontier", "-f", "json"]
        ).stdout
    )
    assert got["verdict"] == "conforms, safe"
    # 10.08 mHz steady at T = 2.5 s (tests/test_simulate.py) is the sum of lines; the line rule
    # takes the largest, the fundamental
    assert all(r["verdict"] == "safe" for r in got["modes"] + got["fleet"])


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (
            lambda: synthesize(T_DECL, D, SWING, FLOOR, 300, 1, seed=1),
            "sample rate 1 Hz cannot resolve the 0.600 Hz mode",
        ),
        (lambda: synthesize(T_DECL, D, SWING, FLOOR, 5, 20, seed=1), "record too short"),
        (
            lambda: (lambda d: d[(d.time_s < 50) | (d.time_s > 150)])(
                synthesize(T_DECL, D, SWING, FLOOR, 300, 20, seed=1)
            ),
            "gaps cover 33 % of the record",
        ),
    ],
    ids=["coarse", "short", "gaps"],
)
def test_data_that_cannot_carry_a_verdict_exit_2(tmp_path, make, words):
    path = write_trace(tmp_path / "bad.csv", make())
    out = runner.invoke(app, ["verify", str(path), "--case", "ieee39", "--job", "frontier"])
    assert out.exit_code == 2
    assert words in out.stderr
    assert str(path) in out.stderr
    assert out.stdout == ""
    assert "Traceback" not in out.stderr


def test_unknown_job_and_too_many_gpus_are_bad_input(tmp_path):
    path = write_trace(tmp_path / "t.csv", synthesize(T_DECL, D, SWING, FLOOR, 100, 20))
    with pytest.raises(CaseError, match="no job of that name") as info:
        verify(path, "ieee39", "nobody")
    assert "nobody" in str(info.value)
    with pytest.raises(CaseError, match="more GPUs than job 'frontier' runs"):
        verify(path, "ieee39", "frontier", gpus_in_trace=200_000)


def test_nvidia_smi_query_with_a_missing_gpu_row_is_refused(tmp_path):
    board = synthesize(T_DECL, D, 600.0, 100.0, 30, 10)
    text = nvidia_smi_csv(board, 4).splitlines()
    del text[1 + 4 * 7 + 2]  # query 7 loses GPU 2
    path = tmp_path / "smi.csv"
    path.write_text("\n".join(text) + "\n")
    # query 7 is file lines 30-33 (the header is line 1, query k starts at line 2 + 4 k)
    with pytest.raises(
        CaseError, match="line 30: the query loop starting here holds 3 GPU readings where the "
    ):
        verify(path, "ieee39", "frontier")


def test_gaps_are_reported_in_the_result(tmp_path):
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, seed=8)
    df = df[(df.time_s < 100) | (df.time_s > 110)]
    res = verify(write_trace(tmp_path / "g.csv", df), "ieee39", "frontier")
    assert len(res.gaps_s) == 1
    assert res.gaps_s[0][0] < 100 < 110 < res.gaps_s[0][1] + 1e-9
    assert "10.1 s without samples" in res.notes[0]  # 100.00 to 110.00 s at 20 Hz
    assert res.conforms  # a 3 % gap leaves the fit enough data


TELEMETRY = packaged_cases()["ieee39"].parent / "telemetry"


@pytest.mark.parametrize(
    ("name", "verdict", "period_s"),
    [
        ("frontier-clean.csv", "does not conform, safe", 2.4137),
        ("frontier-field.csv", "does not conform, safe", 2.4137),
        ("frontier-node.csv", "conforms, unsafe", 1.6666667),
    ],
)
def test_shipped_example_traces(name, verdict, period_s):
    # the generator's parameters, from cases/telemetry/README.md
    out = runner.invoke(
        app,
        ["verify", str(TELEMETRY / name), "--case", "ieee39", "--job", "frontier", "-f", "json"],
    )
    assert out.exit_code == 1
    got = json.loads(out.stdout)
    assert got["verdict"] == verdict
    # 1 % period jitter over 124 periods: the mean period moves by about 0.1 %
    assert got["estimate"]["iteration_period_s"] == pytest.approx(period_s, rel=2e-3)
    assert got["estimate"]["duty"] == pytest.approx(D, abs=0.01)


def test_committed_verify_report_is_current():
    # reports/ieee39-verify-node.json is generated by reports/regenerate.sh
    path = Path(__file__).resolve().parents[1] / "reports" / "ieee39-verify-node.json"
    committed = json.loads(path.read_text())
    current = verify(TELEMETRY / "frontier-node.csv", "ieee39", "frontier").to_dict()
    assert committed["verdict"] == current["verdict"]
    for old, new in zip(committed["modes"], current["modes"], strict=True):
        assert new["deviation_mhz"] == pytest.approx(old["deviation_mhz"], rel=1e-9)
    assert [c["passed"] for c in committed["checks"]] == [c["passed"] for c in current["checks"]]


# ---- traces a fixed-phase fit, a meter or a slip could get wrong (review of issue 6) ----------
def _mode_peak_lsim_mhz(t, p, mode_index=0):
    """Independent reference: the ζ = 0.03 mode of ieee39 as a transfer function, driven by the
    trace through scipy.signal.lsim, peak after five time constants [mHz]."""
    from scipy.signal import lsim

    case = load_case("ieee39")
    e1 = case.areas["new_england"].kinetic_energy_gws * 1e9
    e2 = case.areas["new_york"].kinetic_energy_gws * 1e9
    b = e2 / (e1 + e2)
    e_eq = e1 * e2 / (e1 + e2)
    m = case.modes[mode_index]
    wk, z = 2 * math.pi * m.frequency_hz, m.damping_ratio
    k = b * b * 2 * math.pi * 60 / (2 * e_eq) / (2 * math.pi)  # Δf = k s/(s²+2ζωs+ω²) P
    _, y, _ = lsim(([k, 0.0], [1.0, 2 * z * wk, wk * wk]), p - p.mean(), t)
    settle = 5 / (z * wk)
    return 1e3 * float(np.abs(y[t >= settle]).max())


def test_phase_wander_is_judged_on_what_the_mode_sees():
    # 2 % period jitter spreads the lines: a fixed-phase fit understates them, the mode (which
    # remembers a few periods) does not
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, jitter=0.02, seed=1)
    t, p = df.time_s.to_numpy(), df.power_w.to_numpy()
    res = verify(Trace(t, p, "jitter"), "ieee39", "frontier")
    ref = _mode_peak_lsim_mhz(t, p)
    assert ref > 50.0  # over the limit
    row = res.modes.iloc[0]
    assert row["deviation_trace_mhz"] == pytest.approx(ref, rel=0.02)
    assert row["deviation_lines_mhz"] < ref  # the lines alone understate it
    assert row["deviation_upper_mhz"] >= ref
    assert row["verdict"] == "unsafe"
    assert row["margin_mhz"] <= 50.0 - row["deviation_mhz"]


def test_averaged_nvidia_smi_power_is_corrected(tmp_path):
    # Ampere and newer: power.draw is the mean over the last second (NVML); line n is scaled by
    # sinc(n f0 · 1 s): 0.50 at the fundamental, 0.16 at the second harmonic (hidden)
    board = synthesize(T_DECL, D, 600.0, 100.0, 120, 20, seed=2)
    path = tmp_path / "avg.csv"
    path.write_text(nvidia_smi_csv(board, 4, averaged=True))
    res = verify(path, "ieee39", "frontier")
    assert res.trace.averaging_s == 1.0
    lines = res.lines.set_index("harmonic")
    assert lines.loc[1, "amplitude_w"] == pytest.approx(lines.loc[1, "declared_w"], rel=0.02)
    assert not lines.loc[2, "seen"]
    assert res.modes.iloc[0]["verdict"] == "unsafe"  # 74.8 mHz, as the instant trace
    assert res.modes.iloc[0]["deviation_upper_mhz"] > 50.0


@pytest.mark.parametrize("period_s", [1.2, 1.3, 1.8, 2.4, 2.9])
def test_meters_in_step_with_the_wave_do_not_fail_an_ideal_job(tmp_path, period_s):
    case = write_case(tmp_path, ieee39_with(iteration_period_s=period_s))
    df = synthesize(period_s, D, SWING, FLOOR, 300, 20, seed=3)
    res = verify(write_trace(tmp_path / "t.csv", df), case, "frontier")
    assert res.conforms, res.checks.to_string()


@pytest.mark.parametrize("shape", [_three_level, _unequal_ramps], ids=["three-level", "ramps"])
def test_shapes_within_the_declared_envelope_pass_the_lines(tmp_path, shape):
    t = np.arange(0.0, 300.0, 0.05)
    p = FLOOR + SWING * shape(t, T_DECL)
    res = verify(Trace(t, p, "shape"), "ieee39", "frontier")
    assert res.checks.set_index("check")["passed"]["lines"]


def test_a_unit_slip_fails_the_power_level(tmp_path):
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, seed=4)
    path = tmp_path / "slip.csv"  # megawatts under a watt header
    pd.DataFrame({"time_s": df.time_s, "power_w": df.power_w / 1e6}).to_csv(path, index=False)
    out = runner.invoke(app, ["verify", str(path), "--case", "ieee39", "--job", "frontier"])
    assert out.exit_code == 1
    res = verify(path, "ieee39", "frontier")
    assert not res.checks.set_index("check")["passed"]["power level"]
    assert res.verdict.startswith("does not conform")


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: synthesize(0.4, D, SWING, FLOOR, 300, 20, seed=5), "outside the band"),
        (lambda: synthesize(25.0, D, SWING, FLOOR, 600, 20, seed=5), "repeats every 25.00 s"),
    ],
    ids=["too-fast", "too-slow"],
)
def test_traces_without_a_resolvable_period_exit_2(tmp_path, make, words):
    path = write_trace(tmp_path / "bad.csv", make())
    out = runner.invoke(app, ["verify", str(path), "--case", "ieee39", "--job", "frontier"])
    assert out.exit_code == 2, out.stdout
    assert words in out.stderr
    assert "Traceback" not in out.stderr


def test_empty_inf_and_aliased_traces_exit_2(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    inf = write_trace(tmp_path / "inf.csv", synthesize(T_DECL, D, SWING, FLOOR, 60, 20))
    text = inf.read_text().splitlines()
    text[10] = text[10].split(",")[0] + ",inf"
    inf.write_text("\n".join(text) + "\n")
    one = tmp_path / "h1.yaml"
    one.write_text(yaml.safe_dump(dict(ieee39_with(), harmonics=1)))
    slow = write_trace(tmp_path / "1hz.csv", synthesize(T_DECL, D, SWING, FLOOR, 300, 1.0))
    for path, case, words in [
        (empty, "ieee39", "the trace is empty"),
        (inf, "ieee39", "line 11: not a finite number"),
        (slow, str(one), "cannot resolve the 0.600 Hz mode"),
    ]:
        out = runner.invoke(app, ["verify", str(path), "--case", case, "--job", "frontier"])
        assert out.exit_code == 2, (path, out.stdout)
        assert words in out.stderr
        assert "Traceback" not in out.stderr


def test_gpus_in_trace_must_agree_with_the_nvidia_smi_trace(tmp_path):
    path = tmp_path / "smi.csv"
    path.write_text(nvidia_smi_csv(synthesize(T_DECL, D, 600.0, 100.0, 60, 20), 4))
    with pytest.raises(CaseError, match="lists 4 GPU"):
        verify(path, "ieee39", "frontier", gpus_in_trace=8)


def test_fleet_rows_are_those_the_job_reaches(tmp_path):
    # atlas sits in the north: the coastal mode does not reach it
    df = synthesize(3.9, 0.81, 60_000 * 600 / 0.92, 60_000 * 100 / 0.92, 300, 20, seed=6)
    res = verify(Trace(df.time_s.to_numpy(), df.power_w.to_numpy(), "atlas"), "fleet", "atlas")
    assert set(res.fleet["mode"]) == {"north-south"}


def test_fleet_rows_carry_the_trace_figure():
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, jitter=0.02, seed=1)
    data = ieee39_with()
    data["jobs"].append(dict(data["jobs"][0], name="second", gpus=20_000, iteration_period_s=2.5))
    res = verify(
        Trace(df.time_s.to_numpy(), df.power_w.to_numpy(), "j"), case_from_dict(data), "frontier"
    )
    # the fleet, with the job's trace as measured, never has more margin than the job alone
    for (_, m), (_, f) in zip(res.modes.iterrows(), res.fleet.iterrows(), strict=True):
        assert f["margin_mhz"] <= m["margin_mhz"] + 1e-9
    assert res.fleet.iloc[0]["verdict"] == "unsafe"


def test_dropped_samples_do_not_cut_the_trace_figure():
    df = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, jitter=0.02, missing=0.02, seed=2)
    res = verify(Trace(df.time_s.to_numpy(), df.power_w.to_numpy(), "m"), "ieee39", "frontier")
    assert res.modes["deviation_trace_mhz"].notna().all()


def test_an_averaging_meter_on_an_ideal_job_conforms(tmp_path):
    board = synthesize(2.5, D, 600.0, 100.0, 300, 20, seed=3)
    path = tmp_path / "avg.csv"
    path.write_text(nvidia_smi_csv(board, 4, averaged=True))
    case = write_case(tmp_path, ieee39_with(iteration_period_s=2.5))
    res = verify(path, case, "frontier")
    checks = res.checks.set_index("check")
    assert not checks.loc["duty", "checked"]  # the averaging smears the edges
    assert res.conforms
    # the meter's 1 s average is undone where its gain is at least 0.3 (sinc(0.6) = 0.50 at
    # the 0.6 Hz mode); the lines it hides (0.8, 1.2, 1.6, 2.0 Hz: |sinc| < 0.3) are added at
    # the declared model in the estimate and at the envelope's bound in the upper figure, each
    # at its worst phase, so both stand above the mode's periodic steady peak of the job (the
    # Fourier series, tests/paper_reference.py); the verdict is given where they prove it
    for row, m in zip(res.modes.itertuples(), load_case(case).modes, strict=True):
        exact = 1e3 * ref_paper.steady_peak_fourier_hz(2.5, D, 100_000, 0.6, m.damping_ratio)
        assert exact <= row.deviation_trace_mhz <= row.deviation_upper_mhz
        assert row.deviation_upper_mhz <= row.deviation_bound_mhz
    assert (
        res.modes["verdict"]
        == np.where(res.modes["deviation_upper_mhz"] <= 50, "safe", "inconclusive")
    ).all()


def test_a_steady_trace_is_judged_on_what_the_mode_sees_not_on_the_rule(tmp_path):
    # T = 3.4 s: the case's line rule counts the largest line only; the mode sees every line
    # together (the Fourier series of the ideal wave, tests/paper_reference.py), and the
    # verdict rests on that
    case = write_case(tmp_path, ieee39_with(iteration_period_s=3.4))
    screened = screen(load_case(case)).jobs["deviation_mhz"].to_numpy()
    df = synthesize(3.4, D, SWING, FLOOR, 300, 20, seed=4)
    res = verify(write_trace(tmp_path / "t.csv", df), case, "frontier")
    assert res.modes["deviation_lines_mhz"].to_numpy() == pytest.approx(screened, rel=5e-3)
    zetas = [m.damping_ratio for m in load_case(case).modes]
    exact = np.array(
        [1e3 * ref_paper.steady_peak_fourier_hz(3.4, D, 100_000, 0.6, z) for z in zetas]
    )
    assert np.all(exact > screened)  # the premise: every line together is more than the largest
    assert res.modes["deviation_trace_mhz"].to_numpy() == pytest.approx(exact, rel=0.02)
    up = res.modes["deviation_upper_mhz"].to_numpy()
    assert np.all((up >= exact) & (up <= 1.10 * exact))
    expected = np.where(up <= 50.0, "safe", np.where(exact > 50.0, "unsafe", "inconclusive"))
    assert list(res.modes["verdict"]) == list(expected)


def test_a_wave_whose_second_harmonic_is_strongest(tmp_path):
    # a dip in the middle of the compute phase makes line 2 stronger than line 1: the fit
    # must still find the period, not half of it
    t = np.arange(0.0, 300.0, 0.05)
    x = np.mod(t, T_DECL) / T_DECL
    shape = np.where((x < D) & ~((x > 0.35) & (x < 0.45)), 1.0, 0.0)
    m = np.arange(4096) / 4096
    one = np.where((m < D) & ~((m > 0.35) & (m < 0.45)), 1.0, 0.0)
    lines = np.abs(np.fft.rfft(one))
    assert lines[2] > 2.5 * lines[1]  # the premise: line 2 is 2.76 times line 1
    res = verify(Trace(t, FLOOR + SWING * shape, "dip"), "ieee39", "frontier")
    assert res.estimate.period_s == pytest.approx(T_DECL, rel=1e-3)


@pytest.mark.parametrize("smoothed", [True, False])
def test_a_trace_without_a_period_is_judged_on_what_it_does_to_the_modes(tmp_path, smoothed):
    # a power smoothing profile whose 400 ms hysteresis outlasts the 0.333 s communication
    # phase holds the power at TDP (advisor.smoothing: the floor bridges it): the trace is flat,
    # no period to fit. It conforms to a job declaring that profile, not to a plain square wave;
    # either way the modes see only the meter's noise (0.1 % of the peak): safe
    profile = {"floor_percent": 50.0, "ramp_up_w_per_s": 1e5, "ramp_down_w_per_s": 1e5}
    job = {"power_smoothing": {**profile, "ramp_down_hysteresis_ms": 400.0}}
    case = write_case(tmp_path, ieee39_with(**job) if smoothed else ieee39_with())
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 300.0, 0.05)
    peak = 100_000 * 700 / 0.9
    p = peak * (1 + 1e-3 * rng.standard_normal(t.size))
    res = verify(Trace(t, p, "flat"), case, "frontier")
    assert any("no periodic component" in n for n in res.notes)
    checks = res.checks.set_index("check")
    assert not checks.loc["period", "checked"]
    assert bool(checks.loc["periodic component", "passed"]) is smoothed
    assert res.conforms is smoothed
    # the response to white noise of σ through the mode is far under the limit: under 5 % of
    # it, most of that the allowance for the unknown start (e^-6 of the envelope's response)
    assert (res.modes["deviation_upper_mhz"] < 2.5).all()
    assert res.safe


@pytest.mark.parametrize(
    "power_w",
    [np.full(6000, 5e7), 5e7 + 1e6 * np.random.default_rng(0).standard_normal(6000)],
    ids=["constant", "noise"],
)
def test_a_trace_without_a_period_is_a_partial_verdict_not_a_refusal(tmp_path, power_w):
    # issue 15, item 3: a constant or noise-only power has no period to check, but what it does
    # to the modes can be taken from it; the declared square wave is not what it shows
    path = write_trace(
        tmp_path / "flat.csv", pd.DataFrame({"time_s": np.arange(0, 300, 0.05), "power_w": power_w})
    )
    out = runner.invoke(app, ["verify", str(path), "--case", "ieee39", "--job", "frontier"])
    assert out.exit_code == 1, out.stderr
    assert "does not conform" in out.stdout
    assert "no periodic component" in out.stdout


def test_the_envelope_bound_takes_the_wider_of_the_declared_swing_and_the_samples_range():
    # a spike of half the swing for one sample each period leaves the levels (medians) and the
    # checks alone, but the power then spans 1.5 ΔP: the bound ΔP/2 ∫|h| grows by 1.5
    t = np.arange(0.0, 300.0, 0.05)
    ideal = synthesize(T_DECL, D, SWING, FLOOR, 300, 20, seed=1).power_w.to_numpy()
    spiky = ideal.copy()
    spiky[::33] = FLOOR + 1.5 * SWING
    base = verify(Trace(t, ideal, "ideal"), "ieee39", "frontier")
    res = verify(Trace(t, spiky, "spiky"), "ieee39", "frontier")
    assert res.checks.set_index("check").loc[["power level", "swing"], "passed"].all()
    ratio = res.modes["deviation_bound_mhz"] / base.modes["deviation_bound_mhz"]
    assert ratio.to_numpy() == pytest.approx(1.5, rel=1e-9)


def test_an_averaging_meter_does_not_cap_a_swing_it_cannot_check(tmp_path):
    # a fresh-eyes review: boards swinging 100-800 W against a declared 700 W TDP, written as
    # power.draw (a 1 s average), duty 0.5. The swing is not checked on an averaged trace, so the
    # envelope bound (declared swing) must not cap the figure: the mode sees the 700 W swing, the
    # Fourier series of tests/paper_reference.py at 100 000 x 700/600 of its 600 W GPUs
    board = synthesize(T_DECL, 0.5, 700.0, 100.0, 300, 20, seed=3)
    path = tmp_path / "avg.csv"
    path.write_text(nvidia_smi_csv(board, 4, averaged=True))
    case = write_case(tmp_path, ieee39_with(duty=0.5))
    res = verify(path, case, "frontier")
    assert not res.checks.set_index("check").loc["swing", "checked"]
    for row, m in zip(res.modes.itertuples(), load_case(case).modes, strict=True):
        n_equiv = 100_000 * 700 / 600
        exact = 1e3 * ref_paper.steady_peak_fourier_hz(T_DECL, 0.5, n_equiv, 0.6, m.damping_ratio)
        assert row.deviation_upper_mhz >= exact
