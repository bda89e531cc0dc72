"""``advisor.modal_trace``: the envelope bound, the transfer, the crossings.

References: numerical quadrature of the impulse response written out here; eq. (5) of the paper
(``tests/paper_reference.py``); a bang-bang input at resonance simulated with scipy's ``lsim``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import integrate, signal
from scipy.linalg import block_diag

from advisor.modal_trace import (
    EdgeModel,
    _unseen_bound,
    edge_error_var,
    edge_location_range,
    edge_model,
    envelope_bound_s,
    level_crossings,
    ramp_time_s,
    speed_transfer_s,
)
from tests import paper_reference as ref


@pytest.mark.parametrize(("fk", "zeta"), [(0.6, 0.03), (0.25, 0.01), (1.2, 0.1), (0.8, 0.5)])
def test_envelope_bound_is_the_integral_of_the_impulse_response(fk, zeta):
    wk = 2 * math.pi * fk
    s, wd = zeta * wk, wk * math.sqrt(1 - zeta**2)

    def h(t):  # speed after a unit impulse: d/dt of exp(-s t) sin(wd t) / wd
        return math.exp(-s * t) * (math.cos(wd * t) - s / wd * math.sin(wd * t))

    end = 40.0 / s
    zeros = (math.atan2(wd, s) + math.pi * np.arange(int(end * wd / math.pi) + 1)) / wd
    edges = np.concatenate([[0.0], zeros[zeros < end]])
    total = sum(abs(integrate.quad(h, a, b)[0]) for a, b in itertools.pairwise(edges))
    assert float(envelope_bound_s(fk, zeta)) == pytest.approx(total, rel=1e-6)


def test_the_bound_is_reached_by_the_bang_bang_input_at_resonance():
    # a square wave of even duty at f_k swinging ΔP: its steady speed peak approaches ΔP/2 ∫|h|
    # as ζ -> 0 (fundamental (2/π) ΔP through 1/(2ζω_k)); at ζ = 0.01 within 0.5 %
    fk, zeta = 0.6, 0.01
    t = np.arange(0.0, 360.0, 2e-3)  # 13.6 time constants of 26.5 s
    u = np.where(np.mod(t * fk, 1.0) < 0.5, 0.5, -0.5)
    wk = 2 * math.pi * fk
    _, y, _ = signal.lsim(([1.0, 0.0], [1.0, 2 * zeta * wk, wk * wk]), u, t)
    steady = np.abs(y[t > 300]).max()
    bound = 0.5 * float(envelope_bound_s(fk, zeta))  # ΔP / 2 = 0.5
    assert bound >= steady
    assert bound == pytest.approx(steady, rel=5e-3)


def test_speed_transfer_is_eq5():
    f = np.linspace(0.05, 3.0, 50)
    got = (
        np.abs(speed_transfer_s(f, ref.FK_HZ, 0.05)) * ref.B * ref.B * ref.FS_HZ / (2 * ref.E_EQ_J)
    )
    assert got == pytest.approx(ref.modal_gain_hz_per_w(f, ref.FK_HZ, 0.05), rel=1e-12)


def test_crossings_give_duty_and_period_of_a_jittered_wave_exactly():
    rng = np.random.default_rng(1)
    periods = 2.0 * (1 + 0.03 * rng.standard_normal(200))
    starts = np.concatenate([[0.3], 0.3 + np.cumsum(periods)])
    t = np.arange(starts[0], starts[-2], 0.05) + 0.013
    k = np.searchsorted(starts, t, side="right") - 1
    phase = (t - starts[k]) / periods[k]
    p = 1e6 + 5e6 * (phase < 0.7)
    lo, hi, rising, _, duty = level_crossings(t, p)
    assert (lo, hi) == (1e6, 6e6)
    # every rise found, each within a sample of its true instant
    true = starts[(starts > t[0]) & (starts < t[-1])]
    assert rising.size == true.size
    assert np.abs(rising - true).max() <= 0.05
    assert duty == pytest.approx(0.7, abs=0.01)


def _trapezoid_record(ramp_s, jitter, rate_hz, seed, telegraph_w=0.0):
    """A two-level wave (0 and 1, duty 0.7, mean period 2 s) with linear edges of ``ramp_s``,
    each period drawn around the mean, sampled at ``rate_hz`` from a random clock phase, white
    noise of 0.5 % of the swing; optionally random telegraph noise of ``telegraph_w`` (a level
    flipping at 2 per second on average) added."""
    rng = np.random.default_rng(seed)
    periods = 2.0 * (1 + jitter * rng.standard_normal(400))
    starts = np.concatenate([[0.0], np.cumsum(periods)])
    times = np.stack([starts[:-1], starts[:-1] + ramp_s, starts[:-1] + 0.7 * periods,
                      starts[:-1] + 0.7 * periods + ramp_s], axis=1).ravel()  # fmt: skip
    levels = np.tile([0.0, 1.0, 1.0, 0.0], periods.size)
    t = np.arange(1.0, 600.0, 1.0 / rate_hz) + rng.uniform(0.0, 1.0 / rate_hz)
    p = np.interp(t, times, levels) + 0.005 * rng.standard_normal(t.size)
    if telegraph_w:
        flips = np.cumsum(rng.exponential(0.5, 3000))
        p = p + telegraph_w * (np.searchsorted(flips, t) % 2)
    return t, p


def test_the_ramps_the_record_proves_are_no_longer_than_the_true_ones():
    """Linear edges of 0.05 s (one sample interval at 20 Hz, two at 40 Hz):
    the duration proven is below the generator's and not far below it (2 standard errors of
    ~300 edges)."""
    for rate_hz in (20.0, 40.0):
        t, p = _trapezoid_record(0.05, 0.02, rate_hz, seed=3)
        r = ramp_time_s(t, p, 2.0)
        assert 0.6 * 0.05 <= r <= 0.05


@pytest.mark.parametrize(
    ("ramp_s", "jitter", "rate_hz", "telegraph_w", "why"),
    [
        (0.0, 0.02, 20.0, 0.0, "jumps: no sample in the middle of the swing"),
        (0.05, 0.0, 20.0, 0.0, "a meter in step: 40 samples a period, every edge one phase"),
        (0.05, 0.02, 20.0, 0.3, "telegraph noise crosses the middle of the swing"),
    ],
)
def test_no_ramp_is_proven_without_evidence(ramp_s, jitter, rate_hz, telegraph_w, why):
    """Without evidence the edges are jumps (module doc: the aliases' allowance falls as 1/f^2)."""
    t, p = _trapezoid_record(ramp_s, jitter, rate_hz, seed=4, telegraph_w=telegraph_w)
    assert ramp_time_s(t, p, 2.0) == 0.0, why


def _worst_unseen_response(period_s, fk, zeta, rate_hz, ramp_s=0.0, harmonics=10_000):
    """Brute force: the largest response to the lines above the Nyquist frequency of any
    two-level wave of unit swing, a rise (linear, ``ramp_s``) at 0 and a fall at D T, over 200
    duties D and a phase grid of 2^15 points; and the lines' sum at their worst phases, each at
    its total-variation bound 2/(π n) [W s per W].

    The lines are the trapezoid's own Fourier coefficients, (1 - e^{-j2πnD})/(j2πn) times
    sinc(n f_0 r), through eq. (5)'s transfer (``tests/paper_reference.py`` checks it).
    """
    n = np.arange(1, harmonics + 1)
    f = n / period_s
    hidden = f >= 0.5 * rate_hz
    h = speed_transfer_s(f, fk, zeta)
    size = 1 << 15
    worst = 0.0
    for duty in np.linspace(0.0, 1.0, 200, endpoint=False)[1:]:
        lines = (1 - np.exp(-2j * math.pi * n * duty)) / (2j * math.pi * n) * np.sinc(f * ramp_s)
        spec = np.zeros(size // 2 + 1, complex)
        spec[n[hidden]] = (h * lines)[hidden]
        worst = max(worst, float(np.abs(np.fft.irfft(spec, n=size) * size).max()))
    return worst, float(np.sum(np.abs(h[hidden]) * 2 / (math.pi * n[hidden])))


@pytest.mark.parametrize(
    ("period_s", "fk", "zeta", "rate_hz"),
    [(2.5, 0.6, 0.03, 10.0), (1.75, 0.6, 0.1, 10.0), (2.5, 0.6, 0.03, 20.0), (1.2, 1.5, 0.05, 4.0)],
)
def test_the_unseen_lines_bound_is_the_worst_two_level_wave_not_every_line_at_once(
    period_s, fk, zeta, rate_hz
):
    """The bound of the lines a meter cannot show (issue 15: 10 Hz) is the edges' kernel range
    (:func:`advisor.modal_trace._kernel_bound`): at least the worst response of any two-level
    wave (brute force over duties and phases), within 3 % of it (the wave with its edges at the
    kernel's extremes reaches it; measured 1.001-1.030, the brute force's duty grid of 1/200
    short of the extremes by up to 3 %), and about two thirds of every line at its worst phase,
    the bound before (measured 0.68-0.72). Seeded: max - min taken as -min (the extreme one
    edge reaches) gives 0.70-0.76 of the brute force; the lines' sum alone fails the 0.75."""
    worst, every_line = _worst_unseen_response(period_s, fk, zeta, rate_hz)
    bound = _unseen_bound(np.array([fk]), np.array([zeta]), period_s, 1 / rate_hz, 1.0, 0.0,
                          0.3, 1.0, 0.0, 0.0)[0]  # fmt: skip
    assert worst <= bound <= 1.03 * worst
    assert bound <= 0.75 * every_line


def test_with_ramps_proven_the_unseen_bound_still_holds():
    """Ramps of 0.04 s proven: the bound (the least of the lines and the two kernels) stays
    above the worst trapezoid with ramps of 0.04 s (brute force as above; measured 1.21).
    Seeded: the slope's kernel given twice the ramp proven (0.08 s) gives 0.60 of it."""
    worst, _ = _worst_unseen_response(2.5, 0.6, 0.03, 20.0, ramp_s=0.04)
    bound = _unseen_bound(np.array([0.6]), np.array([0.03]), 2.5, 0.05, 1.0, 0.0, 0.3, 1.0,
                          0.0, 0.04)[0]  # fmt: skip
    assert worst <= bound


def _edge_record(period_s, ramp_s, jitter, rate_hz, seed, clock_seed=None, duration_s=600.0):
    """A two-level wave (0 and 1, duty 0.7) with linear edges of ``ramp_s``, each period drawn
    around the mean, sampled at ``rate_hz`` from a clock phase of its own, white noise of 0.5 %
    of the swing: ``(t, p, true midpoints, true signs)``."""
    rng = np.random.default_rng(seed)
    periods = period_s * (1 + jitter * rng.standard_normal(int(duration_s / period_s) + 4))
    starts = np.concatenate([[-period_s], -period_s + np.cumsum(periods)])[:-1]
    falls = starts + 0.7 * periods
    times = np.stack([starts, starts + ramp_s, falls, falls + ramp_s], axis=1).ravel()
    levels = np.tile([0.0, 1.0, 1.0, 0.0], periods.size)
    clock = np.random.default_rng(seed if clock_seed is None else clock_seed)
    step = 1.0 / rate_hz
    t = np.arange(0.0, duration_s, step) + clock.uniform(0.0, step)
    p = np.interp(t, times, levels) + 0.005 * clock.standard_normal(t.size)
    mids = np.stack([starts, falls], axis=1).ravel() + 0.5 * ramp_s
    signs = np.tile([1.0, -1.0], periods.size)
    return t, p, mids, signs


@pytest.mark.parametrize(
    ("period_s", "ramp_s", "jitter", "rate_hz", "walks", "why"),
    [
        (2.0, 0.05, 0.0, 10.0, False, "in step: 20 samples a period, every edge at one phase"),
        (2.05, 0.05, 0.0, 10.0, False, "in step every other period: two sampling phases"),
        (2.52, 0.05, 0.0, 10.0, False, "in step every fifth period: five sampling phases"),
        (1.6666667, 0.0, 0.0, 20.0, False, "33.3 samples a period, ideal edges: three phases"),
        (2.0, 0.05, 0.03, 10.0, True, "3 % jitter: 60 ms a period, the phases walk"),
    ],
)
def test_the_edges_model_needs_edges_that_walk_over_the_sampling_phases(
    period_s, ramp_s, jitter, rate_hz, walks, why
):
    """The edges' figure rests on the edges falling at every sampling phase (its ramp count
    and its location errors; module doc): a meter in step with the wave, with ramps it
    samples at the same place on every edge, proves nothing (no model); a walking one gives
    the ramp within three of its count's standard errors (0.05 s, linear edges at 10 Hz,
    half a sample; measured 0.055 ± 0.0026 here: over twelve records the count's two
    standard errors below it were above 0.05 s in three, so the ramp proven is a
    statistical bound). Seeded: the correlation allowed raised to 1 gives a model for every
    meter in step; the correlation checked only a period apart (0.04 for the meter of 33.3
    samples a period, whose phases recur every third period, 1.0 there) gives one for it,
    the verify figure of tests/test_verify.py's ideal trace then 1.104 of its exact response
    against a ceiling of 1.10."""
    t, p, _, _ = _edge_record(period_s, ramp_s, jitter, rate_hz, seed=2)
    model = edge_model(t, p)
    assert (model is not None) == walks, why
    if walks:
        se = 0.5 * (model.ramp_s - model.ramp_low_s)
        assert model.ramp_s == pytest.approx(0.05, abs=3 * se)


def _impulse(t, fk, zeta):
    """Speed after a unit impulse through s/(s² + 2ζω s + ω²): written out here, checked
    against scipy's ``impulse`` in the test below."""
    wk = 2 * math.pi * fk
    s, wd = zeta * wk, wk * math.sqrt(1 - zeta**2)
    tt = np.maximum(t, 0.0)
    return np.where(t >= 0, np.exp(-s * tt) * (np.cos(wd * tt) - s / wd * np.sin(wd * tt)), 0.0)


def test_the_edges_location_errors_are_within_their_allowance_over_clock_phases():
    """The edges' figure allows :func:`advisor.modal_trace.edge_error_var` for the response
    to its edges' location errors. One wave (T = 1.75 s beside a 0.6 Hz mode, ζ = 0.1, 3 %
    jitter, ramps of half a 10 Hz sample), twelve meters started at random clock phases: the
    located midpoints less the generator's, each an impulse of that size through the mode
    (first order, the held-out tests check the whole figure against lsim), at the response's
    largest magnitude in each of six windows of the record. The allowed standard deviation
    must be at least the errors' root mean square over the 72 (measured 0.90 of it, none
    beyond 1.95). Seeded: the correlations dropped (the errors taken as independent without
    evidence) give 1.10; every edge's standard deviation times 0.7, 1.28."""
    fk, zeta = 0.6, 0.1
    _, _, mids, signs = _edge_record(1.75, 0.05, 0.03, 10.0, seed=5)
    wk = 2 * math.pi * fk
    _, h_ref = signal.impulse(([1.0, 0.0], [1.0, 2 * zeta * wk, wk * wk]), T=np.linspace(0, 5, 50))
    assert _impulse(np.linspace(0, 5, 50), fk, zeta) == pytest.approx(h_ref, abs=1e-9)
    at = np.linspace(60.0, 590.0, 3000)
    response = sum(-s * _impulse(at - m, fk, zeta) for m, s in zip(mids, signs, strict=True))
    peaks = np.array([a[np.argmax(np.abs(r))] for a, r in zip(np.array_split(at, 6),
                      np.array_split(response, 6), strict=True)])  # fmt: skip
    ratios = []
    for clock in range(12):
        t, p, _, _ = _edge_record(1.75, 0.05, 0.03, 10.0, seed=5, clock_seed=100 + clock)
        model = edge_model(t, p)
        assert model is not None
        true = mids[np.abs(mids[:, None] - model.mid_s[None, :]).argmin(axis=0)]
        width = model.high_w - model.low_w
        err = np.array([np.sum(-model.sign * width * (model.mid_s - true)
                               * _impulse(tp - true, fk, zeta)) for tp in peaks])  # fmt: skip
        ratios.append(err / np.sqrt(edge_error_var(model, fk, zeta, peaks)))
    ratios = np.concatenate(ratios)
    assert math.sqrt(np.mean(ratios**2)) <= 1.0
    assert np.abs(ratios).max() <= 3.0


def test_the_edges_location_range_is_what_their_intervals_allow():
    """:func:`advisor.modal_trace.edge_location_range` at an instant is the least and the
    most the response can depart from the rebuilt wave's with each unsampled edge anywhere in
    its interval. Reference: lsim (1 ms) of the two-level power with linear ramps. The power is
    a sum of one ramp per edge and the mode is linear, so the departure is the sum of each
    edge's own (checked on random placements); each edge's own extremes are taken over 41
    places in its interval (not only its ends: where the mode's response to the edge passes
    through zero within the interval its departure is quadratic and peaks inside). The range
    must hold the reference and reach it to within 1 % of the largest departure (measured
    within 0.65 %). Seeded: each edge taken at its interval's ends only, without the margin for
    between them, 8.7 % and 10.6 % below the reference at two of the six instants."""
    fk, zeta, ramp, swing = 0.6, 0.05, 0.05, 1.0e6
    mids = np.array([10.2, 11.8, 12.7, 14.3, 15.2, 16.8])
    signs = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    halves = np.array([0.025, 0.028, 0.0, 0.02, 0.025, 0.03])  # the third has a sample on it
    model = EdgeModel(
        mids, signs, np.zeros(6), halves, np.ones((16, 2)), ramp, ramp, 0.0, swing, 0.1, 0.0
    )
    at = np.array([12.72, 13.05, 15.6, 17.4, 19.9, 23.3])
    wk = 2 * math.pi * fk
    grid = np.arange(10.0, 23.4, 1e-3)  # the power is 0 before 10.1 s: the mode at rest
    places = np.linspace(-1.0, 1.0, 41)
    one = signal.StateSpace([[0.0, 1.0], [-wk * wk, -2 * zeta * wk]], [[0.0], [1.0]],
                            [[0.0, 1.0]], [[0.0]])  # fmt: skip

    def power(shifts):
        knots = np.stack([mids + shifts - ramp / 2, mids + shifts + ramp / 2], axis=1).ravel()
        up = signs > 0
        level = np.stack([np.where(up, 0.0, 1.0), np.where(up, 1.0, 0.0)], axis=1).ravel()
        return swing * np.interp(grid, knots, level)

    def responses(shift_sets):
        """The speed at ``at`` for each set of shifts: one lsim of as many copies of the mode."""
        k = len(shift_sets)
        copies = signal.StateSpace(
            block_diag(*[one.A] * k), block_diag(*[one.B] * k), block_diag(*[one.C] * k),
            np.zeros((k, k)),
        )  # fmt: skip
        _, y, _ = signal.lsim(copies, np.stack([power(x) for x in shift_sets], axis=1), grid)
        return np.array([np.interp(at, grid, y[:, c]) for c in range(k)])

    free = np.flatnonzero(halves > 0)
    low, high = np.zeros(at.size), np.zeros(at.size)
    own = {}
    for i in free:
        sets = [np.zeros(6)] + [np.eye(6)[i] * c * halves[i] for c in places]
        ys = responses(sets)
        own[i] = ys[1:] - ys[0]
        low, high = low + own[i].min(axis=0), high + own[i].max(axis=0)
    rng = np.random.default_rng(3)
    picks = rng.integers(0, places.size, (3, free.size))
    sets = [np.zeros(6)]
    for pick in picks:  # the departures add
        shifts = np.zeros(6)
        shifts[free] = places[pick] * halves[free]
        sets.append(shifts)
    ys = responses(sets)
    for pick, y in zip(picks, ys[1:], strict=True):
        total = sum(own[i][k] for i, k in zip(free, pick, strict=True))
        assert y - ys[0] == pytest.approx(total, abs=1e-3 * np.abs(high).max())
    least, most = edge_location_range(model, fk, zeta, at)
    scale = np.maximum(np.abs(low), np.abs(high))
    assert np.all(least <= low)
    assert np.all(most >= high)
    assert np.all(most - high <= 0.01 * scale)
    assert np.all(low - least <= 0.01 * scale)
