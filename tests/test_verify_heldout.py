"""Held-out jittered traces against the exact modal response of the power that made them.

Issue 15, item 1: the figure a verify verdict rests on must not be optimistic, and must count all
the power in the mode's band, not only the iteration's lines. The traces here are written by this
file, not by :mod:`advisor.synth`: each iteration's period drawn around the mean (a phase walk),
linear ramps at every edge, white meter noise, a meter clock started at a random phase, 600 s.

Reference (shares no code with the package): the paper's two-area swing equation, eq. (3)-(5),
as the transfer function of area 1's frequency deviation to a power injection in area 1,

    Δf_1(s) = b² f_s / (2 E_eq) · s / (s² + 2ζω_k s + ω_k²) · P(s),   b = E_2 / (E_1 + E_2),

(its magnitude at s = jω is eq. (5)), driven by the *noise-free continuous* piecewise-linear power
with scipy's ``lsim`` on a 5 ms grid (a tenth of the ramps), from ten modal time constants before
the record (the job ran before the meter started), and its largest magnitude over the record.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pandas as pd
import pytest
from scipy import signal

from advisor.case import case_from_dict
from advisor.modal_trace import trace_mode_peaks
from advisor.verify import verify
from tests.conftest import E1_GWS, E2_GWS, two_area_data

FS_HZ = 60.0
E1_J, E2_J = E1_GWS * 1e9, E2_GWS * 1e9
B = E2_J / (E1_J + E2_J)
E_EQ_J = E1_J * E2_J / (E1_J + E2_J)
N_GPU, TDP_W, IDLE_W, ETA = 100_000, 700.0, 100.0, 0.9
SWING_W = N_GPU * (TDP_W - IDLE_W) / ETA
FLOOR_W = N_GPU * IDLE_W / ETA
DUTY = 0.8
F_K = 0.6
DURATION_S = 600.0


def _wave(period_s, jitter, ramp_s, start_s, end_s, rng):
    """Breakpoints of the level (0 or 1): every period drawn around the mean, ramps at edges."""
    times, levels = [], []
    t = start_s - rng.uniform(0.0, period_s)
    rises = []
    while t < end_s + 2 * period_s:
        this = period_s * (1.0 + jitter * rng.standard_normal())
        rises.append(t)
        times += [t, t + ramp_s, t + DUTY * this, t + DUTY * this + ramp_s]
        levels += [0.0, 1.0, 1.0, 0.0]
        t += this
    return np.array(times), np.array(levels), np.array(rises)


def _exact_mhz(times, levels, zeta, start_s, grid_s=5e-3, telegraph=None):
    """Largest |Δf_1| over [0, DURATION_S] of the noise-free power (module doc) [mHz]."""
    grid = np.arange(start_s, DURATION_S, grid_s)
    p = SWING_W * np.interp(grid, times, levels)
    if telegraph is not None:
        p = p + telegraph(grid)
    wk = 2 * math.pi * F_K
    k = B * B * FS_HZ / (2 * E_EQ_J)
    _, y, _ = signal.lsim(([k, 0.0], [1.0, 2 * zeta * wk, wk * wk]), p - p.mean(), grid - start_s)
    return 1e3 * float(np.abs(y[grid >= 0.0]).max())


def _telegraph(flips_per_s, amplitude, start_s, seed):
    """Random telegraph power: ``amplitude`` times the swing, its sign flipping at Poisson
    instants, ``flips_per_s`` on average (spectrum flat to about flips_per_s / π, then 1/f²)."""
    rng = np.random.default_rng(seed + 1000)
    span = DURATION_S - start_s + 1.0
    flips = start_s + np.cumsum(rng.exponential(1.0 / flips_per_s, int(2 * span * flips_per_s)))
    return lambda at: amplitude * SWING_W * (np.searchsorted(flips, at) % 2 - 0.5)


def _record(period_s, jitter, rate_hz, zeta, seed, noise=0.01, ramp_s=0.05, telegraph=None):
    """The held-out wave and its samples: ``(times, levels, rises, warm, t, p, extra)``, the
    wave's breakpoints (levels 0 or 1) and rises [s], the warm-up before the record [s], the
    meter's instants [s] and readings [W], and the telegraph power (a function of time [W]) or
    None; the random draws in the order :func:`_held_out` has always made them."""
    rng = np.random.default_rng(seed)
    warm = 10.0 / (zeta * 2 * math.pi * F_K)
    times, levels, rises = _wave(period_s, jitter, ramp_s, -warm, DURATION_S, rng)
    extra = _telegraph(*telegraph, -warm, seed) if telegraph else None
    step = 1.0 / rate_hz
    t = np.arange(0.0, DURATION_S - step, step) + rng.uniform(0.0, step)
    p = FLOOR_W + SWING_W * np.interp(t, times, levels)
    if extra is not None:
        p = p + extra(t)
    p = p + noise * SWING_W * rng.standard_normal(t.size)
    return times, levels, rises, warm, t, p, extra


def _judge(t, p, period_s, zeta, rule="line"):
    """verify's result for the readings ``p`` [W] at instants ``t`` [s] of the held-out job."""
    data = two_area_data(rule=rule)
    data["modes"][0].update(frequency_hz=F_K, damping_ratio=zeta)
    data["jobs"][0].update(iteration_period_s=period_s, duty=DUTY)
    csv = io.StringIO(pd.DataFrame({"time_s": t, "power_w": p}).to_csv(index=False))
    return verify(csv, case_from_dict(data), "job")


def _held_out(period_s, jitter, rate_hz, zeta, seed, rule="line", noise=0.01, ramp_s=0.05,
              telegraph=None):  # fmt: skip
    """A held-out trace judged by verify: ``(result, exact response [mHz], mean period [s])``;
    ``telegraph`` = (flips per second, amplitude over the swing) adds random telegraph power,
    part of the power the mode sees; edges of less than 0.02 s are simulated on a 1 ms grid."""
    times, levels, rises, warm, t, p, extra = _record(
        period_s, jitter, rate_hz, zeta, seed, noise, ramp_s, telegraph
    )
    exact = _exact_mhz(times, levels, zeta, -warm, 1e-3 if ramp_s < 0.02 else 5e-3, extra)
    res = _judge(t, p, period_s, zeta, rule)
    inside = rises[(rises >= t[0]) & (rises <= t[-1])]
    true_period = float(np.diff(inside).mean())  # the record's own mean period
    return res, exact, true_period


# (period, jitter, damping, most the upper figure may be over the exact one): in a danger band
# (T = 1/f_k), at its edge, off resonance, slow. The goal is 1.10, met in every case at
# 20 Hz (measured 1.010-1.071; off resonance, T = 2.5 s, a 12 mHz response, 1.071: it was 1.168
# while the aliases' allowance carried the continuum near the Nyquist frequency to the
# frequencies that fold onto the mode as 1/f^2; the edges' ramps the record proves,
# modal_trace.ramp_time_s, now bound how fast it falls). At 10 Hz (AT_10_HZ below) the record
# proves no ramp for the samples' own figure, and where the edges walk over the sampling
# phases the wave rebuilt from its edges gives the figure (modal_trace, "the edges' figure"):
# 1.033-1.116 but off resonance, 1.399 at T = 2.5 s (tests/test_verify_information_limit.py:
# powers with the same samples reach 1.30 of the exact response there).
CASES = [
    (1 / 0.6, 0.00, 0.03, 1.10),
    (1 / 0.6, 0.02, 0.03, 1.10),
    (1 / 0.6, 0.03, 0.10, 1.10),
    (1.75, 0.02, 0.03, 1.10),
    (1.75, 0.03, 0.10, 1.10),
    (2.5, 0.02, 0.03, 1.10),
    (3.31, 0.01, 0.05, 1.10),
    (5.0, 0.03, 0.03, 1.10),
]


@pytest.mark.parametrize(
    ("period_s", "jitter", "zeta", "most", "rule"),
    [(*c, "line") for c in CASES] + [(*CASES[1], "envelope"), (*CASES[6], "envelope")],
)
def test_the_figure_of_a_held_out_trace_is_not_optimistic(period_s, jitter, zeta, most, rule):
    """The verdict's figure is what the mode sees whatever the case's rule (module doc)."""
    res, exact, true_period = _held_out(period_s, jitter, 20.0, zeta, seed=7, rule=rule)
    row = res.modes.iloc[0]
    # the goal: the verdict's figure between 1.00 and 1.10 of the exact response
    assert exact <= row.deviation_upper_mhz <= most * exact
    assert row.deviation_mhz == pytest.approx(exact, rel=0.05)
    # the declared-schedule checks stay on the trace: duty within 0.02, period within 0.2 %
    assert res.estimate.duty == pytest.approx(DUTY, abs=0.02)
    period = res.checks.set_index("check").loc["period", "measured"]
    assert period == pytest.approx(true_period, rel=2e-3)


def test_the_lines_alone_understate_a_wandering_trace():
    """The premise of issue 15: at 2 % jitter in a danger band the rule on the fitted lines is
    well below what the mode sees (0.83 measured), and the verdict does not rest on it."""
    res, exact, _ = _held_out(1 / 0.6, 0.02, 20.0, 0.03, seed=7)
    row = res.modes.iloc[0]
    assert row.deviation_lines_mhz < 0.9 * exact
    assert row.deviation_upper_mhz >= exact
    assert row.verdict == "unsafe"  # 76.9 mHz against 50


def test_a_10_hz_meter_gives_a_partial_verdict_that_is_not_optimistic():
    """Issue 15, item 3: 10 harmonics of a 1.667 s job at 10 Hz (harmonics 9 and 10 at 5.4
    and 6 Hz are above the 5 Hz Nyquist frequency) were refused; now they are reported as not
    measured, bounded in the upper figure, and the rest is checked."""
    res, exact, _ = _held_out(1 / 0.6, 0.02, 10.0, 0.03, seed=3)
    assert list(res.lines["seen"]) == [True] * 8 + [False] * 2
    row = res.modes.iloc[0]
    assert row.deviation_upper_mhz >= exact
    assert row.deviation_mhz == pytest.approx(exact, rel=0.05)
    checks = res.checks.set_index("check")
    assert checks.loc["duty", "passed"]
    assert "harmonic(s) 9, 10 not measured" in checks.loc["lines", "detail"]
    assert any("Nyquist" in n for n in res.notes)


# The cases of CASES at 10 Hz with the most the upper figure may be over the exact one there.
# About half the edges have no sample on their 0.05 s ramps, and powers with those edges
# anywhere in their intervals give the same samples (tests/test_verify_information_limit.py);
# the figure is not optimistic for any of them, so it stands at least as high as the largest
# of their responses: on these records 1.073, 1.049, 1.055, 1.094 of the exact response in and
# beside the band, 1.30 off resonance (T = 2.5 s), 1.02 slow; the figure's own knowledge of
# the ramp and the noise (from the record) adds 1-8 % to that (benchmarks/bench_verify_10hz.py).
# The 1.10 is then out of reach in and beside the band and off resonance (the powers
# with the same samples there are 1.08-1.43 apart from largest to smallest): the ceilings are
# what the figure measures, with a margin. Four in the default run, four in the slow one.
AT_10_HZ = [
    pytest.param(*CASES[0][:3], 1.10, marks=pytest.mark.slow),
    pytest.param(*CASES[1][:3], 1.15),
    pytest.param(*CASES[2][:3], 1.15, marks=pytest.mark.slow),
    pytest.param(*CASES[3][:3], 1.15, marks=pytest.mark.slow),
    pytest.param(*CASES[4][:3], 1.15),
    pytest.param(*CASES[5][:3], 1.50),
    pytest.param(*CASES[6][:3], 1.10, marks=pytest.mark.slow),
    pytest.param(*CASES[7][:3], 1.10),
]


@pytest.mark.parametrize(("period_s", "jitter", "zeta", "most"), AT_10_HZ)
def test_at_10_hz_the_figure_is_within_its_ceiling_and_not_optimistic(period_s, jitter, zeta, most):
    """At 10 Hz the ramps are half a sample and the record proves none for the samples' own
    figure (1.04-1.30 of the exact response over the eight cases with it). Where the edges walk
    over the sampling phases (every case with jitter here) the wave rebuilt from its edges gives
    the figure (modal_trace, "the edges' figure"), each edge without a sample on its ramp at
    its worst place in its interval: measured 1.105, 1.088, 1.097, 1.116 in and beside the
    band, 1.034 at T = 3.31 s, 1.033 at T = 5 s, 1.399 at T = 2.5 s (2σ of those edges'
    places instead gave 1.051, 1.077, 1.027, 1.092, 1.031, 1.025, 1.235, below the largest
    response of a power with the same samples in five cases: comment above); without jitter
    (T = 1/f_k) the samples' own, 1.056 (the unseen lines by the edges' kernel). The central
    figure, those edges at their intervals' middles, 0.981-1.061 of the exact response."""
    res, exact, _ = _held_out(period_s, jitter, 10.0, zeta, seed=11)
    row = res.modes.iloc[0]
    assert exact <= row.deviation_upper_mhz <= most * exact
    assert 0.95 * exact <= row.deviation_mhz <= 1.07 * exact


def _board_w(times, levels, at_s):
    """One H100's board power at instants ``at_s``: 100 W idle, 700 W computing [W]."""
    return IDLE_W + (TDP_W - IDLE_W) * np.interp(at_s, times, levels)


def test_a_held_out_trace_in_nvidia_smi_form_is_not_optimistic(tmp_path):
    """The same held-out power written as nvidia-smi writes it without an ``index`` column
    (``--query-gpu=timestamp,name,power.draw.instant --format=csv -lms 50``, one row per GPU,
    each with its own stamp 3 ms after the last; values as "700.00 W"), four GPUs of the job's
    100 000: read, grouped into query loops, scaled to the job at the grid side, judged."""
    rng = np.random.default_rng(21)
    zeta, period_s = 0.03, 1.75
    warm = 10.0 / (zeta * 2 * math.pi * F_K)
    times, levels, _ = _wave(period_s, 0.02, 0.05, -warm, DURATION_S, rng)
    exact = _exact_mhz(times, levels, zeta, -warm)
    start = pd.Timestamp("2024-05-01 12:00:00")
    rows = ["timestamp, name, power.draw.instant [W]"]
    for k in range(int(DURATION_S / 0.05) - 1):
        for g in range(4):
            at = 0.05 * k + 0.003 * g + 0.001 * (k % 3)
            w = _board_w(times, levels, at) + rng.normal(0.0, 3.0)
            stamp = (start + pd.Timedelta(seconds=at)).strftime("%Y/%m/%d %H:%M:%S.%f")[:-3]
            rows.append(f"{stamp}, NVIDIA H100 80GB HBM3, {w:.2f} W")
    path = tmp_path / "node.csv"
    path.write_text("\n".join(rows) + "\n")
    data = two_area_data()
    data["modes"][0].update(frequency_hz=F_K, damping_ratio=zeta)
    data["jobs"][0].update(iteration_period_s=period_s, duty=DUTY)
    res = verify(path, case_from_dict(data), "job")
    assert res.gpus_in_trace == 4
    row = res.modes.iloc[0]
    assert exact <= row.deviation_upper_mhz <= 1.10 * exact
    assert row.deviation_mhz == pytest.approx(exact, rel=0.05)
    assert res.estimate.duty == pytest.approx(DUTY, abs=0.02)


def test_a_held_out_trace_in_dcgmi_dmon_form_is_not_optimistic(tmp_path):
    """As ``dcgmi dmon -e 157 -d 100`` prints it (DCGM's dcgmi-dmon page: ``#Entity`` and ``ID``
    header lines, then ``GPU n`` rows of fixed-width fields; 157 is ``POWINST``, the
    instantaneous power in W; no time stamps, the interval given): two GPUs at 10 Hz."""
    rng = np.random.default_rng(22)
    zeta, period_s = 0.05, 3.31
    warm = 10.0 / (zeta * 2 * math.pi * F_K)
    times, levels, _ = _wave(period_s, 0.02, 0.05, -warm, DURATION_S, rng)
    exact = _exact_mhz(times, levels, zeta, -warm)
    lines = []
    for k in range(int(DURATION_S / 0.1) - 1):
        if k % 20 == 0:
            lines += ["#Entity   POWINST", "ID        W"]
        for g in range(2):
            w = _board_w(times, levels, 0.1 * k) + rng.normal(0.0, 3.0)
            lines.append(f"GPU {g:<6}{w:<11.3f}".rstrip())
    path = tmp_path / "dmon.txt"
    path.write_text("\n".join(lines) + "\n")
    data = two_area_data()
    data["modes"][0].update(frequency_hz=F_K, damping_ratio=zeta)
    data["jobs"][0].update(iteration_period_s=period_s, duty=DUTY)
    from advisor.meters import ReadOptions

    res = verify(path, case_from_dict(data), "job", reading=ReadOptions(interval_ms=100))
    assert res.gpus_in_trace == 2
    row = res.modes.iloc[0]
    assert row.deviation_upper_mhz >= exact  # 10 Hz: never optimistic (module doc)
    assert row.deviation_mhz == pytest.approx(exact, rel=0.05)


@pytest.mark.parametrize(
    ("duration_s", "zeta", "rate_hz"), [(60.0, 0.005, 20.0), (60.0, 0.01, 7.3)]
)
def test_a_short_record_of_a_lightly_damped_mode_is_not_optimistic(duration_s, zeta, rate_hz):
    """A fresh-eyes review: a record of a few time constants (τ = 53 s at ζ = 0.005) showed the
    mode below its steady state when the warm-up repeated a period rounded to whole samples
    (0.746 of the exact response at 20 Hz, a verdict of safe at 58 mHz). The warm-up now
    repeats the exact period, and a stretch shorter than six time constants gives no figure of
    its own: the verdict then rests on the lines, every one at its worst phase."""
    global DURATION_S
    saved, DURATION_S = DURATION_S, duration_s
    try:
        res, exact, _ = _held_out(1 / 0.6, 0.0, rate_hz, zeta, seed=5)
    finally:
        DURATION_S = saved
    row = res.modes.iloc[0]
    assert row.deviation_upper_mhz >= exact


# Traces whose unseen spectrum is as bad as the aliases' allowance lets it be (issue 15, item 1):
# (period, jitter, meter [Hz], damping, ramp [s], white noise over the swing, telegraph, seed).
HARD = [
    # (a) an ideal square wave (edges of 5 ms: a tenth of the meter's interval or less): its
    # continuum falls as 1/f² to the folding frequencies, no ramp to prove anything faster
    # (5 s each: the exact response on a 1 ms grid; in the slow run)
    pytest.param(2.5, 0.02, 20.0, 0.03, 0.005, 0.01, None, 7, marks=pytest.mark.slow),
    pytest.param(2.5, 0.02, 10.0, 0.03, 0.005, 0.01, None, 7, marks=pytest.mark.slow),
    # (b) white meter noise of 10 % of the swing: the noise term is most of the disturbance
    (2.5, 0.02, 20.0, 0.03, 0.05, 0.10, None, 7),
    # (c) random telegraph power of 30 % of the swing flipping 40 times a second: flat to about
    # 13 Hz, past the 10 Hz Nyquist frequency (real power, in the exact response too)
    (2.5, 0.02, 20.0, 0.03, 0.05, 0.01, (40.0, 0.30), 7),
]


@pytest.mark.parametrize(
    ("period_s", "jitter", "rate_hz", "zeta", "ramp_s", "noise", "telegraph", "seed"), HARD
)
def test_a_trace_the_record_cannot_see_through_is_not_optimistic(
    period_s, jitter, rate_hz, zeta, ramp_s, noise, telegraph, seed
):
    """Off resonance (T = 2.5 s, the case where aliases weigh most against the response), the
    verdict's figure stays above the exact response of the power (telegraph included, meter
    noise not) when nothing proves the spectrum falls faster than 1/f² (module doc). Measured
    1.49-1.56, and 1.22 for the ideal square at 20 Hz (the ideal squares' edges walk over the
    sampling phases: the edges' figure, 1.22 and 1.49; tests/test_modal_trace.py checks its
    allowance over clock phases). The peak alone cannot catch a short allowance here: the
    disturbance raises the largest magnitude over 600 s (the central figure 1.08-1.23 of the
    exact response; 1.14-1.27 with the samples' whole disturbance term seeded to zero), so the
    next test checks the allowance itself against what the samples get wrong."""
    res, exact, _ = _held_out(
        period_s, jitter, rate_hz, zeta, seed, noise=noise, ramp_s=ramp_s, telegraph=telegraph
    )
    assert res.modes.iloc[0].deviation_upper_mhz >= exact


def _sampling_error_ws(period_s, jitter, rate_hz, zeta, ramp_s, noise, telegraph, seed):
    """What the samples get wrong of the mode's response, and what the allowance allows.

    The response of the band-limited signal the samples define (their DFT times the speed
    transfer s/(s² + 2ζω_k s + ω_k²), circular over the record) less the exact response of the
    continuous noise-free power (lsim, warmed up ten time constants), both per unit forcing
    gain, over the record after twenty time constants (the circular start gone): its standard
    deviation is what the disturbance term of the upper figure stands for (aliases, noise).
    Returns ``(true_std, allowed_std)`` [W s], the latter
    :attr:`advisor.modal_trace.TracePeaks.disturbance_std` of the same samples.
    """
    rng = np.random.default_rng(seed)
    wk = 2 * math.pi * F_K
    warm = 10.0 / (zeta * wk)
    times, levels, _ = _wave(period_s, jitter, ramp_s, -warm, DURATION_S, rng)
    extra = _telegraph(*telegraph, -warm, seed) if telegraph else (lambda at: 0.0 * at)
    grid = np.arange(-warm, DURATION_S, 1e-3 if ramp_s < 0.02 else 5e-3)
    power = SWING_W * np.interp(grid, times, levels) + extra(grid)
    _, y, _ = signal.lsim(([1.0, 0.0], [1.0, 2 * zeta * wk, wk * wk]), power - power.mean(),
                          grid + warm)  # fmt: skip
    step = 1.0 / rate_hz
    t = np.arange(0.0, DURATION_S - step, step) + rng.uniform(0.0, step)
    p = FLOOR_W + SWING_W * np.interp(t, times, levels) + extra(t)
    p = p + noise * SWING_W * rng.standard_normal(t.size)
    w = 2 * math.pi * np.fft.rfftfreq(t.size, step)
    sampled = np.fft.irfft(
        1j * w / (wk * wk - w * w + 2j * zeta * wk * w) * np.fft.rfft(p - p.mean()), n=t.size
    )
    late = t > 20.0 / (zeta * wk)
    error = sampled[late] - np.interp(t[late], grid, y)
    allowed = trace_mode_peaks(t, p, [F_K], [zeta], period_s, SWING_W).disturbance_std[0]
    return float(np.std(error)), float(allowed)


# and traces whose ramps the record proves (0.042 and 0.048 s of 0.05 s, 0.094 s of 0.1 s): the
# allowance then falls as the ramps make the spectrum fall (module doc)
PROVEN = [
    (2.5, 0.02, 20.0, 0.03, 0.05, 0.01, None, 7),
    (2.5, 0.02, 20.0, 0.03, 0.10, 0.01, None, 7),
    (1 / 0.6, 0.02, 20.0, 0.03, 0.05, 0.01, None, 7),
]


@pytest.mark.parametrize(
    ("period_s", "jitter", "rate_hz", "zeta", "ramp_s", "noise", "telegraph", "seed"),
    HARD + PROVEN,
)
def test_the_disturbance_allowed_covers_what_the_samples_get_wrong(
    period_s, jitter, rate_hz, zeta, ramp_s, noise, telegraph, seed
):
    """The upper figure's 2σ term stands for the difference between the sampled and the true
    response (module doc of :mod:`advisor.modal_trace`): its σ is at least that difference's
    standard deviation, measured. Tolerance 0.8: the measured σ over ~420 s of a response with
    τ = 8.8 s has a standard error of about 7 % (the variance of a narrow-band process measured
    over D has a relative error of about sqrt(τ/D)). Measured: 1.35 and 0.94 for the ideal
    squares (at 10 Hz the 1/f² law carried from 4.2 Hz, where the jitter's skirts are still
    flat), 1.11 for the white noise, 1.61 for the telegraph power, 1.80, 1.18 and 2.06 with the
    ramps proven. Seeded bugs it catches: the aliases' allowance zero (ideal squares 0.21 and
    0.17), the noise term zero (white noise 0.32; telegraph power 0.00, white in its samples,
    all of it in the noise term), a ramp of 0.05 s taken without evidence (ideal squares 0.50
    and 0.51)."""
    true_std, allowed_std = _sampling_error_ws(
        period_s, jitter, rate_hz, zeta, ramp_s, noise, telegraph, seed
    )
    assert allowed_std >= 0.8 * true_std
