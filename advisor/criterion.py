r"""The pre-dispatch criterion: N*, its resonant floor, the rules, danger bands.

A job of :math:`N` GPUs passes on mode :math:`k` at observed area :math:`o` when its deviation
under the case's rule stays within :math:`\Delta f_\max`:

``line``
    the paper's harmonic-extended screen (Sec. III-D): every spectral line on its own,
    :math:`\max_n N c_n \le \Delta f_\max`, so :math:`N^* = \min_n N^*_n`. Lines of several
    jobs at the same frequency add.
``envelope`` (the default)
    the sum of all line amplitudes, :math:`N \sum_n c_n \le \Delta f_\max`. It bounds the true
    peak of the periodic response whatever the phases of the lines, so it is what a compliance
    verdict should rest on; it is never below the ``line`` deviation.

The closed forms are the paper's eq. (8) (``eq:Nstar``) and eq. (9) (``eq:Nstar_min``); the danger
band is eq. (10) (``eq:danger_band``), here found for either rule with its harmonic bands, each
edge by bracketing on a scan and bisection to :data:`BAND_XTOL_S`.

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", Sec. III-B to III-D (``../shared/paper``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .coefficients import Study, line_coefficients_hz
from .grid import frequency_gain_hz_per_w
from .smoothing import fleet_amplitudes_w

__all__ = [
    "BAND_XTOL_S",
    "RULES",
    "LineTerms",
    "danger_bands",
    "fleet_deviation_hz",
    "fleet_deviation_many_hz",
    "fleet_rows_hz",
    "job_danger_bands",
    "line_terms",
    "n_star",
    "n_star_gpus",
    "n_star_min",
    "resonant_floors_gpus",
    "rule_deviation_per_gpu_hz",
    "scan_grid_s",
    "scan_range_s",
    "study_scan_grid_s",
]

RULES = ("line", "envelope")
#: Band edges are bisected until their bracket is narrower than this [s].
BAND_XTOL_S = 1e-9
#: Lines of different jobs whose frequencies agree to this relative tolerance coincide.
COINCIDENT_RTOL = 1e-9
#: A scan range that does not hold a requested period T is widened to T / 1.25 or 1.25 T.
SCAN_WIDEN = 1.25
#: Danger-band scans hold about this many floats at once.
_BLOCK_ELEMENTS = 2_000_000


def n_star_gpus(limit_hz: ArrayLike, deviation_per_gpu_hz: ArrayLike) -> NDArray:
    r"""Largest cluster within the limit, :math:`\Delta f_\max / c` [GPUs].

    Parameters
    ----------
    limit_hz : array_like
        :math:`\Delta f_\max` [Hz].
    deviation_per_gpu_hz : array_like
        Deviation of one GPU of the job under the rule, :math:`c \ge 0` [Hz].

    Returns
    -------
    numpy.ndarray
        :math:`N^*` as a real number of GPUs (the largest whole size is its floor); ``inf``
        where the job does not reach the mode (:math:`c = 0`).
    """
    c = np.asarray(deviation_per_gpu_hz, float)
    with np.errstate(divide="ignore"):
        return np.where(c > 0, np.asarray(limit_hz, float) / c, np.inf)


def n_star(
    f_hz: ArrayLike,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    equivalent_energy_j: ArrayLike,
    b_injection: ArrayLike,
    b_observed: ArrayLike,
    amplitude_w: ArrayLike,
    limit_hz: ArrayLike,
    nominal_frequency_hz: float = 60.0,
) -> NDArray:
    r"""The criterion at one line, the paper's eq. (8) (``eq:Nstar``) [GPUs].

    .. math::

        N^* = \frac{4\pi E_\mathrm{eq} \Delta f_\max
        \sqrt{(f_k^2 - f^2)^2 + (2\zeta_k f_k f)^2}}{|b_a b_o| f_s f a}

    Parameters
    ----------
    f_hz : array_like
        Line frequency, :math:`f_c = 1/T` for the fundamental [Hz].
    mode_frequency_hz, damping_ratio, equivalent_energy_j : array_like
        :math:`f_k` [Hz], :math:`\zeta_k` [-], :math:`E_\mathrm{eq}` [J].
    b_injection, b_observed : array_like
        Participations of the site's and the observed area [-] (:math:`B` and :math:`B` for the
        paper's area-1 result).
    amplitude_w : array_like
        Per-GPU amplitude of the line [W] (:math:`a` = 249 W for an H100 at d = 0.8).
    limit_hz : array_like
        :math:`\Delta f_\max` [Hz].
    nominal_frequency_hz : float
        :math:`f_s` [Hz].

    Examples
    --------
    Paper Sec. IV-C: at T = 2.0 s and ζ = 0.05 the criterion allows about 423 600 GPUs
    (printed as 423 500):

    >>> B, Eeq = 50.0 / 78.27, 28.27e9 * 50.0e9 / 78.27e9
    >>> round(float(n_star(0.5, 0.6, 0.05, Eeq, B, B, 249.4638, 0.050)), -2)
    423600.0
    """
    gain = frequency_gain_hz_per_w(
        f_hz,
        mode_frequency_hz,
        damping_ratio,
        equivalent_energy_j,
        b_injection,
        b_observed,
        nominal_frequency_hz,
    )
    return n_star_gpus(limit_hz, gain * np.asarray(amplitude_w, float))


def n_star_min(
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    equivalent_energy_j: ArrayLike,
    b_injection: ArrayLike,
    b_observed: ArrayLike,
    amplitude_w: ArrayLike,
    limit_hz: ArrayLike,
    nominal_frequency_hz: float = 60.0,
) -> NDArray:
    r"""The resonant floor, eq. (9) (``eq:Nstar_min``): eq. (8) at :math:`f = f_k` [GPUs].

    .. math::

        N^*_\min = \frac{8\pi E_\mathrm{eq} \Delta f_\max \zeta_k f_k}{|b_a b_o| f_s a}

    Examples
    --------
    >>> B, Eeq = 50.0 / 78.27, 28.27e9 * 50.0e9 / 78.27e9
    >>> round(float(n_star_min(0.6, 0.03, Eeq, B, B, 249.4638, 0.050)), -2)
    66900.0
    """
    return n_star(
        mode_frequency_hz,
        mode_frequency_hz,
        damping_ratio,
        equivalent_energy_j,
        b_injection,
        b_observed,
        amplitude_w,
        limit_hz,
        nominal_frequency_hz,
    )


def rule_deviation_per_gpu_hz(c_hz: ArrayLike, rule: str) -> NDArray:
    """Reduce per-line deviations (harmonics on the last axis) to one job's under a rule [Hz].

    ``line`` takes the largest line, ``envelope`` the sum of the lines.
    """
    c = np.asarray(c_hz, float)
    if rule == "line":
        return c.max(axis=-1)
    if rule == "envelope":
        return c.sum(axis=-1)
    msg = f"unknown rule {rule!r}; expected one of {RULES}"
    raise ValueError(msg)


def fleet_deviation_hz(
    f_hz: ArrayLike,
    c_hz: ArrayLike,
    n_gpu: ArrayLike,
    rule: str,
    coincidence_hz: ArrayLike = 0.0,
) -> NDArray:
    r"""Deviation of all jobs together, per mode and observed area [Hz].

    Parameters
    ----------
    f_hz : array_like
        Line frequencies, shape (J, N) or broadcasting to ``c_hz`` [Hz].
    c_hz : array_like
        Per-GPU line deviations, shape (K, O, J, N) [Hz per GPU].
    n_gpu : array_like
        Sizes, shape (J,) [GPUs].
    rule : str
        ``envelope``: the sum of every line of every job. ``line``: around each line, the
        largest line of every *other* job that coincides with it adds to it, and the largest such
        sum is the deviation; a job's own harmonics never merge (they are distinct lines of a
        periodic wave), so a fleet of one job gives that job's own ``line`` deviation, and the
        result never exceeds the sum over jobs of each job's largest line.
    coincidence_hz : array_like
        Per mode, shape (K,) or scalar, or per mode and line, shape (K, J, N): under ``line``,
        a line of another job closer than this to a line (its own window) coincides with it
        [Hz]. The screen uses the mode's half-power half-bandwidth :math:`\zeta_k f_k` (the
        network's, the nearest resonance's at each line): lines inside one resonance peak beat
        to the sum of their amplitudes within a few of their beat periods, so the mode cannot
        tell them apart. Lines within
        :data:`COINCIDENT_RTOL` always coincide.

    Returns
    -------
    numpy.ndarray
        Shape (K, O) [Hz].
    """
    c = np.asarray(c_hz, float)
    amp = c * np.asarray(n_gpu, float)[:, None]
    if rule == "envelope":
        return amp.sum(axis=(-1, -2))
    if rule != "line":
        msg = f"unknown rule {rule!r}; expected one of {RULES}"
        raise ValueError(msg)
    k, o, j, n = c.shape
    f = np.broadcast_to(np.asarray(f_hz, float), c.shape)[0, 0]  # (J, N)
    flat = f.reshape(j * n)
    tol = _windows(coincidence_hz, k, j * n)
    owner = np.repeat(np.arange(j), n)
    out = np.empty((k, o))
    for m in range(k):
        window = np.maximum(tol[m], COINCIDENT_RTOL * flat)
        # near[a, i, q]: line q of job i lies within the window of anchor line a
        near = np.abs(flat[:, None, None] - f[None, :, :]) <= window[:, None, None]
        near &= owner[:, None, None] != np.arange(j)[None, :, None]  # other jobs only
        for q in range(o):
            a = amp[m, q]  # (J, N)
            best_other = np.where(near, a[None, :, :], 0.0).max(axis=-1)  # (L, J)
            out[m, q] = (a.reshape(j * n) + best_other.sum(axis=-1)).max()
    return out


def fleet_deviation_many_hz(
    f_hz: ArrayLike,
    c_hz: ArrayLike,
    n_gpu: ArrayLike,
    rule: str,
    coincidence_hz: ArrayLike = 0.0,
    block_floats: int = _BLOCK_ELEMENTS,
) -> NDArray:
    r""":func:`fleet_deviation_hz` of many operating points at once, shape (S, K, O) [Hz].

    The same jobs at the same schedules (so the same lines) on S operating points of the grid:
    per-GPU line deviations ``c_hz`` of shape (S, K, O, J, N) [Hz per GPU], line frequencies
    ``f_hz`` (J, N) [Hz], coincidence widths per operating point and mode, shape (S, K), (K,) or
    scalar [Hz]. Equal to :func:`fleet_deviation_hz` at each point (to rounding).

    Under ``line``, for each mode, the pairs of lines of different jobs that can coincide at
    the mode's widest window over the points are found once; each point then masks them by its
    own windows, takes the largest coinciding line of each other job (a maximum over a short
    padded axis) and sums over jobs (a sparse product), with no loop over points or areas.
    Memory stays near ``block_floats`` floats per block of points.
    """
    c = np.asarray(c_hz, float)
    amp = c * np.asarray(n_gpu, float)[:, None]  # (S, K, O, J, N)
    if rule == "envelope":
        return amp.sum(axis=(-1, -2))
    if rule != "line":
        msg = f"unknown rule {rule!r}; expected one of {RULES}"
        raise ValueError(msg)
    s, k, o, j, n = c.shape
    lines = j * n
    flat = np.asarray(f_hz, float).reshape(lines)
    amp = amp.reshape(s, k, o, lines)
    tol = np.broadcast_to(np.asarray(coincidence_hz, float), (s, k))
    window = np.maximum(tol[:, :, None], COINCIDENT_RTOL * flat)  # (S, K, L), per anchor line
    out = np.empty((s, k, o))
    for m in range(k):  # each mode's pairs at its own widest window
        out[:, m] = _line_fleet_of_mode(flat, j, n, amp[:, m], window[:, m], block_floats)
    return out


def _line_fleet_of_mode(
    flat: NDArray, j: int, n: int, amp: NDArray, window: NDArray, block_floats: int
) -> NDArray:
    """The ``line`` rule's fleet deviation of one mode at S points, shape (S, O) [Hz]: ``amp``
    (S, O, L) the lines' deviations, ``window`` (S, L) each anchor line's coincidence width."""
    s, o, lines = amp.shape
    owner = np.repeat(np.arange(j), n)
    apart = np.abs(flat[:, None] - flat[None, :])  # (L, L)
    widest = window.max(axis=0)  # (L,)
    # candidate pairs (anchor a, line q of another job), in order of a, then q's job
    anchor, other = np.nonzero((apart <= widest[:, None]) & (owner[:, None] != owner[None, :]))
    if anchor.size == 0:
        return amp.max(axis=-1)
    # each (anchor, other job) group's lines in a row of at most M, padded with a line of 0
    group = anchor * j + owner[other]
    firsts = np.flatnonzero(np.diff(group, prepend=-1))
    sizes = np.diff(np.append(firsts, anchor.size))
    rank = np.arange(anchor.size) - np.repeat(firsts, sizes)
    g = np.repeat(np.arange(firsts.size), sizes)
    idx = np.full((firsts.size, int(rank.max()) + 1), lines)
    gap = np.full(idx.shape, np.inf)
    idx[g, rank] = other
    gap[g, rank] = apart[anchor, other]
    group_anchor = anchor[firsts]
    anchors, row = np.unique(group_anchor, return_inverse=True)
    # the sum over other jobs at each anchor, as a sparse (anchors x groups) product; scipy.sparse
    # is imported here, not by the screen of one case, which does not need it
    from scipy import sparse

    to_anchor = sparse.csc_array(
        (np.ones(firsts.size), (row, np.arange(firsts.size))), shape=(anchors.size, firsts.size)
    )
    nearest = gap.min(axis=1)  # (G,)
    out = np.empty((s, o))
    step = max(1, block_floats // max(1, o * max(idx.size, lines)))
    # points in order of their widest window, so that a block keeps only the groups that can
    # coincide at its own windows
    order = np.argsort(window.max(axis=1), kind="stable")
    for lo in range(0, s, step):
        b = order[lo : lo + step]
        keep = np.flatnonzero(nearest <= window[b].max(axis=0)[group_anchor])
        # lines first, so the reductions run over leading axes
        lead = np.zeros((lines + 1, b.size, o))  # (L + 1, B, O), row L is 0
        lead[:lines] = np.moveaxis(amp[b], -1, 0)
        total = lead[:lines]
        if keep.size:
            inside = gap[keep, :, None] <= window[b].T[group_anchor[keep]][:, None, :]
            best = np.where(inside[..., None], lead[idx[keep]], 0.0).max(axis=1)  # (G', B, O)
            total[anchors] += (to_anchor[:, keep] @ best.reshape(keep.size, -1)).reshape(
                -1, *best.shape[1:]
            )
        out[b] = total.max(axis=0)
    return out


@dataclass(frozen=True)
class LineTerms:
    r"""The ``line`` rule's fleet deviation taken apart by anchor line, for one mode.

    Around anchor line a (of job :math:`J(a)`) the rule adds to its own amplitude the largest
    coinciding line of every other job: :math:`S_a = A_a + \sum_{j \ne J(a)} b_{a j}`, and the
    deviation is :math:`\max_a S_a` (:func:`fleet_deviation_hz`). Only the pairs (a, j) with a
    coinciding line are held, as groups.

    Attributes
    ----------
    own : numpy.ndarray
        :math:`A_a`, shape (O, L) [Hz].
    anchor, other : numpy.ndarray of int
        Each group's anchor line and other job, shape (G,).
    best : numpy.ndarray
        :math:`b_{a j}` of each group, shape (O, G) [Hz].
    """

    own: NDArray
    anchor: NDArray
    other: NDArray
    best: NDArray

    def sums(self, leave_out: int | None = None) -> NDArray:
        """:math:`S_a` per observed output and anchor, shape (O, L) [Hz]; with ``leave_out``,
        without the terms of that other job."""
        out = self.own.copy()
        keep = slice(None) if leave_out is None else self.other != leave_out
        for q in range(out.shape[0]):
            out[q] += np.bincount(
                self.anchor[keep], weights=self.best[q, keep], minlength=out.shape[1]
            )
        return out


def line_terms(
    f_hz: ArrayLike, amp_hz: ArrayLike, coincidence_hz: ArrayLike = 0.0
) -> list[LineTerms]:
    r"""Per mode, the ``line`` rule's terms (:class:`LineTerms`) of lines of amplitude ``amp_hz``.

    The same coincidence test as :func:`fleet_deviation_hz` (:math:`|f_a - f_q| \le w_a`, the
    anchor's window, at least :data:`COINCIDENT_RTOL` of its frequency, other jobs only), found
    from the sorted frequencies instead of an (L, J, N) array, so the cost grows with the pairs
    that coincide rather than with the square of the lines. The largest :meth:`LineTerms.sums`
    of mode k is :func:`fleet_deviation_hz`'s row k (to rounding: the sums run in another order).

    Parameters
    ----------
    f_hz : array_like
        Line frequencies, shape (J, N) [Hz].
    amp_hz : array_like
        Line deviations at the jobs' sizes, shape (K, O, J, N) [Hz].
    coincidence_hz : array_like
        As in :func:`fleet_deviation_hz` [Hz].
    """
    amp = np.asarray(amp_hz, float)
    k, o, j, n = amp.shape
    lines = j * n
    flat = np.asarray(f_hz, float).reshape(lines)
    owner = np.repeat(np.arange(j), n)
    tol = _windows(coincidence_hz, k, lines)
    order = np.argsort(flat, kind="stable")
    sorted_f = flat[order]
    out = []
    for m in range(k):
        window = np.maximum(tol[m], COINCIDENT_RTOL * flat)
        reach = window * (1 + 1e-9) + 1e-300  # a hair wide; the exact test follows
        lo = np.searchsorted(sorted_f, flat - reach, side="left")
        hi = np.searchsorted(sorted_f, flat + reach, side="right")
        count = hi - lo
        anchor = np.repeat(np.arange(lines), count)
        start = np.repeat(lo - np.cumsum(count) + count, count)
        q = order[np.arange(anchor.size) + start]
        keep = (np.abs(flat[anchor] - flat[q]) <= window[anchor]) & (owner[anchor] != owner[q])
        anchor, q = anchor[keep], q[keep]
        a = amp[m].reshape(o, lines)
        key = anchor * j + owner[q]
        by = np.argsort(key, kind="stable")
        key, q = key[by], q[by]
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]]) if key.size else key
        best = np.maximum.reduceat(a[:, q], first, axis=1) if key.size else np.zeros((o, 0))
        group = key[first]
        out.append(LineTerms(a.copy(), group // j, group % j, best))
    return out


def _windows(coincidence_hz: ArrayLike, k: int, lines: int) -> NDArray:
    """Coincidence widths per mode and line, shape (K, L), from (K,), a scalar or (K, J, N)."""
    tol = np.asarray(coincidence_hz, float)
    if tol.ndim <= 1:
        return np.broadcast_to(np.broadcast_to(tol, (k,))[:, None], (k, lines))
    return tol.reshape(k, lines)


def fleet_rows_hz(
    f_hz: ArrayLike,
    c_hz: ArrayLike,
    n_gpu: ArrayLike,
    rule: str,
    coincidence_hz: ArrayLike = 0.0,
) -> tuple[NDArray, NDArray]:
    r"""The fleet deviation as linear rows in a factor on each job's lines.

    Scaling every line of job j by :math:`s_j` (a power floor, a store) gives the deviation of
    :func:`fleet_deviation_hz` on mode k at area o as :math:`\max_a \sum_j A_{a j} s_j` over
    rows a: under ``envelope`` one row per (k, o), the sum of each job's lines; under ``line``
    one row per (k, o) and anchor line, the anchor plus the largest coinciding line of every
    other job (which line of a job is largest does not change when all of them scale alike).
    At :math:`s = 1` the largest row is :func:`fleet_deviation_hz` exactly.

    Returns
    -------
    rows_hz : numpy.ndarray
        Shape (R, J) [Hz].
    row_of : numpy.ndarray of int
        The (k * O + o) index of each row, shape (R,).
    """
    c = np.asarray(c_hz, float)
    amp = c * np.asarray(n_gpu, float)[:, None]  # (K, O, J, N)
    k, o, j, n = c.shape
    if rule == "envelope":
        return amp.sum(axis=-1).reshape(k * o, j), np.arange(k * o)
    if rule != "line":
        msg = f"unknown rule {rule!r}; expected one of {RULES}"
        raise ValueError(msg)
    f = np.broadcast_to(np.asarray(f_hz, float), c.shape)[0, 0]  # (J, N)
    flat = f.reshape(j * n)
    tol = _windows(coincidence_hz, k, j * n)
    owner = np.repeat(np.arange(j), n)
    rows, index = [], []
    for m in range(k):
        window = np.maximum(tol[m], COINCIDENT_RTOL * flat)
        near = np.abs(flat[:, None, None] - f[None, :, :]) <= window[:, None, None]
        near &= owner[:, None, None] != np.arange(j)[None, :, None]
        for q in range(o):
            a = amp[m, q]  # (J, N)
            best_other = np.where(near, a[None, :, :], 0.0).max(axis=-1)  # (L, J)
            own = np.zeros((j * n, j))
            own[np.arange(j * n), owner] = a.reshape(j * n)
            rows.append(own + best_other)
            index.append(np.full(j * n, m * o + q))
    return np.concatenate(rows), np.concatenate(index)


def resonant_floors_gpus(study: Study) -> NDArray:
    r""":math:`N^*_n` with harmonic ``n`` on resonance (T = n/f_k), per line [GPUs].

    Sec. III-D: :math:`N^*_n = [n\sin(\pi d)/|\sin(n\pi d)|]\,N^*_\min`, which is 1.24, 1.85
    and 4 times :math:`N^*_\min` for n = 2, 3, 4 at d = 0.8; ``inf`` for a vanished harmonic.

    Returns
    -------
    numpy.ndarray
        Shape (K, O, J, N).
    """
    fk = study.grid.peak_frequency_hz[:, None, None]  # an uncertain mode's worst: f_lo
    floors = np.empty(study.shape)
    for i, n in enumerate(study.harmonics):
        _, c = study.coefficients(iteration_period_s=n / fk, harmonics=[n])
        floors[..., i] = n_star_gpus(study.limit_hz, c[..., 0])
    return floors


def scan_grid_s(
    shortest_s: float,
    longest_s: float,
    damping_ratio: ArrayLike,
    peak_periods_s: ArrayLike = (),
    max_relative_step: float = 1e-3,
) -> NDArray:
    """Periods to bracket band edges on: geometric, finer than any resonance peak.

    The relative step is at most ``min(max_relative_step, min ζ / 8)``; a line's response falls
    by less than 0.2 % within half a step of its peak, so a grid sample sits close to every peak
    (and the peaks themselves, ``peak_periods_s``, are added exactly).
    """
    damping = np.asarray(damping_ratio, float)
    step = min(max_relative_step, float(np.min(damping)) / 8.0 if damping.size else np.inf)
    count = int(np.ceil(np.log(longest_s / shortest_s) / step)) + 1
    grid = np.geomspace(shortest_s, longest_s, max(count, 2))
    peaks = np.asarray(peak_periods_s, float).ravel()
    peaks = peaks[(peaks > shortest_s) & (peaks < longest_s)]
    return np.unique(np.concatenate([grid, peaks]))


def danger_bands(
    periods_s: NDArray,
    excess_hz: NDArray,
    excess_at: Callable[[NDArray, NDArray], NDArray],
    near_hz: float,
    xtol_s: float = BAND_XTOL_S,
) -> list[list[list[float]]]:
    """Intervals of period where a row's deviation exceeds the limit (eq. 10, any rule).

    Parameters
    ----------
    periods_s : numpy.ndarray
        Increasing scan grid, shape (P,) [s]; its ends bound the bands.
    excess_hz : numpy.ndarray
        Deviation minus limit on the grid, shape (P, R), for R independent rows [Hz].
    excess_at : callable
        ``excess_at(periods (M,), rows (M,)) -> (M,)``: the same quantity anywhere [Hz].
    near_hz : float
        A local maximum of the samples within this below the limit (or a local minimum within
        this above it) is refined by a bounded scalar search, so that a band (or a gap between
        bands) narrower than the grid step is not missed [Hz].
    xtol_s : float
        Bisection tolerance of each edge [s].

    Returns
    -------
    list
        For each row, its bands as ``[[lo, hi], ...]`` in increasing order [s].
    """
    p, r = excess_hz.shape
    extra: dict[int, list[tuple[float, float]]] = {}
    if p >= 3:
        mid = excess_hz[1:-1]
        # a strict rise into the sample, so that a flat stretch is not refined point by point;
        # peaks just below the limit may hide a narrow band, dips just above it a narrow gap
        is_peak = (mid > excess_hz[:-2]) & (mid >= excess_hz[2:]) & (mid <= 0) & (mid > -near_hz)
        is_dip = (mid < excess_hz[:-2]) & (mid <= excess_hz[2:]) & (mid > 0) & (mid < near_hz)
        i_peak, r_peak = np.nonzero(is_peak)
        i_dip, r_dip = np.nonzero(is_dip)
        at = np.concatenate([i_peak, i_dip])
        if at.size:
            for row, x, value in _refine(periods_s, at, np.concatenate([r_peak, r_dip]),
                                         np.r_[-np.ones(i_peak.size), np.ones(i_dip.size)],
                                         excess_at, xtol_s):  # fmt: skip
                extra.setdefault(row, []).append((x, value))

    # brackets of every crossing, per row
    samples: list[tuple[NDArray, NDArray]] = []
    a_list, b_list, row_list, up_list = [], [], [], []
    for row in range(r):
        t, v = periods_s, excess_hz[:, row]
        if row in extra:
            xt, xv = zip(*extra[row], strict=True)
            t = np.concatenate([t, xt])
            v = np.concatenate([v, xv])
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        samples.append((t, v))
        inside = v > 0
        idx = np.nonzero(inside[1:] != inside[:-1])[0]
        a_list.append(t[idx])
        b_list.append(t[idx + 1])
        row_list.append(np.full(idx.size, row))
        up_list.append(~inside[idx])
    a = np.concatenate(a_list) if a_list else np.empty(0)
    b = np.concatenate(b_list) if b_list else np.empty(0)
    rows = np.concatenate(row_list).astype(int) if row_list else np.empty(0, int)
    up = np.concatenate(up_list).astype(bool) if up_list else np.empty(0, bool)

    # vectorised bisection: keep excess(a) <= 0 < excess(b) for up-crossings, reversed for down
    for _ in range(200):
        if a.size == 0 or np.max(b - a) <= xtol_s:
            break
        m = 0.5 * (a + b)
        pos = excess_at(m, rows) > 0
        to_b = pos == up  # the midpoint lies on b's side
        b = np.where(to_b, m, b)
        a = np.where(to_b, a, m)
    edges = 0.5 * (a + b)

    out: list[list[list[float]]] = []
    for row in range(r):
        t, v = samples[row]
        mine = rows == row
        row_edges, row_up = edges[mine], up[mine]
        bands: list[list[float]] = []
        start = float(t[0]) if v[0] > 0 else None
        for edge, is_up in zip(row_edges, row_up, strict=True):
            if is_up:
                start = float(edge)
            else:
                bands.append([start, float(edge)])
                start = None
        if start is not None:
            bands.append([start, float(t[-1])])
        out.append(bands)
    return out


def _refine(
    periods_s: NDArray,
    at: NDArray,
    rows: NDArray,
    sign: NDArray,
    excess_at: Callable[[NDArray, NDArray], NDArray],
    xtol_s: float,
) -> list[tuple[int, float, float]]:
    """The samples :func:`danger_bands` adds: each peak (``sign`` -1) or dip (+1) of the scan,
    at sample ``at + 1`` of row ``rows``, searched for its extremum between its neighbours.

    All searches run together, elementwise (Chandrupatla's bracketing minimisation,
    :func:`scipy.optimize.elementwise.find_minimum`, each from the bracket of its three samples
    and to ``xtol_s``): one vectorised call of ``excess_at`` per iteration for all of them. A
    peak whose maximum rises above the limit (a band narrower than the grid step) or a dip
    whose minimum falls to it (a gap) is returned as ``(row, period, excess)``.
    """
    # imported here, when a sample is refined: scipy.optimize takes about 0.2 s to import,
    # which a screen with no sample near the limit need not wait for
    from scipy.optimize.elementwise import find_minimum

    def f(t: NDArray, r: NDArray, s: NDArray) -> NDArray:
        t, r, s = np.broadcast_arrays(t, r, s)
        return (s * excess_at(t.ravel(), r.ravel().astype(int))).reshape(t.shape)

    res = find_minimum(
        f,
        (periods_s[at], periods_s[at + 1], periods_s[at + 2]),
        args=(rows.astype(float), sign),
        tolerances={"xatol": xtol_s, "xrtol": 0.0},
    )
    value = sign * np.asarray(res.f_x, float)
    x = np.asarray(res.x, float)
    keep = np.where(sign < 0, value > 0, value <= 0) & np.isfinite(x)
    return [
        (int(r), float(t), float(v))
        for r, t, v in zip(rows[keep], x[keep], value[keep], strict=True)
    ]


def job_danger_bands(
    study: Study, n_gpu: ArrayLike | None = None, limit_hz: ArrayLike | None = None
) -> list[list[list[float]]]:
    """Danger bands of every job alone, per mode and observed area, under the case's rule.

    The band holds the periods T in the scan range (the case's ``scan_periods_s`` widened to hold
    every requested period, :func:`study_scan_grid_s`) at which the job, at size ``n_gpu``
    (default its request) and its own duty, exceeds the limit: eq. (10) with harmonic bands
    included. A band that reaches an end of the scan range stops there. ``limit_hz``: the
    limit per mode and observed area, shape (K, O) (default ``study.limit_hz`` on every row;
    a planning margin's reduced limits, :mod:`advisor.margin`) [Hz].

    Returns
    -------
    list
        Indexed by the flat row ``(k, o, j)`` in C order over ``study.shape[:3]``.
    """
    k, o, j, n = study.shape
    fl = study.fleet
    size = fl.n_gpu if n_gpu is None else np.asarray(n_gpu, float)
    periods = study_scan_grid_s(study)
    grid_ = study.grid
    row_limit = np.broadcast_to(
        np.asarray(study.limit_hz if limit_hz is None else limit_hz, float), (k, o)
    )

    def excess_rows(t: NDArray, km, om, jm) -> NDArray:
        _, c = line_coefficients_hz(
            grid_,
            study.harmonics,
            km,
            fl.area_index[jm],
            study.observed[om],
            t,
            fl.duty[jm],
            fl.swing_w[jm],
            amplitude_w=fleet_amplitudes_w(fl, study.harmonics, t, fl.duty[jm], jobs=jm),
        )
        return rule_deviation_per_gpu_hz(c, study.rule) * size[jm] - row_limit[km, om]

    # Rows are scanned in blocks of jobs, and each block in chunks of periods, so that memory
    # stays bounded by about _BLOCK_ELEMENTS floats whatever the fleet and the damping.
    jobs_per_block = max(1, _BLOCK_ELEMENTS // max(1, periods.size * k * o))
    out: list[list[list[float]]] = [[] for _ in range(k * o * j)]
    for j0 in range(0, j, jobs_per_block):
        jb = np.arange(j0, min(j, j0 + jobs_per_block))
        rows = k * o * jb.size
        chunk = max(1, _BLOCK_ELEMENTS // max(1, rows * n))
        excess = np.empty((periods.size, rows))
        kk, oo, jj = np.arange(k)[:, None, None], np.arange(o)[None, :, None], jb[None, None, :]
        for s in range(0, periods.size, chunk):
            t = periods[s : s + chunk, None, None, None]
            excess[s : s + chunk] = excess_rows(t, kk, oo, jj).reshape(-1, rows)

        def excess_at(t: NDArray, r: NDArray, jb=jb) -> NDArray:
            km, om, jl = np.unravel_index(r, (k, o, jb.size))
            return excess_rows(t, km, om, jb[jl])

        near = 0.02 * float(row_limit.max())
        bands = danger_bands(periods, excess, excess_at, near_hz=near)
        for r, b in enumerate(bands):
            km, om, jl = np.unravel_index(r, (k, o, jb.size))
            out[np.ravel_multi_index((km, om, jb[jl]), (k, o, j))] = b
    return out


def scan_range_s(study: Study) -> tuple[float, float]:
    """A study's ``scan_periods_s``, widened where needed to hold every requested period with a
    quarter to spare (:data:`SCAN_WIDEN`) [s]."""
    lo = min(study.scan_periods_s[0], SCAN_WIDEN**-1 * float(study.fleet.iteration_period_s.min()))
    hi = max(study.scan_periods_s[1], SCAN_WIDEN * float(study.fleet.iteration_period_s.max()))
    return lo, hi


def study_scan_grid_s(study: Study) -> NDArray:
    """The scan grid of a study: its :func:`scan_range_s`, plus every line's resonance period
    n/f_k [s]."""
    lo, hi = scan_range_s(study)
    f_peak, z_peak = study.grid.resonances()
    return scan_grid_s(lo, hi, z_peak, study.harmonics[None, :] / f_peak[:, None])
