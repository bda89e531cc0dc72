"""What a 10 Hz record cannot tell: two powers with the same samples (issue 15, item 1's goal).

The goal asks of the figure a verify verdict rests on that it lie between 1.00 and 1.10 times
the exact modal response of the power that made the trace. The samples are all verify has, so
if two powers give *identical samples* and their exact responses differ by more than 1.10, no
figure computed from the samples can be at least the larger response and at most 1.10 times the
smaller: the goal is then out of reach on that record for every estimator that is never
optimistic.

The construction (shares no code with the package). The held-out wave of
``tests/test_verify_heldout.py`` (same generator, same draws) has linear edges of 0.05 s; the
meter samples every 0.1 s. An edge with a sample on its ramp is pinned by it and stays. An edge
without one lies between its last sample at the old level and its first at the new one: its
ramp may start anywhere in ``[s_prev, s_next - r]`` (an interval of Δt − r = 0.05 s, less a
nanosecond each end) and every sample stays what it was. Moving edge k by δ_k moves the
response at t by, to first order, ``-J_k δ_k R'(t - t_k)`` (R the response to a unit ramp,
written out in closed form below), so

* the *largest* peak: at each instant t the first-order largest departure is reached with
  every δ_k at the end of its interval that the sign of its kernel picks; the instant with
  the largest sum is taken, the powers built, and repeated at the new peak until it stays;
* the *smallest* peak: minimise the largest |response| over the instants of its crests, the
  departures linear in δ, as a linear programme (scipy's HiGHS), re-linearised at each
  solution with the crests of every iterate kept.

Both powers' responses are then computed by the held-out tests' own reference
(``_exact_mhz``: the paper's two-area transfer through scipy's ``lsim`` of the noise-free
piecewise-linear power on a 5 ms grid). Whatever the optimisation misses only narrows the ratio
it finds, so a ratio above 1.10 proves the limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import linprog

from tests.test_verify_heldout import (
    DURATION_S,
    E_EQ_J,
    F_K,
    FLOOR_W,
    FS_HZ,
    SWING_W,
    B,
    _exact_mhz,
    _judge,
    _record,
)

RAMP_S = 0.05  # the held-out wave's ramps
GAIN_HZ_PER_W_S = B * B * FS_HZ / (2 * E_EQ_J)  # area 1's frequency per unit modal speed


def _free_edges(times, t, ramp_s=RAMP_S, margin_s=1e-9):
    """Which ramps have no sample on them, and how far each may move: ``(free, low, high)``
    over the wave's ramps (breakpoints 2k, 2k + 1), the shifts of its start [s] that keep every
    sample where it was (0 for the others, and for ramps before the record's first sample or
    after its last, which no sample brackets)."""
    starts = times[0::2]
    k = np.searchsorted(t, starts, side="right")  # the first sample after the ramp's start
    bracketed = (k > 0) & (k < t.size)
    after = t[np.clip(k, 0, t.size - 1)]
    free = bracketed & (after >= starts + ramp_s)
    before = t[np.clip(k - 1, 0, t.size - 1)]
    low = np.where(free, before - starts + margin_s, 0.0)
    high = np.where(free, after - ramp_s - starts - margin_s, 0.0)
    return free, low, high


def _shifted(times, delta_s):
    """The wave's breakpoints with ramp k moved by ``delta_s[k]`` [s]."""
    out = times.copy()
    out[0::2] += delta_s
    out[1::2] += delta_s
    return out


def _response_mhz(times, levels, zeta, warm_s, grid_s=5e-3):
    """Area 1's frequency deviation over [0, DURATION_S] (grid, signed values) [s], [mHz]:
    ``_exact_mhz``'s computation, keeping the series."""
    grid = np.arange(-warm_s, DURATION_S, grid_s)
    p = SWING_W * np.interp(grid, times, levels)
    wk = 2 * math.pi * F_K
    tf = ([GAIN_HZ_PER_W_S, 0.0], [1.0, 2 * zeta * wk, wk * wk])
    _, y, _ = signal.lsim(tf, p - p.mean(), grid + warm_s)
    late = grid >= 0.0
    return grid[late], 1e3 * y[late]


def _kernel_mhz_per_s(times, levels, zeta, at_s, which):
    """d(response at ``at_s``)/d(shift of ramp k), k in ``which`` [mHz/s]: the ramp's response
    is J (Q(u) - Q(u - r))/r, Q(u) = ∫S the integral of the speed S(u) = e^(-σu) sin(ω_d u)/ω_d
    after a unit step, so its derivative in the ramp's start is J (S(u - r) - S(u))/r."""
    wk = 2 * math.pi * F_K
    sigma, wd = zeta * wk, wk * math.sqrt(1 - zeta**2)

    def speed(u):
        uu = np.maximum(u, 0.0)
        return np.where(u > 0, np.exp(-sigma * uu) * np.sin(wd * uu) / wd, 0.0)

    start = times[0::2][which]
    jump = SWING_W * (levels[1::2][which] - levels[0::2][which])
    lag = np.asarray(at_s)[:, None] - start[None, :]
    return 1e3 * GAIN_HZ_PER_W_S * jump / RAMP_S * (speed(lag - RAMP_S) - speed(lag))


def consistent_extremes(times, levels, t, zeta, warm_s, min_rounds=5):
    """The two powers of the module doc: ``(times_high, times_low, free)``, the breakpoints of
    the wave whose response peaks highest and lowest (the levels unchanged), and how many ramps
    were free to move."""
    free, low, high = _free_edges(times, t)
    which = np.flatnonzero(free)
    if which.size == 0:
        return times, times, 0
    middle = np.where(free, 0.5 * (low + high), 0.0)
    half = 0.5 * (high - low)
    at, y_mid = _response_mhz(_shifted(times, middle), levels, zeta, warm_s)
    coarse = np.arange(0.0, DURATION_S, 0.02)
    y_c = np.interp(coarse, at, y_mid)
    best, pick = -1.0, middle
    for lo in range(0, coarse.size, 2000):  # the first-order largest departure at each instant
        part = slice(lo, lo + 2000)
        kern = _kernel_mhz_per_s(_shifted(times, middle), levels, zeta, coarse[part], which)
        reach = np.abs(y_c[part]) + np.abs(kern) @ half[which]
        j = int(np.argmax(reach))
        if reach[j] > best:
            best = reach[j]
            pick = middle.copy()
            pick[which] += np.sign(y_c[part][j]) * np.sign(kern[j]) * half[which]
    for _ in range(4):  # at the new peak until it stays
        at, y = _response_mhz(_shifted(times, pick), levels, zeta, warm_s)
        j = int(np.argmax(np.abs(y)))
        kern = _kernel_mhz_per_s(_shifted(times, pick), levels, zeta, at[j : j + 1], which)[0]
        new = pick.copy()
        new[which] = np.where(np.sign(y[j]) * kern > 0, high[which], low[which])
        if np.array_equal(new, pick):
            break
        pick = new
    times_high = _shifted(times, pick)
    # the smallest peak: a linear programme on the crests, re-linearised
    delta, rows = middle.copy(), np.empty(0)
    lowest, times_low = math.inf, times
    for round_ in range(min_rounds):
        moved = _shifted(times, delta)
        at, y = _response_mhz(moved, levels, zeta, warm_s)
        top = float(np.abs(y).max())
        if top < lowest:
            lowest, times_low = top, moved
        crests, _ = signal.find_peaks(np.abs(y))
        rows = np.union1d(rows, np.round(at[crests[np.abs(y[crests]) > 0.6 * top]], 3))
        kern = _kernel_mhz_per_s(moved, levels, zeta, rows, which)
        y0 = np.interp(rows, at, y) - kern @ delta[which]
        n = which.size
        a_ub = np.block([[kern, -np.ones((rows.size, 1))], [-kern, -np.ones((rows.size, 1))]])
        cost = np.zeros(n + 1)
        cost[-1] = 1.0
        bounds = [*zip(low[which], high[which], strict=True), (0.0, None)]
        lp = linprog(cost, a_ub, np.concatenate([-y0, y0]), bounds=bounds, method="highs")
        step = lp.x[:n] if round_ < 3 else 0.5 * (delta[which] + lp.x[:n])
        delta[which] = step
    return times_high, times_low, int(free.sum())


def _limit(period_s, jitter, rate_hz, zeta, seed):
    """The record, its exact response, the two extremes' and verify's upper figure [mHz]."""
    times, levels, _, warm, t, p, _ = _record(period_s, jitter, rate_hz, zeta, seed)
    times_high, times_low, free = consistent_extremes(times, levels, t, zeta, warm)
    samples = [SWING_W * np.interp(t, x, levels) for x in (times, times_high, times_low)]
    exact, high, low = (_exact_mhz(x, levels, zeta, -warm) for x in (times, times_high, times_low))
    upper = _judge(t, p, period_s, zeta).modes.iloc[0].deviation_upper_mhz
    return samples, exact, high, low, upper, free


@pytest.mark.slow  # 15 s: five linear programmes and a dozen lsim runs of 600 s
def test_at_10_hz_two_powers_with_the_same_samples_differ_by_more_than_the_goal():
    """Off resonance (T = 2.5 s, 2 % jitter, ζ = 0.03, the held-out 10 Hz record, seed 11):
    226 of its ramps have no sample on them. Measured: exact 12.04 mHz, the largest consistent
    power 15.65 (1.300 of it), the smallest 10.93 (0.907); max/min = 1.43 > 1.10, so the goal
    cannot be met on this record by any figure that is never optimistic; and max/exact = 1.30
    alone says that such a figure is at least 1.30 times the truth here. verify's upper figure
    (the edges' figure, each unsampled edge at its worst place in its interval) is 16.8 mHz,
    1.08 of the largest consistent response (it knows the ramp and the noise only from the
    record); the statistical figure before it (2σ of the location errors) gave 14.87, below
    the consistent 15.65 (seeded: that figure restored fails (c))."""
    samples, exact, high, low, upper, free = _limit(2.5, 0.02, 10.0, 0.03, seed=11)
    assert free > 150  # about half the edges (r/Δt of them have a sample on the ramp)
    # (a) the three powers give the same samples
    for other in samples[1:]:
        assert np.abs(other - samples[0]).max() <= 1e-12 * SWING_W
    # (b) the true power is one of the consistent ones; the extremes are over 1.10 apart
    assert low <= exact <= high
    assert high / low > 1.10
    assert high / low > 1.40  # measured 1.43
    assert high / exact > 1.25  # measured 1.30
    # (c) verify's upper figure on the record is never optimistic, for either power
    assert upper >= high


def test_at_20_hz_the_samples_leave_the_edges_no_room():
    """At 20 Hz (the held-out 20 Hz record, T = 2.5 s, seed 7) the sample interval equals the
    ramp: every ramp inside the record holds a sample, so no edge can move, the two extremes
    are the true power and their ratio is 1.000: the goal is attainable there, and met
    (verify's upper figure 1.071 of the exact response on this record,
    tests/test_verify_heldout.py::test_the_figure_of_a_held_out_trace_is_not_optimistic)."""
    times, levels, _, warm, t, _, _ = _record(2.5, 0.02, 20.0, 0.03, seed=7)
    free, _, _ = _free_edges(times, t)
    inside = (times[0::2] > t[0]) & (times[0::2] + RAMP_S < t[-1])
    assert inside.sum() > 400
    assert not free.any()
    times_high, times_low, moved = consistent_extremes(times, levels, t, 0.03, warm)
    assert moved == 0
    assert np.array_equal(times_high, times)
    assert np.array_equal(times_low, times)


def test_the_floor_level_samples_are_unchanged_by_the_moves():
    """The moves keep every sample of the floor-offset readings too (the meter reads floor +
    power): a seeded bug that moves a ramp past its bracketing sample would change some."""
    times, levels, _, _, t, _, _ = _record(2.5, 0.02, 10.0, 0.03, seed=11)
    free, low, high = _free_edges(times, t)
    for delta in (low, high):
        moved = FLOOR_W + SWING_W * np.interp(t, _shifted(times, delta), levels)
        base = FLOOR_W + SWING_W * np.interp(t, times, levels)
        assert np.abs(moved - base).max() <= 1e-12 * SWING_W
    # and 2 ms past its allowed end does change one
    over = high.copy()
    over[np.flatnonzero(free)[0]] += 2e-3
    moved = SWING_W * np.interp(t, _shifted(times, over), levels)
    assert np.abs(moved - SWING_W * np.interp(t, times, levels)).max() > 1e-3 * SWING_W
