r"""What a measured power trace does to each electromechanical mode, all of its power counted.

A training job's real power is not the ideal square wave: its period wanders from one iteration
to the next (a phase walk), it restarts, it drifts. Fitted lines at :math:`n f_0` with fixed
phases then miss the power that sits between them, and a mode, which remembers only a few of
its time constants :math:`\tau_k = 1/(\zeta_k\omega_k)`, responds to all of it. This module
drives each mode with the trace itself and bounds what the trace cannot show.

The figure (:func:`trace_mode_peaks`)
    Each stretch of the record between gaps is put on a uniform grid and taken as the
    band-limited signal its samples define; each mode's speed response

    .. math::

        H_k(f) = \frac{j\omega}{\omega_k^2 - \omega^2 + 2 j \zeta_k \omega_k \omega},
        \qquad \omega = 2\pi f,

    is applied bin by bin to its DFT (exact for every component the meter resolves: no
    interpolation between samples, whose linear form would attenuate a component at f by
    :math:`\mathrm{sinc}^2(f\,\Delta t)`). The record is preceded by its own first whole periods
    repeated back over eight time constants, so that the mode starts the record near its
    periodic steady state rather than from rest (the job was running before the meter was) and
    the whole record counts; the circular convolution wraps only into that prefix
    (:math:`e^{-8}` of the response). The period repeated is one period to the nearest whole
    sample: a block of several periods would repeat at a fraction of the frequency, and the
    jitter within it would put power on those inter-harmonics, one of which may sit on the mode
    (measured: 1.26 times the exact response off resonance with a 12-period block).
    The response is evaluated on a grid four times finer than
    the samples and its largest magnitude is the *central* figure. An averaging meter (a moving
    average of :math:`\tau_m`) is undone bin by bin, :math:`H_k/\mathrm{sinc}(f\tau_m)`, where
    its gain is at least ``min_meter_gain``; the bins below it are dropped and counted in the
    bound of the unseen power below.

The upper figure, and why it is not optimistic
    Write the true response as the sum of the response to the power the samples resolve and to
    the power they do not. The central figure :math:`\hat y` is the response to the resolved
    power *plus* a disturbance: the meter's noise and the power above the meter's Nyquist
    frequency folded onto the band (aliases). At the instant :math:`t^*` where the true
    response peaks, :math:`|y(t^*)| \le |\hat y(t^*)| + |e(t^*)| + |y_\mathrm{hi}(t^*)|`, so

    .. math::

        \max_t |y| \;\le\; \frac{\max_t(|\hat y| + s(t)) + 2\sigma_e}{\cos(\pi f_k \Delta t/4)}
        + \sum_{n\,\mathrm{unseen}} |H_k(n f_0)|\,\bar a_n ,

    with :math:`s(t)` the allowance for the unknown start below.

    * :math:`\sigma_e` is the disturbance's standard deviation through the mode, its spectrum
      taken as flat at the mode: the meter's white noise (from the median of the second
      differences, which a piecewise-smooth wave leaves alone) plus the aliases, the continuum
      :math:`L` above that noise near the Nyquist frequency (at :math:`f_r = 0.84 f_N`) carried
      to :math:`m f_s \mp f_k`, put through :math:`|H_k|^2` (Parseval). What folds onto
      :math:`f_k` is :math:`\sum_m S(m f_s \mp f_k)`, power the samples cannot show; it is
      bounded by how fast the power's spectrum can fall. A power with jumps falls as
      :math:`1/f^2` (the transform of an edge of height :math:`J` is :math:`J/(2\pi f)`), so
      :math:`S(f) \le L\,(f_r/f)^2`: the allowance for a square wave without ramps, kept
      whenever the record does not prove more. White noise up to the Nyquist frequency needs
      none: its samples are white whatever folded into them, and the noise term holds all of
      it. An edge that is a ramp no steeper than :math:`J/r` has the transform
      :math:`J\,\mathrm{sinc}(f r)/(2\pi f)` (linear), below :math:`J \min(1, 1/(\pi f r))/
      (2\pi f)` for every ramp of :math:`r` or longer; the record proves :math:`r` only when
      every sample in the middle of the swing is on an edge and the edges are seen at every
      sampling phase (:func:`ramp_time_s`, its lower 2-standard-error bound), and then
      :math:`S(f) \le L\,(f_r/f)^2\,g(f)^2/g(f_r)^2`, :math:`g(f) = \min(1, 1/(\pi f r))`.
      The ramp bound is not applied to an averaging meter's record (its ramps are its own).
      :math:`t^*` is one instant, not chosen by the disturbance, so :math:`|e(t^*)| \le
      2\sigma_e` with 95 % probability (Gaussian disturbance); this term is a statistical
      bound, the others are sure.
    * the start: the prefix stands in for a past the record does not show. Any past within the
      envelope differs from it by at most the envelope's width :math:`W` (the declared swing or
      the samples' range, the wider), so at time t into the stretch the response differs by at
      most :math:`W\int_t^\infty|h_k| \le W e^{-\sigma t}/(\sigma\sqrt{1-\zeta^2})`
      (:math:`|h_k(t)| \le e^{-\sigma t}/\sqrt{1-\zeta^2}`). The upper figure takes
      :math:`\max(\max_t|\hat y|,\ \max_{t \ge 6\tau}(|\hat y| + W\int_t^\infty|h_k|))`: the
      record after six time constants for sure (the start then 0.8 % of a resonant response),
      the first six as the prefix estimates them. A stretch shorter than six time constants
      and two periods gives no figure (a fresh-eyes review found 0.75 of the exact response on
      60 s of a mode with τ = 53 s).
    * the cosine bounds what a grid four times finer than the samples can miss of a response
      dominated by the mode's own frequency.
    * :math:`\bar a_n = \min\big((2/\pi)\Delta P,\; 2 m \Delta P\,g(n f_0)/(\pi n)\big)` bounds
      line n of any power within the declared envelope :math:`\Delta P` that crosses between
      its levels :math:`m` times a period (a line is at most :math:`(2/\pi)` times the swing,
      and at most the total variation per period over :math:`\pi n`; with ramps of at least
      :math:`r` proven, :math:`g = \min(1, 1/(\pi f r))` as above: the power's slope then
      rises to at most :math:`\Delta P/r` and back at each of the :math:`2m` edges, a total
      variation of :math:`4m\Delta P/r` per period, and integrating by parts twice a line is
      at most :math:`2\,TV(\dot p)/(T\omega_n^2) = 2m\Delta P/(\pi^2 n^2 f_0 r)`); lines
      "unseen" are those above the meter's Nyquist frequency or in the bins an averaging
      meter hides, each at the least frequency of its jitter spread, where :math:`|H_k|`
      (falling above :math:`f_k`) is largest. The sum is taken to :math:`10^4` harmonics; its
      tail is below :math:`10^{-4}` of it. Every line at its worst phase at once is more than
      any wave can do: the lines' phases are the edges'. The response to the unseen lines is
      the edges' kernel :math:`K` (the response to a unit step's unseen lines) summed over the
      edges, and a power that rises by at most :math:`m\Delta P` and falls by as much a period
      drives it by at most :math:`m\Delta P(\max K - \min K)`, reached by jumps at the
      kernel's extremes (:func:`_kernel_bound`, with margins for its grid and the jitter
      spread; with ramps proven, the same for the slope's kernel). The least of the three
      bounds is taken: about two thirds of the lines' sum above a meter's Nyquist frequency.

The edges' figure (:func:`edge_model`, :func:`edge_error_var`)
    Where the record proves no ramp for the figure above (:func:`ramp_time_s` is 0: at 10 Hz
    with ramps of half a sample the crossings' phases cluster and its check of every quarter
    fails) but shows a two-level wave with linear edges whose sampling phases walk
    (:func:`edge_model`'s evidence; a record without gaps, an instantaneous meter), its
    samples say more than the band-limited signal they define: each edge lies between its
    last sample at one level and its first at the other, and a sample on its ramp places it
    to within the ramp's uncertainty. The band-limited signal instead locates an edge without
    a sample on its ramp only to :math:`\pm(\Delta t - r)/2` and puts the rest of its
    spectrum on aliases and unseen lines. Where the ramps are proven the figure above stands
    (at 20 Hz 1.010-1.071 of the exact response; the edges' figure there, 1.005-1.014, rests
    almost wholly on the meter's noise, and one held-out record of eighteen gave 0.999). So
    the wave is rebuilt from its edges (the levels of
    :func:`level_crossings`, linear edges of :math:`\hat r` about each midpoint), taken as its
    exact means over the cells of a grid :data:`EDGE_REFINE` times finer than the samples (the
    cells' sinc undone), plus the residual (the samples less the rebuilt wave: the noise,
    the levels' drifts) band-limited onto that grid, and driven through each mode as above
    (warm-up, grid four times finer). The rebuilt wave carries all of its harmonics: no line
    is unseen and nothing of it aliases. What differs from the true response is where the
    edges really are, and the residual's own disturbance :math:`\sigma_r` (as above, of the
    residual). An edge with a sample on its ramp is placed by it to within the meter's noise
    and the ramp's count: a random error, to first order an impulse :math:`\mp J\delta_i`,
    whose variance :math:`\sigma_E^2(t)` :func:`edge_error_var` bounds from each edge's own
    uncertainty and the correlations the record shows. An edge without one lies somewhere in
    an interval the samples cannot narrow (:func:`_midpoint_interval`: between its last
    sample at the old level and its first at the new one, less what a ramp of at least
    :math:`r_\mathrm{lo}` must take of them, as the two readings and the noise at the levels
    allow): that is not an error of the meter but a property of the power the samples do
    not show, and powers with the edges anywhere in their intervals give *identical samples*
    (tests/test_verify_information_limit.py). The response is a sum of the edges' terms, so
    over every placement its departure from :math:`\hat y(t)` reaches from the sum over those
    edges of each one's least, :math:`L_-(t)`, to the sum of each one's most, :math:`L_+(t)`
    (:func:`edge_location_range`, exact in the model: no linearisation), and :math:`|y| \le
    \max(\hat y + L_+, -\hat y - L_-)`. The upper figure is the largest over the record of
    that plus :math:`2\sqrt{\sigma_r^2 + \sigma_E^2}` (with the start's allowance as
    above after six time constants, before the grid's cosine): not optimistic for any power
    of two levels with linear ramps the samples allow, to within the statistical terms (the
    noise, and the ramp's count :math:`r_\mathrm{lo}`, :math:`r_\mathrm{hi} = 2\hat r -
    r_\mathrm{lo}`, whose two standard errors held in nine of twelve records). The central
    figure is the largest :math:`|\hat y|`, every such edge at the middle of its interval.
    Neglected: an edge's shape against a linear ramp of :math:`\hat r` (no area, no first
    moment for an edge symmetric about its midpoint). With 2σ of the location errors instead
    of :math:`L` (the figure before, a 95 % bound if the edges' places were random in their
    intervals) the figure was below the largest response of a power with the same samples
    (14.9 against 15.7 mHz, T = 2.5 s at 10 Hz). What no method can take from these samples
    is where those edges lie: about half of them at 10 Hz with ramps of half a sample; off
    resonance (T = 2.5 s, a 12 mHz response) the powers with the same samples reach from 0.90
    to 1.30 of the true response, so no figure that is never optimistic can be within 1.10 of
    it there (benchmarks/results/verify-10hz.json).

The bound :func:`envelope_bound_s`
    Whatever its shape, jitter or meter, a power that stays within :math:`[P_\mathrm{lo},
    P_\mathrm{hi}]` drives the mode's speed by at most :math:`(\Delta P/2)\int_0^\infty
    |h_k(t)|\,dt` (the input less the midpoint is at most :math:`\Delta P/2` in magnitude; a
    constant input's speed response dies out), :math:`h_k` the speed's impulse response. It is
    reached by the bang-bang input at resonance, so no bound from the envelope alone is lower.

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", eq. (3)-(5): the forced two-area swing equation (``../shared/paper``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "EdgeModel",
    "TracePeaks",
    "edge_error_var",
    "edge_location_range",
    "edge_model",
    "envelope_bound_s",
    "level_crossings",
    "ramp_time_s",
    "speed_transfer_s",
    "trace_mode_peaks",
]

#: Time constants of warm-up before the record (the wrap of the circular convolution leaves
#: e^-8 of the response).
WARMUP_TIME_CONSTANTS = 8.0
#: Time constants after a stretch's start from which its response is taken as sure (the unknown
#: start then at most e^-6 of the envelope's response, about 0.8 % of a resonant one).
SETTLE_TIME_CONSTANTS = 6.0
#: Response grid, this many points per sample interval.
UPSAMPLE = 4
#: Standard deviations of the disturbance allowed for at the peak.
DISTURBANCE_SIGMAS = 2.0
#: Harmonics summed in the bound of the unseen lines.
MAX_HARMONIC = 10_000
#: Fraction of the swing at either end of an edge left out of the ramp measurement (the middle
#: 80 % of the swing is where the edges' samples are counted).
RAMP_BAND = 0.1
#: Edges needed before the record's ramps count as evidence.
RAMP_MIN_EDGES = 50
#: Largest correlation allowed between the location errors of edges whole periods apart (one
#: to EDGE_LAGS/2 periods) for the edges' figure (their sampling phases then walk, and a meter
#: whose phases recur within that many periods is in step; :func:`edge_model`).
PHASE_WALK_CORRELATION = 0.5
#: Edges apart up to which the correlation of their location errors is measured.
EDGE_LAGS = 16
#: The edges' figure takes the rebuilt wave on a grid this many times finer than the samples.
EDGE_REFINE = 4
#: Edges per block for the standard error of the ramp count (:func:`edge_model`).
EDGE_BLOCK = 16
#: The edges' figure evaluates its location bound at the response's own instants wherever the
#: sum with the bound interpolated from 32 points a mode period comes within this fraction of
#: its largest (sound while the interpolation's error is below half of it, as it is by far:
#: the bound is a sum of smooth ringings at the mode's frequency, between whose points a
#: straight line errs by about (2 pi / 32)^2 / 8 = 0.5 % of the bound, itself a fraction of
#: the sum).
EDGE_RECHECK = 0.02


def speed_transfer_s(
    f_hz: ArrayLike, mode_frequency_hz: ArrayLike, damping_ratio: ArrayLike
) -> NDArray:
    r"""Modal speed per unit forcing, :math:`j\omega/(\omega_k^2-\omega^2+2j\zeta_k\omega_k\omega)`
    [s] (complex).

    Times :math:`|b_a b_o| f_s / (2 E_\mathrm{eq})` it is the frequency deviation per watt:
    its magnitude is eq. (5) of [1]_ (:func:`advisor.grid.frequency_gain_hz_per_w`).
    """
    w = 2.0 * math.pi * np.asarray(f_hz, float)
    wk = 2.0 * math.pi * np.asarray(mode_frequency_hz, float)
    zeta = np.asarray(damping_ratio, float)
    return 1j * w / (wk**2 - w**2 + 2j * zeta * wk * w)


def envelope_bound_s(mode_frequency_hz: ArrayLike, damping_ratio: ArrayLike) -> NDArray:
    r""":math:`\int_0^\infty |h_k(t)|\,dt` of the modal speed's impulse response [s].

    With :math:`\sigma = \zeta\omega_k`, :math:`\omega_d = \omega_k\sqrt{1-\zeta^2}`, the speed
    after a unit impulse is :math:`h = \dot x` with :math:`x = e^{-\sigma t}\sin(\omega_d t)/
    \omega_d`. :math:`h` changes sign where :math:`x` is extreme, at :math:`t_m = (\arctan
    (\omega_d/\sigma) + m\pi)/\omega_d`, where :math:`|x(t_m)| = A q^m`, :math:`A =
    e^{-\sigma t_0}/\omega_k`, :math:`q = e^{-\sigma\pi/\omega_d}` (:math:`\sin(\omega_d t_0)
    = \omega_d/\omega_k`). The integral of :math:`|\dot x|` is the total variation of
    :math:`x`: :math:`A + \sum_m A q^m (1 + q) = 2A/(1-q)`. For small :math:`\zeta` it tends to
    :math:`2/(\pi\zeta\omega_k)`, so that :math:`(\Delta P/2)` times it is the resonant
    response :math:`\Delta P/(\pi\zeta\omega_k)` of a square wave of even duty (its fundamental
    :math:`(2/\pi)\Delta P` through :math:`1/(2\zeta\omega_k)`): the bang-bang input reaches
    the bound. Only underdamped modes (:math:`0 < \zeta < 1`).
    """
    wk = 2.0 * math.pi * np.asarray(mode_frequency_hz, float)
    zeta = np.asarray(damping_ratio, float)
    sigma = zeta * wk
    wd = wk * np.sqrt(1.0 - zeta**2)
    t0 = np.arctan2(wd, sigma) / wd
    a = np.exp(-sigma * t0) / wk
    q = np.exp(-sigma * math.pi / wd)
    return 2.0 * a / (1.0 - q)


def level_crossings(
    time_s: NDArray, power_w: NDArray
) -> tuple[float, float, NDArray, NDArray, float]:
    """Two-level structure of a trace: ``(low_w, high_w, rising_s, falling_s, duty)``.

    The levels are the medians of the samples below and above the midpoint of the 2nd and 98th
    percentiles, refined twice about their own midpoint. ``rising_s`` and ``falling_s`` are the
    instants the power passes that midpoint upwards and downwards (linear between the two
    samples on either side, so a meter in step with the wave does not quantise them), counted
    with a hysteresis of a quarter of the swing so that noise makes no crossings. ``duty`` is
    the time above the midpoint over the whole cycles between the first and the last rise:
    exact for a wave of two levels with ramps symmetric about the midpoint, whatever its
    jitter (NaN with fewer than two rises).
    """
    t = np.asarray(time_s, float)
    p = np.asarray(power_w, float)
    lo, hi = (float(v) for v in np.percentile(p, [2.0, 98.0]))
    mid = 0.5 * (lo + hi)
    for _ in range(2):
        below, above = p[p <= mid], p[p > mid]
        if below.size == 0 or above.size == 0:
            return lo, hi, np.empty(0), np.empty(0), math.nan
        lo, hi = float(np.median(below)), float(np.median(above))
        mid = 0.5 * (lo + hi)
    band = 0.25 * (hi - lo)
    # hysteresis: the state flips only once the power passes mid +- band
    state = np.full(p.size, -1, dtype=int)
    state[p >= mid + band] = 1
    state[p <= mid - band] = 0
    idx = np.flatnonzero(state >= 0)
    if idx.size == 0:
        return lo, hi, np.empty(0), np.empty(0), math.nan
    held = state[idx][np.clip(np.searchsorted(idx, np.arange(p.size), side="right") - 1, 0, None)]
    flips = np.flatnonzero(held[1:] != held[:-1]) + 1
    above_mid = p > mid
    rising, falling = [], []
    for i in flips:
        up = held[i] == 1
        # the crossing of mid nearest before the flip: k - 1 on one side, k on the other
        k = i
        while k > 0 and above_mid[k - 1] == up:
            k -= 1
        if k == 0:
            continue
        a, b = p[k - 1], p[k]
        at = t[k - 1] + (mid - a) / (b - a) * (t[k] - t[k - 1])
        (rising if up else falling).append(at)
    rising_s, falling_s = np.asarray(rising), np.asarray(falling)
    duty = math.nan
    if rising_s.size >= 2:
        first, last = rising_s[0], rising_s[-1]
        inside = falling_s[(falling_s > first) & (falling_s <= last)]
        starts = rising_s[np.searchsorted(rising_s, inside) - 1]
        duty = float(np.sum(inside - starts) / (last - first))
    return lo, hi, rising_s, falling_s, duty


def ramp_time_s(time_s: NDArray, power_w: NDArray, period_s: float) -> float:
    r"""Least duration of the trace's edges the record proves [s]; 0 without evidence.

    Each edge is taken as a ramp whose steepest slope is its mean slope across the middle of
    the swing (a linear ramp; a smoother edge's high frequencies fall faster still). The time an
    edge spends between :math:`P_\mathrm{lo} + qW` and :math:`P_\mathrm{hi} - qW` (:math:`q` =
    :data:`RAMP_BAND`, :math:`W` the swing of :func:`level_crossings`) is :math:`(1-2q)\,r`;
    at sampling phases spread over the sample interval, the samples an edge puts there number
    :math:`(1-2q)\,r/\Delta t` on average. The mean over the edges less two of its standard
    errors, over :math:`(1-2q)/\Delta t`, is returned.

    The record is evidence only when every sample in the middle of the swing lies on an edge
    (within a tenth of a period of a crossing: nothing else, no spike, step, drift or
    telegraph noise, crosses the middle; an edge cut by the record's start or end is left
    out), the meter's white noise is below a fifth of
    :math:`qW` (noise alone puts no sample there), there are :data:`RAMP_MIN_EDGES` edges or
    more, and the crossings fall at every phase of the sample interval (each quarter holds a
    tenth of them: a meter in step with the wave sees every edge at the same phase, and its
    count says nothing of the ramp). Otherwise 0: edges taken as jumps.
    """
    t = np.asarray(time_s, float)
    p = np.asarray(power_w, float)
    if t.size < 4:
        return 0.0
    lo, hi, rising, falling, _ = level_crossings(t, p)
    width = hi - lo
    cross = np.sort(np.concatenate([rising, falling]))
    if not width > 0 or cross.size < RAMP_MIN_EDGES:
        return 0.0
    d2 = np.diff(p, 2)
    noise_sd = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0)
    if noise_sd > RAMP_BAND * width / 5.0:
        return 0.0
    # the sampling phase of each crossing: where between its two samples it falls
    k = np.clip(np.searchsorted(t, cross), 1, t.size - 1)
    phase = (cross - t[k - 1]) / (t[k] - t[k - 1])
    quarters = np.bincount(np.clip((4.0 * phase).astype(int), 0, 3), minlength=4)
    if quarters.min() < 0.1 * cross.size:
        return 0.0
    inside = (p > lo + RAMP_BAND * width) & (p < hi - RAMP_BAND * width)
    # an edge cut by the record's start or end has no crossing: its samples are left out
    reach = 0.1 * period_s
    inside &= (t >= cross[0] - reach) & (t <= cross[-1] + reach)
    t_in = t[inside]
    j = np.clip(np.searchsorted(cross, t_in), 1, cross.size - 1)
    nearer = np.where(np.abs(t_in - cross[j - 1]) <= np.abs(cross[j] - t_in), j - 1, j)
    if np.any(np.abs(t_in - cross[nearer]) > reach):
        return 0.0
    counts = np.bincount(nearer, minlength=cross.size).astype(float)
    step = float(np.mean(np.diff(t)))
    per_count = step / (1.0 - 2.0 * RAMP_BAND)
    low = counts.mean() - 2.0 * counts.std(ddof=1) / math.sqrt(cross.size)
    return max(0.0, low * per_count)


@dataclass(frozen=True)
class EdgeModel:
    """A two-level trace rebuilt from its edges (:func:`edge_model`).

    Attributes
    ----------
    mid_s : numpy.ndarray
        Each edge's midpoint, where it crosses half the swing [s], in time order.
    sign : numpy.ndarray
        +1 for a rise, -1 for a fall.
    sd_s : numpy.ndarray
        Standard deviation allowed for each midpoint's error [s] (for an edge without a sample
        on its ramp, of a place uniform over its widest interval: for the correlations; the
        edges' figure bounds its place by :attr:`half_s` instead).
    half_s : numpy.ndarray
        Half-width of the interval the midpoint of an edge without a sample on its ramp lies
        in, about :attr:`mid_s` (which is the interval's middle); 0 for an edge with one [s].
    correlation : numpy.ndarray
        Bound of the correlation of two edges' errors, shape (EDGE_LAGS, 2): row k - 1 for
        edges k apart, column 0 where the first is a rise, 1 a fall [-].
    ramp_s : float
        Duration of the rebuilt edges (the count's estimate) [s].
    ramp_low_s : float
        The ramp the record proves (the count less two standard errors) [s].
    low_w, high_w : float
        The levels [W].
    step_s : float
        The sample interval [s].
    noise_w : float
        Standard deviation of the meter's white noise [W].
    """

    mid_s: NDArray
    sign: NDArray
    sd_s: NDArray
    half_s: NDArray
    correlation: NDArray
    ramp_s: float
    ramp_low_s: float
    low_w: float
    high_w: float
    step_s: float
    noise_w: float

    def power_w(self, at_s: NDArray) -> NDArray:
        """The rebuilt power at instants ``at_s``: linear edges of :attr:`ramp_s` about each
        midpoint, the levels between [W]."""
        half = 0.5 * self.ramp_s
        knots = np.stack([self.mid_s - half, self.mid_s + half], axis=1).ravel()
        rise = self.sign > 0
        levels = np.stack([np.where(rise, 0.0, 1.0), np.where(rise, 1.0, 0.0)], axis=1).ravel()
        return self.low_w + (self.high_w - self.low_w) * np.interp(at_s, knots, levels)


def edge_model(time_s: NDArray, power_w: NDArray) -> EdgeModel | None:
    r"""The trace as a two-level wave with linear edges, each located from its samples, and
    the error allowed for each location; None where the record does not show such a wave
    whose edges walk over the sampling phases (module doc, "the edges' figure").

    Evidence (else None): :data:`RAMP_MIN_EDGES` edges or more, rises and falls alternating;
    the meter's white noise below a fifth of :math:`qW` (:data:`RAMP_BAND` q, W the swing);
    every sample in the middle of the swing on an edge (between the last sample at one level
    and the first at the other, around a crossing), none of them going back; and the edges
    one to eight whole periods apart with correlations of at most
    :data:`PHASE_WALK_CORRELATION` (below: a meter whose sampling phases recur within eight
    periods, as one of 33.3 samples a period does every three, is in step with the wave).

    Each edge lies between its last sample at the old level, :math:`t_a` (within qW of it),
    and its first at the new one, :math:`t_b`; the samples between are on the ramp. The ramp
    is linear, of duration r: the samples an edge puts in the middle :math:`(1-2q)` of the
    swing number :math:`(1-2q)r/\Delta t` on average when the edges fall at every sampling
    phase, so their mean count gives :math:`\hat r` and, less two standard errors (from the
    means of blocks of :data:`EDGE_BLOCK` edges: neighbouring edges see nearby sampling
    phases), :math:`r_\mathrm{lo}`. That bound is statistical: in three of twelve records of
    one wave it was above the true ramp, by at most 6 %, which narrows an edge's interval
    by about 1 ms of its half-width of 30. An edge with a sample at a fraction u of
    its swing has its midpoint at :math:`t_s + (1/2 - u) r`: it is taken at :math:`\hat r`
    (the mean over its samples), with a standard deviation :math:`|1/2 - u|\,(\hat r -
    r_\mathrm{lo}) + \hat r\,\sigma_n/W`. An edge without one has its midpoint somewhere in
    the interval :func:`_midpoint_interval` gives (within :math:`[t_a + r(1/2 - q),\ t_b -
    r(1/2 - q)]`, narrowed by what the two readings at the levels show); it is taken at the
    interval's middle, its half-width :attr:`EdgeModel.half_s`, which the edges' figure
    bounds for sure (:func:`edge_location_range`). For the correlations below its standard
    deviation is that of a place uniform over the widest interval, :math:`r = r_\mathrm{lo}`,
    :math:`q`: half-width over :math:`\sqrt 3`.

    Correlations: an edge's error is a function g of its sampling phase :math:`\phi`; two
    edges a time d apart with d's random part Gaussian of standard deviation s have
    :math:`|\mathrm{corr}| \le e^{-2\pi^2 s^2/\Delta t^2}` (g's first Fourier term decays
    slowest). s is measured per lag k = 1..:data:`EDGE_LAGS` and kind of first edge, against
    the next interval of the same kind that does not overlap it, k edges on rounded up to
    whole periods, :math:`k'` (so a slow drift of the period does not count as random):
    :math:`s^2 = \mathrm{var}(d_{i+k'} - d_i)/2` less the variance the errors themselves add.
    A meter in step with the wave sees every edge at the same phases: s = 0, correlation 1.
    """
    t = np.asarray(time_s, float)
    p = np.asarray(power_w, float)
    if t.size < 8:
        return None
    step = float(np.median(np.diff(t)))
    lo, hi, rising, falling, _ = level_crossings(t, p)
    width = hi - lo
    cross = np.concatenate([rising, falling])
    sign = np.concatenate([np.ones(rising.size), -np.ones(falling.size)])
    order = np.argsort(cross)
    cross, sign = cross[order], sign[order]
    if not width > 0 or cross.size < RAMP_MIN_EDGES or np.any(sign[1:] == sign[:-1]):
        return None
    d2 = np.diff(p, 2)
    noise_sd = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0)
    if noise_sd > RAMP_BAND * width / 5.0:
        return None
    u = (p - lo) / width
    inside = (u > RAMP_BAND) & (u < 1.0 - RAMP_BAND)
    claimed = np.zeros(t.size, bool)
    bounds, counts, levels, kept, ends = [], [], [], [], []
    for c, s in zip(cross, sign, strict=True):
        k = int(np.clip(np.searchsorted(t, c), 1, t.size - 1))
        a, b = k - 1, k
        while a >= 0 and inside[a]:
            a -= 1
        while b < t.size and inside[b]:
            b += 1
        if a < 0 or b >= t.size:
            claimed[max(a, 0) : b] = True  # an edge cut by the record's start or end: left out
            continue
        start, end = (u[a], u[b]) if s > 0 else (1.0 - u[a], 1.0 - u[b])
        if start > RAMP_BAND or end < 1.0 - RAMP_BAND:
            return None  # an edge that goes back
        on = np.arange(a + 1, b)
        progress = u[on] if s > 0 else 1.0 - u[on]
        if np.any(np.diff(progress) < 0):
            return None
        claimed[on] = True
        kept.append(s)
        bounds.append((t[a], t[b]))
        ends.append((start, end))
        counts.append(on.size)
        levels.append((t[on], progress))
    sign = np.asarray(kept, float)
    n_edges = sign.size
    if n_edges < RAMP_MIN_EDGES:
        return None
    # a sample in the middle of the swing off every edge (before the first edge and after the
    # last, the record's start and end may cut one: those samples are left out)
    span = (t >= bounds[0][0]) & (t <= bounds[-1][1])
    if np.any(inside & ~claimed & span):
        return None
    count = np.asarray(counts, float)
    per_count = step / (1.0 - 2.0 * RAMP_BAND)
    r_hat = float(count.mean()) * per_count
    # the standard error from the means of blocks of edges: neighbouring edges see nearby
    # sampling phases, so their counts are not independent
    blocks = count[: n_edges - n_edges % EDGE_BLOCK].reshape(-1, EDGE_BLOCK).mean(axis=1)
    se = float(blocks.std(ddof=1)) / math.sqrt(blocks.size)
    r_lo = max(0.0, float(count.mean()) - 2.0 * se) * per_count
    mid, sd, half = np.empty(n_edges), np.empty(n_edges), np.zeros(n_edges)
    # an edge without a sample in the middle of its swing: what its two samples at the levels
    # show of its progress, to within three standard deviations of the meter's noise at the
    # levels, places its midpoint (module doc, "the edges' figure")
    slack = 3.0 * _level_noise(u, RAMP_BAND)
    r_hi = 2.0 * r_hat - r_lo
    for i, ((ta, tb), (ts, prog), (u_a, u_b)) in enumerate(zip(bounds, levels, ends, strict=True)):
        room = r_lo * (0.5 - RAMP_BAND)
        if ts.size:
            est = ts + (0.5 - prog) * r_hat
            mid[i] = float(np.clip(est.mean(), ta + room, tb - room))
            sd[i] = float(np.abs(0.5 - prog).max()) * (r_hat - r_lo) + r_hat * noise_sd / width
        else:
            early, late = _midpoint_interval(ta, tb, u_a, 1.0 - u_b, slack, r_lo, r_hi)
            mid[i] = 0.5 * (early + late)
            half[i] = 0.5 * (late - early)
            sd[i] = max(0.0, 0.5 * (tb - ta) - room) / math.sqrt(3.0)
    corr = _phase_correlation(mid, sign, sd, step)
    if corr is None or corr[1::2].max() > PHASE_WALK_CORRELATION:
        return None
    return EdgeModel(mid, sign, sd, half, corr, r_hat, r_lo, lo, hi, step, noise_sd)


def _level_noise(u: NDArray, band: float) -> float:
    """Standard deviation of the meter's white noise at the levels, over the swing [-]: from
    the median of the second differences of three samples in a row at one level (within
    ``band`` of it: the samples of an edge, which inflate the second differences of the whole
    record, are left out); ``band`` itself with fewer than eight such triples."""
    low, high = u <= band, u >= 1.0 - band
    same = (low[:-2] & low[1:-1] & low[2:]) | (high[:-2] & high[1:-1] & high[2:])
    d2 = np.diff(u, 2)[same]
    if d2.size < 8:
        return band
    return 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0)


def _midpoint_interval(ta, tb, done_a, left_b, slack, r_lo, r_hi):
    r"""Where the midpoint of an edge without a sample in the middle of its swing lies:
    ``(earliest, latest)`` [s].

    The edge has done :math:`p_a` of its swing at its last sample at the old level,
    :math:`t_a`, and has :math:`p_b` of it left at its first at the new one, :math:`t_b`; as
    read (``done_a``, ``left_b``) each is within ``slack`` (three noise standard deviations,
    over the swing) of the truth, and at most :data:`RAMP_BAND`. A linear ramp of r has its
    midpoint at :math:`t_a + r(1/2 - p_a) = t_b - r(1/2 - p_b)`, r within
    :math:`[r_\mathrm{lo}, r_\mathrm{hi}]`: so at least :math:`t_a + r_\mathrm{lo}(1/2 -
    p_a^+)` and at most :math:`t_b - r_\mathrm{lo}(1/2 - p_b^+)`; where the reading proves the
    ramp under way at :math:`t_a` (:math:`p_a^- > 0`), also at most :math:`t_a +
    r_\mathrm{hi}(1/2 - p_a^-)`, and where it proves it not done at :math:`t_b`, at least
    :math:`t_b - r_\mathrm{hi}(1/2 - p_b^-)` (:math:`p^\pm` the reading plus or less the
    slack, clipped to :math:`[0, q]`). Where the bounds cross (the statistical ramps or slack
    too narrow for this edge) both are their middle."""
    a_lo, a_hi = (min(RAMP_BAND, max(0.0, done_a + d * slack)) for d in (-1.0, 1.0))
    b_lo, b_hi = (min(RAMP_BAND, max(0.0, left_b + d * slack)) for d in (-1.0, 1.0))
    early = ta + r_lo * (0.5 - a_hi)
    late = tb - r_lo * (0.5 - b_hi)
    if a_lo > 0.0:
        late = min(late, ta + r_hi * (0.5 - a_lo))
    if b_lo > 0.0:
        early = max(early, tb - r_hi * (0.5 - b_lo))
    if late < early:
        early = late = 0.5 * (early + late)
    return early, late


def _phase_correlation(mid, sign, sd, step):
    """Bound of the correlation of the errors of edges k = 1..EDGE_LAGS apart, per kind of the
    first edge (:func:`edge_model`); None with too few intervals to tell."""
    corr = np.ones((EDGE_LAGS, 2))
    for k in range(1, EDGE_LAGS + 1):
        if mid.size < k + 8:
            return None
        d = mid[k:] - mid[:-k]
        err = sd[k:] ** 2 + sd[:-k] ** 2
        first = sign[:-k]
        # against the next interval of the same kind that does not overlap it (k edges on,
        # rounded up to whole periods): a slow drift of the period cancels, the walk does not
        h = (k + k % 2) // 2
        for col, kind in enumerate((1.0, -1.0)):
            dk, ek = d[first == kind], err[first == kind]
            if dk.size < h + 4:
                return None
            white = 0.5 * float(np.var(dk[h:] - dk[:-h]))
            s2 = max(0.0, white - float(np.mean(0.5 * (ek[h:] + ek[:-h]))))
            corr[k - 1, col] = math.exp(-2.0 * math.pi**2 * s2 / step**2)
    return corr


def _impulse_response(t_s: NDArray, fk: float, zeta: float) -> NDArray:
    r"""The modal speed's impulse response :math:`h_k(t)` [-] (per unit forcing), 0 before
    0 (:func:`envelope_bound_s`: :math:`\dot x`, :math:`x = e^{-\sigma t}\sin(\omega_d t)/
    \omega_d`)."""
    wk = 2.0 * math.pi * fk
    sigma, wd = zeta * wk, wk * math.sqrt(1.0 - zeta**2)
    tt = np.maximum(t_s, 0.0)
    h = np.exp(-sigma * tt) * (np.cos(wd * tt) - sigma / wd * np.sin(wd * tt))
    return np.where(t_s >= 0.0, h, 0.0)


def edge_error_var(model: EdgeModel, fk: float, zeta: float, at_s: NDArray) -> NDArray:
    r"""Variance allowed for the response to the edges' location errors at instants ``at_s``
    [(W s)^2 per unit forcing squared] (module doc, "the edges' figure").

    An edge of height J located :math:`\delta` late moves :math:`J\delta` of energy by
    :math:`\delta`: to first order an impulse :math:`\mp J\delta` at the edge, a response
    :math:`\mp J\delta\,h_k(t - m_i)`. With each error's standard deviation
    :math:`\sigma_i` (:attr:`EdgeModel.sd_s`) and the correlation of two at most
    :math:`\rho_{ij}` in magnitude (:attr:`EdgeModel.correlation`), whatever its sign, the
    variance at t is at most

    .. math::

        \sum_i a_i^2\sigma_i^2 + 2\sum_{i<j}|a_i a_j|\,\sigma_i\sigma_j\rho_{ij},
        \qquad a_i = J\,h_k(t - m_i),

    edges more than :data:`EDGE_LAGS` apart taken as independent (the record shows their
    phases do not recur within eight periods, and a walk's correlation falls as a power of the
    periods between); the meter's noise on the samples that locate an edge
    adds :math:`(\hat r\sigma_n/W)^2` per edge. Edges more than
    :data:`WARMUP_TIME_CONSTANTS` time constants back are left out (:math:`e^{-16}` of their
    variance). The signs are not trusted: a fall and the next rise seen at nearly the same
    sampling phase have nearly the same error, which partly cancels, but by how much the
    record does not show. Measured over 24 clock phases at the peaks of the response
    (tests/test_modal_trace.py): the error 0.6-0.9 of this standard deviation (root mean
    square); the clock phases' own mean square at the located midpoints, signs trusted, was
    1.33 of it.
    """
    width = model.high_w - model.low_w
    at = np.asarray(at_s, float)
    tau = 1.0 / (zeta * 2.0 * math.pi * fk)
    out = np.empty(at.size)
    kind = np.where(model.sign > 0, 0, 1)
    reach = WARMUP_TIME_CONSTANTS * tau
    order = np.argsort(at)
    for lo in range(0, at.size, 512):
        pick = order[lo : lo + 512]
        chunk = at[pick]
        # the edges that reach this chunk, and EDGE_LAGS more either side for the pairs
        first = max(0, int(np.searchsorted(model.mid_s, chunk.min() - reach)) - EDGE_LAGS)
        last = min(model.mid_s.size, int(np.searchsorted(model.mid_s, chunk.max())) + EDGE_LAGS)
        mid, sd, kinds = model.mid_s[first:last], model.sd_s[first:last], kind[first:last]
        lag = chunk[:, None] - mid[None, :]
        a = width * _impulse_response(lag, fk, zeta) * (lag <= reach)
        b = np.abs(a) * sd[None, :]
        var = np.sum(b**2, axis=1)
        for k in range(1, min(EDGE_LAGS, mid.size - 1) + 1):
            rho = model.correlation[k - 1, kinds[:-k]]
            var = var + 2.0 * np.sum(b[:, :-k] * b[:, k:] * rho[None, :], axis=1)
        noise = (model.ramp_s * model.noise_w / width) ** 2 * np.sum(a**2, axis=1)
        out[pick] = var + noise
    return out


#: Points over an edge's interval at which its response is evaluated for the location bound
#: (:func:`edge_location_range`), ends included.
LOCATION_POINTS = 9


def _ramp_response(u_s: NDArray, fk: float, zeta: float, ramp_s: float) -> NDArray:
    r"""The modal speed after a unit step spread linearly over ``ramp_s`` about u = 0 [s] (per
    unit forcing): :math:`R(u) = (Q(u + r/2) - Q(u - r/2))/r`, :math:`Q(w) = (1 -
    e^{-\sigma w}(\cos\omega_d w + (\sigma/\omega_d)\sin\omega_d w))/\omega_k^2` the integral
    of the step's speed :math:`e^{-\sigma w}\sin(\omega_d w)/\omega_d` (0 before 0); the
    step's speed itself where ``ramp_s`` is 0."""
    wk = 2.0 * math.pi * fk
    sigma, wd = zeta * wk, wk * math.sqrt(1.0 - zeta**2)

    def step(w):
        ww = np.maximum(w, 0.0)
        return np.exp(-sigma * ww) * np.sin(wd * ww) / wd

    def integral(w):
        ww = np.maximum(w, 0.0)
        return (1.0 - np.exp(-sigma * ww) * (np.cos(wd * ww) + sigma / wd * np.sin(wd * ww))) / (
            wk * wk
        )

    if ramp_s <= 1e-9:
        return step(u_s)
    return (integral(u_s + 0.5 * ramp_s) - integral(u_s - 0.5 * ramp_s)) / ramp_s


def edge_location_range(
    model: EdgeModel, fk: float, zeta: float, at_s: NDArray
) -> tuple[NDArray, NDArray]:
    r"""The least and the most the edges without a sample on their ramps can move the
    response at instants ``at_s`` from the rebuilt wave's, wherever in their intervals they
    lie: ``(least, most)`` [W s per unit forcing] (module doc, "the edges' figure").

    Edge i (height :math:`\pm J`, a linear ramp of :math:`\hat r`, its midpoint in
    :math:`m_i \pm h_i`, :attr:`EdgeModel.half_s`) puts :math:`\pm J R(t - m_i - \delta_i)`
    into the response (:func:`_ramp_response`). The response is a sum over the edges, each
    term a function of its own :math:`\delta_i` only, so over every placement of the edges in
    their intervals its departure at t from the rebuilt wave's (every :math:`\delta_i = 0`)
    reaches exactly from :math:`\sum_i \min_{\delta_i} d_i` to :math:`\sum_i
    \max_{\delta_i} d_i`, :math:`d_i = \pm J (R(t - m_i - \delta_i) - R(t - m_i))` (each edge
    at its own worst place for that instant; no linearisation). Each extreme is taken over
    :data:`LOCATION_POINTS` points of the interval, spacing d, widened by what lies between
    them: :math:`(d^2/8)\,J\max|R''|` where the ramp's window is past the edge for every
    :math:`\delta_i` (:math:`R'' = (h(u + r/2) - h(u - r/2))/r`, at most
    :math:`\omega_k^2/\omega_d\,e^{-\sigma u_-}`, :math:`u_-` the window's nearest point), else
    :math:`(d/2)\,J\max|R'|`, :math:`|R'| \le \max|h_k| \le \omega_k/\omega_d` (the edge itself
    within reach of t). Edges more than :data:`WARMUP_TIME_CONSTANTS` time constants back are
    left out (their response below :math:`e^{-8}` of an edge's).
    """
    width = model.high_w - model.low_w
    at = np.asarray(at_s, float)
    wk = 2.0 * math.pi * fk
    sigma, wd = zeta * wk, wk * math.sqrt(1.0 - zeta**2)
    reach = WARMUP_TIME_CONSTANTS / sigma
    free = model.half_s > 0
    mid, half, sign = model.mid_s[free], model.half_s[free], model.sign[free]
    ramp = model.ramp_s
    least, most = np.zeros(at.size), np.zeros(at.size)
    if mid.size == 0:
        return least, most
    frac = np.linspace(-1.0, 1.0, LOCATION_POINTS)
    spacing = 2.0 * half / (LOCATION_POINTS - 1)
    order = np.argsort(at)
    for lo in range(0, at.size, 256):
        pick = order[lo : lo + 256]
        chunk = at[pick]
        first = int(np.searchsorted(mid, chunk.min() - reach))
        last = int(np.searchsorted(mid, chunk.max() + half.max() + ramp))
        m, h, d, j = mid[first:last], half[first:last], spacing[first:last], sign[first:last]
        u = chunk[:, None] - m[None, :]
        base = _ramp_response(u, fk, zeta, ramp)
        low, high = np.zeros(u.shape), np.zeros(u.shape)
        for c in frac:
            dep = j[None, :] * (_ramp_response(u - c * h[None, :], fk, zeta, ramp) - base)
            low, high = np.minimum(low, dep), np.maximum(high, dep)
        nearest = u - h[None, :] - 0.5 * ramp
        between = np.where(
            nearest > 0.0,
            d[None, :] ** 2 / 8.0 * wk * wk / wd * np.exp(-sigma * np.maximum(nearest, 0.0)),
            0.5 * d[None, :] * wk / wd,
        )
        between = np.where(u + h[None, :] + 0.5 * ramp < 0.0, 0.0, between)  # not begun
        keep = u <= reach
        least[pick] = width * ((low - between) * keep).sum(axis=1)
        most[pick] = width * ((high + between) * keep).sum(axis=1)
    return least, most


def _cell_means(model: EdgeModel, start_s: float, step_s: float, size: int) -> NDArray:
    """Means of the rebuilt power over cells ``[start + i step, start + (i+1) step)`` [W]
    (exact: the integral of a piecewise-linear function is piecewise quadratic)."""
    half = 0.5 * model.ramp_s
    knots = np.stack([model.mid_s - half, model.mid_s + half], axis=1).ravel()
    rise = model.sign > 0
    value = np.stack([np.where(rise, 0.0, 1.0), np.where(rise, 1.0, 0.0)], axis=1).ravel()
    edges = start_s + step_s * np.arange(size + 1)
    knots = np.concatenate(
        [[min(edges[0], knots[0]) - 1.0], knots, [max(edges[-1], knots[-1]) + 1.0]]
    )
    value = np.concatenate([[value[0]], value, [value[-1]]])
    seg = np.diff(knots)
    slope = np.where(seg > 0, np.diff(value) / np.where(seg > 0, seg, 1.0), 0.0)
    cum = np.concatenate([[0.0], np.cumsum(value[:-1] * seg + 0.5 * slope * seg**2)])
    j = np.clip(np.searchsorted(knots, edges, side="right") - 1, 0, knots.size - 2)
    dt = edges - knots[j]
    integral = cum[j] + value[j] * dt + 0.5 * slope[j] * dt**2
    level = np.diff(integral) / step_s
    return model.low_w + (model.high_w - model.low_w) * level


def _edge_figure(t, p, model, fk, zeta, tau, period_s, swing_w, grid_step):
    """Central and upper figures of the edges' figure (module doc), per mode: the rebuilt
    wave's cell means on a grid :data:`EDGE_REFINE` times finer than the samples plus the
    residual band-limited onto it, through each mode; the upper figure the largest over the
    record of the response plus twice the root of the residual's disturbance variance and the
    location errors' mean square at that instant."""
    step_f = grid_step / EDGE_REFINE
    grid = t[0] + grid_step * np.arange(round((t[-1] - t[0]) / grid_step) + 1)
    residual = np.interp(grid, t, p) - model.power_w(grid)
    residual = residual - residual.mean()
    size = EDGE_REFINE * grid.size
    spec = np.fft.rfft(residual)
    fine_res = np.fft.irfft(spec, n=size) * EDGE_REFINE
    z = _cell_means(model, grid[0] - 0.5 * step_f, step_f, size) + fine_res
    z = z - z.mean()
    # the residual's own disturbance (noise; what folds onto the modes of what is left)
    _, _, res_sd = _stretch(
        residual, grid_step, fk, zeta, tau, period_s, 0.0, 0.3, swing_w, model.ramp_low_s
    )
    width = max(float(swing_w), model.high_w - model.low_w)
    # the edges with a sample on their ramps keep a statistical error (the meter's noise, the
    # ramp's count); those without one are bounded for sure (edge_location_range)
    sampled = replace(model, sd_s=np.where(model.half_s > 0, 0.0, model.sd_s))
    central = np.full(fk.size, np.nan)
    upper = np.full(fk.size, np.nan)
    for m in range(fk.size):
        if not np.isfinite(res_sd[m]):
            continue
        y, _, _ = _mode_response(
            z, step_f, fk[m], zeta[m], tau[m], period_s, box_s=step_f, signed=True
        )
        rec = np.abs(y)
        t_rec = np.arange(rec.size) * (step_f / UPSAMPLE)
        coarse = np.arange(0.0, t_rec[-1] + 1.0 / (32.0 * fk[m]), 1.0 / (32.0 * fk[m]))
        var_e = np.interp(t_rec, coarse, edge_error_var(sampled, fk[m], zeta[m], grid[0] + coarse))
        least, most = edge_location_range(model, fk[m], zeta[m], grid[0] + coarse)
        # |y| at most the larger of y + most and -(y + least)
        moved = np.maximum(y + np.interp(t_rec, coarse, most), -y - np.interp(t_rec, coarse, least))
        moved = moved - rec
        band = DISTURBANCE_SIGMAS * np.sqrt(res_sd[m] ** 2 + var_e)
        sigma = zeta[m] * 2.0 * math.pi * fk[m]
        start = width * np.exp(-sigma * t_rec) / (sigma * math.sqrt(1.0 - zeta[m] ** 2))
        late = t_rec >= SETTLE_TIME_CONSTANTS * tau[m]
        total = rec + band + np.where(late, start, 0.0)
        # the location bound between the coarse instants is interpolated; where the sum comes
        # within EDGE_RECHECK of its largest it is evaluated at the response's own instants
        near = np.flatnonzero(total + moved >= (1.0 - EDGE_RECHECK) * float((total + moved).max()))
        least, most = edge_location_range(model, fk[m], zeta[m], grid[0] + t_rec[near])
        moved[near] = np.maximum(y[near] + most, -y[near] - least) - rec[near]
        # the central figure from the record the prefix no longer shapes: a first period
        # repeated exactly drives a harmonic on the mode harder than the jittered past did
        # (T = 5 s, its third harmonic on a 0.6 Hz mode: 1.07 of the exact response at the
        # record's start, 1.00 after six time constants)
        central[m] = float(rec[late].max())
        upper[m] = float((total + moved).max())
    return central, upper


def _ramp_gain(f_hz: NDArray, ramp_s: float) -> NDArray:
    r"""Envelope of a linear ramp's spectrum, :math:`\min(1, 1/(\pi f r))` [-] (its
    :math:`|\mathrm{sinc}(f r)|` without the nulls, so that ramps of any duration above
    :math:`r` stay below it)."""
    f = np.asarray(f_hz, float)
    if ramp_s <= 0:
        return np.ones_like(f)
    return np.minimum(1.0, 1.0 / (math.pi * np.maximum(f, 1e-300) * ramp_s))


@dataclass(frozen=True)
class TracePeaks:
    """Peak modal speed of each mode driven by a trace, per unit forcing gain.

    Multiply by :math:`|b_a b_o| f_s/(2E_\\mathrm{eq})` (and nothing else) for a frequency
    deviation [Hz]. Arrays of shape (K,), one per mode, in [W s] (watts through a transfer in
    seconds); NaN where no stretch of the record is long enough.

    Attributes
    ----------
    central : numpy.ndarray
        Largest magnitude of the response to the resolved power (the trace as measured).
    disturbance_std : numpy.ndarray
        Standard deviation of the response to the disturbance (noise, aliases).
    unseen : numpy.ndarray
        Bound of the response to the lines the meter does not resolve.
    upper : numpy.ndarray
        The figure that is not optimistic (module doc).
    stretches : int
        Stretches of the record between gaps that were long enough.
    ramp_s : float
        Least duration of the edges the record proves (:func:`ramp_time_s`), 0 without
        evidence [s].
    edges : int
        Edges of the wave rebuilt for the edges' figure (:func:`edge_model`), which then gives
        ``central`` and ``upper`` (``disturbance_std`` and ``unseen`` stay the samples'
        own); 0 where the record does not show such a wave.
    """

    central: NDArray
    disturbance_std: NDArray
    unseen: NDArray
    upper: NDArray
    stretches: int
    ramp_s: float = 0.0
    edges: int = 0


def trace_mode_peaks(
    time_s: NDArray,
    power_w: NDArray,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    period_s: float,
    swing_bound_w: float,
    *,
    averaging_s: float = 0.0,
    min_meter_gain: float = 0.3,
    crossings_per_period: float = 1.0,
    period_spread: float = 0.0,
    bridge_s: float | None = None,
    declared_lines_w: ArrayLike | None = None,
) -> TracePeaks:
    """The trace through each mode (module doc): central and upper figures per unit gain.

    Parameters
    ----------
    time_s, power_w : numpy.ndarray
        The samples [s], [W] (grid-side, scaled to the job).
    mode_frequency_hz, damping_ratio : array_like
        The modes, shape (K,) [Hz], [-].
    period_s : float
        The trace's period [s]: the warm-up repeats whole periods of it, and the unseen lines
        are its harmonics.
    swing_bound_w : float
        :math:`\\Delta P` of the declared envelope, for the bound of the unseen lines [W].
    averaging_s : float
        Window of the meter's moving average [s]; 0 for an instantaneous meter.
    min_meter_gain : float
        Least gain of the averaging meter that is undone; bins below are dropped [-].
    crossings_per_period : float
        Rises through the midpoint per period (1 for the BSP square wave) [-].
    period_spread : float
        Relative spread of the period (jitter), for the frequency of the unseen lines [-].
    bridge_s : float, optional
        Longest gap joined by a straight line; longer ones cut the record into stretches
        [s]. Default a quarter of the fastest mode's period (at least 2.5 samples).
    declared_lines_w : array_like, optional
        The declared schedule's lines n = 1..N [W]: those the meter cannot show are added to
        the central figure at their worst phase (the central figure then stands for the whole
        wave, not only what the meter saw).
    """
    t = np.asarray(time_s, float)
    p = np.asarray(power_w, float)
    fk = np.atleast_1d(np.asarray(mode_frequency_hz, float))
    zeta = np.atleast_1d(np.asarray(damping_ratio, float))
    step = float(np.median(np.diff(t)))
    bridge = bridge_s if bridge_s is not None else max(0.25 / float(fk.max()), 2.5 * step)
    cuts = np.flatnonzero(np.diff(t) > bridge) + 1
    tau = 1.0 / (zeta * 2.0 * math.pi * fk)
    # an averaging meter makes ramps of its own: its record proves nothing of the power's edges
    ramp = ramp_time_s(t, p, period_s) if averaging_s <= 0 else 0.0
    central = np.full(fk.size, np.nan)
    sure = np.full(fk.size, np.nan)
    dist = np.full(fk.size, np.nan)
    used = 0
    for idx in np.split(np.arange(t.size), cuts):
        if idx.size < 2 or t[idx[-1]] - t[idx[0]] < 2.0 * period_s:
            continue
        used += 1
        ts = t[idx] - t[idx[0]]
        grid = np.arange(0.0, ts[-1] + 0.5 * step, step)
        x = np.interp(grid, ts, p[idx])
        x = x - x.mean()
        peak, sure_s, sd = _stretch(
            x, step, fk, zeta, tau, period_s, averaging_s, min_meter_gain, swing_bound_w, ramp
        )
        central = np.fmax(central, peak)
        sure = np.fmax(sure, sure_s)
        dist = np.fmax(dist, sd)
    unseen = _unseen_bound(
        fk, zeta, period_s, step, swing_bound_w, averaging_s, min_meter_gain,
        crossings_per_period, period_spread, ramp,
    )  # fmt: skip
    if declared_lines_w is not None:
        a_decl = np.asarray(declared_lines_w, float)
        n = np.arange(1, a_decl.size + 1)
        hid = _hidden(n / period_s, step, averaging_s, min_meter_gain, period_spread)
        mag = np.abs(speed_transfer_s(n / period_s, fk[:, None], zeta[:, None]))
        central = central + (mag * a_decl * hid).sum(axis=1)
    grid_factor = 1.0 / np.cos(math.pi * fk * step / UPSAMPLE)
    upper = (np.fmax(central, sure) + DISTURBANCE_SIGMAS * dist) * grid_factor + unseen
    # the edges' figure where the record proves no ramp for the samples' own figure but shows
    # a two-level wave whose edges walk over the sampling phases (module doc)
    plain = averaging_s <= 0 and cuts.size == 0 and used and ramp == 0
    model = edge_model(t, p) if plain else None
    if model is None:
        return TracePeaks(central, dist, unseen, upper, used, ramp)
    central_e, upper_e = _edge_figure(t, p, model, fk, zeta, tau, period_s, swing_bound_w, step)
    fine_factor = 1.0 / np.cos(math.pi * fk * step / (EDGE_REFINE * UPSAMPLE))
    done = np.isfinite(upper_e)
    central = np.where(done, central_e, central)
    upper = np.where(done, upper_e * fine_factor, upper)
    return TracePeaks(central, dist, unseen, upper, used, ramp, model.mid_s.size)


def _meter_gain(f_hz: NDArray, averaging_s: float) -> NDArray:
    return np.sinc(f_hz * averaging_s) if averaging_s > 0 else np.ones_like(f_hz)


def _stretch(x, step, fk, zeta, tau, period_s, averaging_s, min_gain, swing_w, ramp_s):
    """Peak response and disturbance standard deviation of one uniform stretch, per mode."""
    if averaging_s > 0:
        # a meter's first readings may average less than a window: the record starts after one
        x = x[min(x.size - 1, math.ceil(averaging_s / step)) :]
    # the first period repeated back at exactly the period (samples of it interpolated at the
    # grid's instants before the record: a block of whole samples would repeat at a slightly
    # different frequency, off a lightly damped mode's peak, and one of several periods would
    # put the jitter within it on inter-harmonics)
    duration = step * (x.size - 1)
    width = max(float(swing_w), float(np.ptp(x)))
    # the disturbance floor from the record itself (no prefix)
    spec_x = np.abs(np.fft.rfft(x)) ** 2
    f_x = np.fft.rfftfreq(x.size, step)
    nyq = 0.5 / step
    f0 = 1.0 / period_s
    # disturbance at the modes (the same for each but for what folds onto f_k): the meter's
    # white noise (robustly, from the second differences: a piecewise-smooth wave leaves their
    # median alone, white noise of
    # variance s^2 gives them 6 s^2) plus what folds onto f_k from m f_s -+ f_k. The folded
    # part is the continuum above the noise near the Nyquist frequency (the periodogram's
    # median there, off the harmonics; per bin E|X|^2 = N var, the median of an
    # exponential variable ln 2 times its mean), carried to m f_s -+ f_k with a spectrum
    # falling as 1/f^2 (a power with jumps; ramps fall faster, so this is the larger)
    d2 = np.diff(x, 2)
    noise = (1.4826 * float(np.median(np.abs(d2 - np.median(d2))))) ** 2 / 6.0
    harmonic = f_x / f0
    high = (np.abs(harmonic - np.rint(harmonic)) > 0.1) & (f_x > 0.7 * nyq) & (f_x < 0.98 * nyq)
    level = float(np.median(spec_x[high])) / math.log(2.0) / x.size if high.sum() >= 8 else 0.0
    m_fs = np.arange(1, 200) * 2.0 * nyq
    f_ref = 0.84 * nyq
    peaks, sure, sds = np.empty(fk.size), np.empty(fk.size), np.empty(fk.size)
    for m in range(fk.size):
        settle = SETTLE_TIME_CONSTANTS * tau[m]
        if duration < settle + 2.0 * period_s:
            # too short to see the mode beyond its unknown starting state: no figure
            peaks[m], sure[m], sds[m] = math.nan, math.nan, math.nan
            continue
        rec, h, z_size = _mode_response(
            x, step, fk[m], zeta[m], tau[m], period_s, averaging_s, min_gain
        )
        peaks[m] = float(rec.max())
        # what the record shows for sure: after the settle time the unknown start (any power
        # within the envelope before the record, against the prefix) is at most
        # width * int_t^inf |h| <= width e^(-sigma t) / (sigma sqrt(1 - zeta^2)) away
        t_rec = np.arange(rec.size) * (step / UPSAMPLE)
        sigma = zeta[m] * 2.0 * math.pi * fk[m]
        start = width * np.exp(-sigma * t_rec) / (sigma * math.sqrt(1.0 - zeta[m] ** 2))
        late = t_rec >= settle
        sure[m] = float((rec[late] + start[late]).max())
        images = np.concatenate([m_fs - fk[m], m_fs + fk[m]])
        roll = (_ramp_gain(images, ramp_s) / _ramp_gain(np.array([f_ref]), ramp_s)) ** 2
        fold = float(np.sum((f_ref / images) ** 2 * roll))
        var_w = noise + max(0.0, level - noise) * fold
        # Parseval: var(y) = var_w * (1/M) * sum over all M bins of |H|^2
        h2 = np.abs(h) ** 2
        total = h2[0] + 2.0 * h2[1:].sum() - (h2[-1] if z_size % 2 == 0 else 0.0)
        sds[m] = math.sqrt(var_w * total / z_size)
    return peaks, sure, sds


def _mode_response(
    x, step, fk, zeta, tau, period_s, averaging_s=0.0, min_gain=0.3, box_s=0.0, signed=False
):
    """|Response| (``signed``: the response) of one mode to the uniform record ``x`` on a grid
    :data:`UPSAMPLE` times finer (module doc: the record preceded by its first period repeated
    back over :data:`WARMUP_TIME_CONSTANTS` time constants), the transfer used per bin and the
    length of the record so extended. ``box_s``: the samples are means over cells of that
    width, whose sinc is undone."""
    # the first period repeated back at exactly the period (samples of it interpolated at the
    # grid's instants before the record: a block of whole samples would repeat at a slightly
    # different frequency, off a lightly damped mode's peak, and one of several periods would
    # put the jitter within it on inter-harmonics)
    size = int(min(x.size, max(2, round(period_s / step))))
    first_period = min(x.size, math.ceil(period_s / step) + 1)
    t_first = step * np.arange(first_period)
    reps = max(1, math.ceil(WARMUP_TIME_CONSTANTS * tau / (size * step)))
    n_pre = reps * size
    before = np.mod(-step * np.arange(n_pre, 0, -1), period_s)
    prefix = np.interp(before, t_first, x[:first_period])
    # and followed by its own last whole periods: an averaging meter's correction is not
    # causal, and the circular wrap must not join the record's end to the prefix
    tail = reps if averaging_s > 0 else 1
    z = np.concatenate([prefix, x, np.tile(x[x.size - size :], tail)])
    f = np.fft.rfftfreq(z.size, step)
    gain = _meter_gain(f, averaging_s) * (np.sinc(f * box_s) if box_s > 0 else 1.0)
    seen = np.abs(gain) >= min_gain
    h = np.where(seen, speed_transfer_s(f, fk, zeta) / np.where(seen, gain, 1.0), 0.0)
    y = np.fft.irfft(h * np.fft.rfft(z), n=UPSAMPLE * z.size) * UPSAMPLE
    first = UPSAMPLE * n_pre
    y = y[first : first + UPSAMPLE * x.size]
    return (y if signed else np.abs(y)), h, z.size


def _hidden(f_hz, step, averaging_s, min_gain, spread):
    """Lines the meter cannot show: those whose whole jitter spread (the line's frequency to
    within three spreads) lies at or above its Nyquist frequency, or where an averaging meter's
    gain is below ``min_gain``. A line whose spread reaches below the Nyquist frequency is in
    the samples; its part above folds back beside the Nyquist frequency, into the continuum
    that the aliases' allowance carries (:func:`trace_mode_peaks`)."""
    return (f_hz * (1.0 - 3.0 * spread) >= 0.5 / step) | (
        np.abs(_meter_gain(f_hz, averaging_s)) < min_gain
    )


def _unseen_bound(
    fk, zeta, period_s, step, swing_w, averaging_s, min_gain, m_cross, spread, ramp_s
):
    """Bound of the response to the lines the meter cannot show, per mode (module doc): the
    least of the lines each at its bound and worst phase, and of the edges' kernels
    (:func:`_kernel_bound`), each a bound of the same response."""
    n = np.arange(1, MAX_HARMONIC + 1, dtype=float)
    f = n / period_s
    hidden = _hidden(f, step, averaging_s, min_gain, spread)
    if not hidden.any():
        return np.zeros(fk.size)
    a_bar = np.minimum(
        2.0 / math.pi * swing_w, 2.0 * m_cross * swing_w / (math.pi * n) * _ramp_gain(f, ramp_s)
    )
    # |H| is unimodal with its peak at f_k: its largest value over a line's spread is at f_k
    # clipped to the spread
    f_eval = np.clip(fk[:, None], f * max(0.0, 1.0 - 3.0 * spread), f * (1.0 + 3.0 * spread))
    mag = np.abs(speed_transfer_s(f_eval, fk[:, None], zeta[:, None]))
    lines = (mag * a_bar * hidden).sum(axis=1)
    kernels = np.array(
        [
            _kernel_bound(float(a), float(z), n[hidden], period_s, spread, m_cross, swing_w, ramp_s)
            for a, z in zip(fk, zeta, strict=True)
        ]
    )
    return np.minimum(lines, kernels)


def _kernel_bound(fk, zeta, n, period_s, spread, m_cross, swing_w, ramp_s):
    r"""Bound of the response to lines ``n`` of a two-level power, from the edges' kernels [W s].

    In the phase :math:`x = 2\pi t/T` the response to lines :math:`n \in \mathcal N` of a
    power :math:`p` of period T is :math:`y(x) = \int K(x - s)\,dp(s)` over a period,
    :math:`K(x) = \sum_{\mathcal N} 2\,\mathrm{Re}[H(n f_0)\,e^{jnx}/(j2\pi n)]` (the line
    :math:`P_n = \int e^{-jns} dp(s)/(j2\pi n)`, by parts). :math:`dp` rises by at most
    :math:`m\Delta P` and falls by as much per period, so :math:`|y| \le m\Delta P\,
    (\max K - \min K)`, reached by jumps at the kernel's extremes. With ramps of at least r
    proven, :math:`y = \int K_2\,d\dot p`, :math:`K_2(x) = -T\sum 2\,\mathrm{Re}[H(n f_0)
    e^{jnx}/(2\pi n)^2]`, and :math:`d\dot p` rises by at most :math:`2m\Delta P/r` a period.
    The least of the two is returned. This is sharper than the lines each at its worst phase
    (by about half above the Nyquist frequency): the lines' phases are not free, they are the
    edges', and far above :math:`f_k` all of them peak together only at an edge, where the
    other edge's kernel is near its opposite extreme only by half.

    Margins keep it a bound: the extremes are taken on a grid of M points, between which
    :math:`K` moves by at most :math:`(\pi/M)\sum 2|c_n| n`; a period anywhere in the jitter
    spread changes, in the phase, only :math:`H(n f_0)`, by at most
    :math:`d_n = \max|H(f) - H(n f_0)|` over the line's spread, which moves either extreme by at
    most :math:`\sum 2 d_n |c_n|/|H_n|` (:math:`c_n` a line's coefficient of the kernel). With
    :math:`H = 1/(a + j\xi)`, :math:`a = 2\zeta\omega_k`, :math:`\xi = \omega - \omega_k^2/
    \omega` (increasing), :math:`|H(f) - H(f')| = |\xi - \xi'|\,|H(f)|\,|H(f')|`, at most
    the spread's widest :math:`|\Delta\xi|` times :math:`|H(n f_0)|` times the spread's largest
    :math:`|H|`. A wave whose period wanders within the record is not periodic; its response
    to the power above the meter's band is the local ringing of each edge (the kernel decays
    within a few periods of that band), which the periodic kernel at the worst period within
    the spread bounds as it bounds the lines.
    """
    f = n / period_s
    wk = 2.0 * math.pi * fk
    h = speed_transfer_s(f, fk, zeta)
    f_lo, f_hi = f * max(0.0, 1.0 - 3.0 * spread), f * (1.0 + 3.0 * spread)

    def xi(f_hz):
        w = 2.0 * math.pi * np.maximum(f_hz, 1e-300)
        return w - wk * wk / w

    wide = np.maximum(np.abs(xi(f_hi) - xi(f)), np.abs(xi(f) - xi(f_lo)))
    h_most = np.abs(speed_transfer_s(np.clip(fk, f_lo, f_hi), fk, zeta))
    d = wide * np.abs(h) * h_most
    size = 1 << max(4, math.ceil(math.log2(8.0 * float(n.max()))))
    idx = n.astype(int)
    jump = h / (2j * math.pi * n)
    best = m_cross * swing_w * _kernel_range(jump, idx, size, d / np.abs(h))
    if ramp_s > 0:
        slope = -period_s * h / (2.0 * math.pi * n) ** 2
        ramp = 2.0 * m_cross * swing_w / ramp_s * _kernel_range(slope, idx, size, d / np.abs(h))
        best = min(best, ramp)
    return best


def _kernel_range(coef, idx, size, rel_shift):
    r"""max - min of :math:`K(x) = \sum 2\,\mathrm{Re}[c_n e^{jnx}]` over the phase, with the
    grid's and the spread's margins (:func:`_kernel_bound`) [units of c]."""
    spec = np.zeros(size // 2 + 1, complex)
    spec[idx] = coef
    k = np.fft.irfft(spec, n=size) * size
    amp = 2.0 * np.abs(coef)
    grid = (math.pi / size) * float(np.sum(amp * idx))
    spread = float(np.sum(amp * rel_shift))
    return float(k.max() - k.min()) + 2.0 * (grid + spread)
