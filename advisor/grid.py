r"""The grid as forced modal oscillators: gain from a power line to a frequency deviation.

Each inter-area mode :math:`k` is reduced to two coherent groups of areas with kinetic energies
:math:`E_1, E_2`. Its relative angle obeys the forced oscillator of the paper's eq. (4)
(``eq:swing_forced``)

.. math::

    \ddot\delta + 2\zeta_k\omega_k\dot\delta + \omega_k^2\delta
    = \frac{\omega_s\, b_a}{2 E_\mathrm{eq}}\, P \sin(2\pi f t),
    \qquad E_\mathrm{eq} = \frac{E_1 E_2}{E_1 + E_2},

where an injection in area :math:`a` is projected onto the mode with the signed participation
:math:`b_a = +E_2/(E_1+E_2)` in group 1, :math:`-E_1/(E_1+E_2)` in group 2 and 0 in an area the
mode does not reach. The absolute frequency observed in area :math:`o` (its deviation from the
centre of inertia) carries a second factor :math:`b_o`, so the steady amplitude is

.. math::

    |\Delta f_o| = \frac{|b_a b_o|\, P\, f_s\, f}
    {4\pi E_\mathrm{eq} \sqrt{(f_k^2 - f^2)^2 + (2\zeta_k f_k f)^2}},

the paper's eq. (5) (``eq:freq_dev``) with :math:`b_a = b_o = B` for a job observed in its own
area 1. SI units throughout: energies in J (W s), powers in W, frequencies in Hz.

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", Sec. III-A, eqs. (4)-(7) (``../shared/paper``).
.. [2] P. Kundur, *Power System Stability and Control*, McGraw-Hill, 1994, ch. 12.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ModalGrid",
    "angle_amplitude_rad",
    "crossing_time_s",
    "equivalent_energy_j",
    "frequency_gain_hz_per_w",
    "group_participation",
    "synchronizing_coefficient_w_per_rad",
    "threshold_angle_rad",
    "tie_line_swing_w",
    "time_constant_s",
    "worst_case_mode",
]

GWS_TO_J = 1e9  #: 1 GW s in J


def equivalent_energy_j(e1_j: ArrayLike, e2_j: ArrayLike) -> NDArray:
    """Equivalent kinetic energy of a two-group mode, :math:`E_1E_2/(E_1+E_2)` [J]."""
    e1_j, e2_j = np.asarray(e1_j, float), np.asarray(e2_j, float)
    return e1_j * e2_j / (e1_j + e2_j)


def group_participation(e1_j: ArrayLike, e2_j: ArrayLike) -> NDArray:
    """Participation of group 1, :math:`B = E_2/(E_1+E_2)` [-] (Table II: 0.639)."""
    e1_j, e2_j = np.asarray(e1_j, float), np.asarray(e2_j, float)
    return e2_j / (e1_j + e2_j)


def group_masks(areas, groups) -> tuple[NDArray, NDArray]:
    """Membership of each area in group 1 and group 2 of each mode, two bool arrays (K, A).

    ``groups`` holds one ``(group1, group2)`` pair of area-name lists per mode."""
    index = {a: i for i, a in enumerate(areas)}
    one = np.zeros((len(groups), len(index)), dtype=bool)
    two = np.zeros_like(one)
    for m, (g1, g2) in enumerate(groups):
        one[m, [index[a] for a in g1]] = True
        two[m, [index[a] for a in g2]] = True
    return one, two


def participations_from_groups(
    energy_j: ArrayLike, masks: tuple[NDArray, NDArray]
) -> tuple[NDArray, NDArray]:
    r"""Signed participations and equivalent energies of two-group modes from area energies.

    Parameters
    ----------
    energy_j : array_like
        Kinetic energy of each area, shape (..., A) [J] (a leading axis for many operating
        points).
    masks : tuple of numpy.ndarray
        :func:`group_masks`: group 1 and group 2 of each mode, bool (K, A).

    Returns
    -------
    participation : numpy.ndarray
        :math:`+E_2/E` in group 1, :math:`-E_1/E` in group 2, 0 outside, shape (..., K, A) [-].
    equivalent_energy_j : numpy.ndarray
        :math:`E_1 E_2 / (E_1 + E_2)`, shape (..., K) [J].
    """
    e = np.asarray(energy_j, float)
    one, two = (np.asarray(m, float) for m in masks)
    e1, e2 = e @ one.T, e @ two.T  # (..., K)
    total = e1 + e2
    b = one * (e2 / total)[..., None] - two * (e1 / total)[..., None]
    return b, equivalent_energy_j(e1, e2)


def _resonance_denominator_hz2(f_hz, mode_frequency_hz, damping_ratio) -> NDArray:
    r""":math:`\sqrt{(f_k^2-f^2)^2 + (2\zeta_k f_k f)^2}` [Hz^2], the oscillator's |1/H|."""
    f, fk, z = (np.asarray(x, float) for x in (f_hz, mode_frequency_hz, damping_ratio))
    return np.hypot(fk * fk - f * f, 2.0 * z * fk * f)


def worst_case_mode(
    f_hz: ArrayLike,
    frequency_lo_hz: ArrayLike,
    frequency_hi_hz: ArrayLike,
    damping_lo: ArrayLike,
    tie_line: bool = False,
) -> tuple[NDArray, NDArray]:
    r"""The mode of a box :math:`[f_{lo}, f_{hi}] \times [\zeta_{lo}, \zeta_{hi}]` that responds
    most to a line at ``f_hz``: the one every response of an uncertain mode is computed at.

    Parameters
    ----------
    f_hz : array_like
        Line frequency :math:`f > 0` [Hz].
    frequency_lo_hz, frequency_hi_hz : array_like
        The modal frequency's interval, :math:`0 < f_{lo} \le f_{hi}` (equal for a known mode)
        [Hz].
    damping_lo : array_like
        The damping ratio's least value :math:`\zeta_{lo}` [-] (the largest never binds).
    tie_line : bool
        False (default) for the frequency deviation (:func:`frequency_gain_hz_per_w`, and the
        angle, :func:`angle_amplitude_rad`): the response :math:`\propto 1/D`; True for the
        tie-line swing (:func:`tie_line_swing_w`): :math:`\propto f_k^2/D`.

    Returns
    -------
    mode_frequency_hz : numpy.ndarray
        The worst :math:`f_k` in :math:`[f_{lo}, f_{hi}]`, broadcast shape [Hz]; exactly
        :math:`f_{lo}` or :math:`f_{hi}` where clipped (so a degenerate interval gives the
        scalar exactly).
    damping_ratio : numpy.ndarray
        :math:`\zeta_{lo}`, broadcast to the same shape [-].

    Notes
    -----
    Every modal response this module computes for a line of frequency :math:`f` is
    :math:`R = P\,g(f)\,f_k^{2m}/D` with :math:`D = \sqrt{(f_k^2-f^2)^2+(2\zeta_k f_k f)^2}`
    (the radical of eq. (5)) and a factor :math:`g(f)` (the line's amplitude, :math:`f_s f/(4\pi
    E_\mathrm{eq})` and the participations) that does not depend on :math:`f_k` or
    :math:`\zeta_k`: :math:`E_\mathrm{eq}` and :math:`b` come from the areas' energies, not from
    the mode's frequency. The frequency deviation, eq. (5), has :math:`m = 0`: its numerator
    :math:`f` is the *line's* frequency (:math:`\dot\delta` of the forced oscillator), so
    :math:`f_k` enters through :math:`D` alone. The tie-line swing :math:`T_s|\delta|` has
    :math:`m = 1` (:math:`T_s \propto f_k^2`).

    *Damping.* :math:`D^2 = (f_k^2-f^2)^2 + 4\zeta^2 f_k^2 f^2` grows strictly with
    :math:`\zeta > 0`, and the numerator does not depend on it, so for every :math:`f_k` the
    worst damping is :math:`\zeta_{lo}`, and the maximum over the box is the maximum over
    :math:`f_k` at :math:`\zeta_{lo}`.

    *Frequency,* :math:`m = 0`. With :math:`x = f_k^2`,
    :math:`D^2(x) = (x - f^2)^2 + 4\zeta^2 f^2 x` is a convex parabola in :math:`x`:
    :math:`dD^2/dx = 2(x - f^2) + 4\zeta^2 f^2 = 0` at :math:`x^* = f^2(1 - 2\zeta^2)`. It
    decreases below :math:`x^*` and increases above, so its least value over
    :math:`x \in [f_{lo}^2, f_{hi}^2]` is at :math:`x^*` clipped to the interval (at
    :math:`f_{lo}` when :math:`x^* \le 0`, i.e. :math:`\zeta \ge 1/\sqrt 2`). Since :math:`R`
    falls with :math:`D`, the worst frequency is :math:`f_k = \sqrt{\mathrm{clip}(x^*)}`.

    *Frequency,* :math:`m = 1`. :math:`R^2 \propto x^2/D^2 = 1/h(u)` with
    :math:`u = f^2/x > 0` and :math:`h(u) = (1 - u)^2 + 4\zeta^2 u`, again a convex parabola,
    least at :math:`u^* = 1 - 2\zeta^2`; :math:`u` falls monotonically with :math:`x`, so
    the worst :math:`u` is :math:`u^*` clipped to :math:`[f^2/f_{hi}^2, f^2/f_{lo}^2]` and
    :math:`f_k^2 = f^2/\mathrm{clip}(u^*)` (at :math:`f_{hi}` when :math:`u^* \le 0`).

    Both are exact for one line. A *sum* of lines of different frequencies over one shared
    :math:`f_k` (the ``envelope`` rule, a fleet row) is at most the sum of each line's worst,
    which is what the advisor uses (a safe bound: :func:`worst_case_sum_check` computes the
    exact worst of a sum, a one-dimensional search over :math:`f_k` at :math:`\zeta_{lo}`, to
    measure how far above it the bound sits).

    Examples
    --------
    A line at 0.62 Hz and :math:`\zeta \in [0.02, 0.05]`: inside :math:`[0.58, 0.66]` Hz the
    worst mode sits a hair below the line, :math:`0.62\sqrt{1 - 2\cdot 0.02^2}`:

    >>> fk, z = worst_case_mode(0.62, 0.58, 0.66, 0.02)
    >>> round(float(fk), 5), float(z)
    (0.61975, 0.02)
    >>> float(worst_case_mode(0.5, 0.58, 0.66, 0.02)[0])  # a line below the box: its low end
    0.58
    """
    f, lo, hi, z = np.broadcast_arrays(*(np.asarray(x, float) for x in (
        f_hz, frequency_lo_hz, frequency_hi_hz, damping_lo)))  # fmt: skip
    f2 = f * f
    if tie_line:
        u = 1.0 - 2.0 * z * z
        x = f2 / np.maximum(u, np.finfo(float).tiny)
        x = np.where(u > 0.0, x, np.inf)  # u* <= 0: the highest f_k
    else:
        x = f2 * (1.0 - 2.0 * z * z)
    fk = np.where(x <= lo * lo, lo, np.where(x >= hi * hi, hi, np.sqrt(np.abs(x))))
    return fk, z.copy()


def worst_case_sum_check(
    f_hz: ArrayLike,
    weights: ArrayLike,
    frequency_lo_hz: float,
    frequency_hi_hz: float,
    damping_lo: float,
    samples: int = 4001,
) -> tuple[float, float]:
    r"""The exact worst of a sum of lines over one uncertain mode, against the sum of worsts.

    :math:`S(f_k) = \sum_i w_i f_i / D(f_i; f_k, \zeta_{lo})` (each line's deviation per unit of
    the factor common to the mode, :func:`frequency_gain_hz_per_w` times its amplitude, is
    :math:`w_i f_i / D`) is maximised over :math:`f_k \in [f_{lo}, f_{hi}]` at
    :math:`\zeta_{lo}` (the worst damping of every line, :func:`worst_case_mode`): on
    ``samples`` points, then by a bounded scalar search around the best of them. A check of how
    tight the advisor's bound is, not used by the screen or the plan.

    Parameters
    ----------
    f_hz, weights : array_like
        Line frequencies [Hz] and non-negative weights [any unit], shape (L,).
    frequency_lo_hz, frequency_hi_hz, damping_lo : float
        The box [Hz], [Hz], [-].
    samples : int
        Points of the first search.

    Returns
    -------
    exact : float
        :math:`\max_{f_k} S(f_k)`.
    bound : float
        :math:`\sum_i \max_{f_k} w_i f_i / D_i`, the advisor's bound, :math:`\ge` exact.
    """
    f = np.asarray(f_hz, float)[:, None]
    w = np.asarray(weights, float)[:, None]

    def total(fk: NDArray) -> NDArray:
        return (w * f / _resonance_denominator_hz2(f, fk[None, :], damping_lo)).sum(axis=0)

    fks = np.linspace(frequency_lo_hz, frequency_hi_hz, samples)
    values = total(fks)
    exact = float(values.max())
    if samples > 2 and frequency_hi_hz > frequency_lo_hz:
        from scipy.optimize import minimize_scalar

        i = int(values.argmax())
        a, b = fks[max(i - 1, 0)], fks[min(i + 1, samples - 1)]
        res = minimize_scalar(lambda x: -total(np.array([x]))[0], bounds=(a, b), method="bounded",
                              options={"xatol": 1e-12})  # fmt: skip
        exact = max(exact, -float(res.fun))
    fk, z = worst_case_mode(f[:, 0], frequency_lo_hz, frequency_hi_hz, damping_lo)
    bound = float((w[:, 0] * f[:, 0] / _resonance_denominator_hz2(f[:, 0], fk, z)).sum())
    return exact, bound


def frequency_gain_hz_per_w(
    f_hz: ArrayLike,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    equivalent_energy_j: ArrayLike,
    b_injection: ArrayLike,
    b_observed: ArrayLike,
    nominal_frequency_hz: float = 60.0,
) -> NDArray:
    r"""Steady frequency deviation per watt of a sinusoidal injection, eq. (5) [Hz/W].

    Parameters
    ----------
    f_hz : array_like
        Frequency of the injected line [Hz].
    mode_frequency_hz : array_like
        Modal frequency :math:`f_k` [Hz].
    damping_ratio : array_like
        Modal damping ratio :math:`\zeta_k` [-].
    equivalent_energy_j : array_like
        :math:`E_\mathrm{eq}` of the mode [J].
    b_injection, b_observed : array_like
        Participation of the injecting area and of the observed area in the mode [-]
        (signed; only their magnitudes enter an amplitude).
    nominal_frequency_hz : float
        Synchronous frequency :math:`f_s` [Hz].

    Returns
    -------
    numpy.ndarray
        :math:`|b_a b_o| f_s f / (4\pi E_\mathrm{eq}\sqrt{(f_k^2-f^2)^2+(2\zeta_k f_k f)^2})`
        [Hz/W]; 0 where either area is outside the mode.

    Notes
    -----
    At resonance (:math:`f = f_k`) the radical is exactly :math:`2\zeta_k f_k^2` and the gain
    is eq. (6) (``eq:freq_dev_res``), :math:`|b_a b_o| f_s / (8\pi E_\mathrm{eq}\zeta_k f_k)`.

    Examples
    --------
    IEEE 39-bus, 24.9 MW fundamental at resonance, :math:`\zeta = 0.03` (paper Sec. IV-C):

    >>> E1, E2 = 28.27e9, 50.0e9
    >>> B = float(group_participation(E1, E2))
    >>> g = frequency_gain_hz_per_w(0.6, 0.6, 0.03, equivalent_energy_j(E1, E2), B, B)
    >>> round(float(g * 100_000 * 249.46) * 1e3, 1)
    74.8
    """
    b = np.abs(np.asarray(b_injection, float) * np.asarray(b_observed, float))
    f = np.asarray(f_hz, float)
    denom = _resonance_denominator_hz2(f, mode_frequency_hz, damping_ratio)
    return b * (nominal_frequency_hz * f / (4.0 * np.pi * np.asarray(equivalent_energy_j) * denom))


def angle_amplitude_rad(
    f_hz: ArrayLike,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    equivalent_energy_j: ArrayLike,
    b_injection: ArrayLike,
    power_w: ArrayLike,
    nominal_frequency_hz: float = 60.0,
) -> NDArray:
    r"""Steady amplitude of the relative angle :math:`|\delta|` driven by a line, eq. (4) [rad].

    :math:`|\delta| = \omega_s |b_a| P / (2 E_\mathrm{eq} |\omega_k^2 - \omega^2 +
    j 2\zeta_k\omega_k\omega|)`.
    """
    two_pi_sq = (2.0 * np.pi) ** 2
    denom = two_pi_sq * _resonance_denominator_hz2(f_hz, mode_frequency_hz, damping_ratio)
    ws = 2.0 * np.pi * nominal_frequency_hz
    b = np.abs(np.asarray(b_injection, float))
    return ws * b * np.asarray(power_w, float) / (2.0 * np.asarray(equivalent_energy_j) * denom)


def synchronizing_coefficient_w_per_rad(
    mode_frequency_hz: ArrayLike, equivalent_energy_j: ArrayLike, nominal_frequency_hz=60.0
) -> NDArray:
    r"""Synchronizing coefficient of the tie, :math:`T_s = 2E_\mathrm{eq}\omega_k^2/\omega_s`
    [W/rad]."""
    wk = 2.0 * np.pi * np.asarray(mode_frequency_hz, float)
    return (
        2.0 * np.asarray(equivalent_energy_j, float) * wk**2 / (2.0 * np.pi * nominal_frequency_hz)
    )


def tie_line_swing_w(
    f_hz: ArrayLike,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
    b_injection: ArrayLike,
    power_w: ArrayLike,
) -> NDArray:
    r"""Tie-line power swing :math:`T_s|\delta|` driven by a line of amplitude ``power_w`` [W].

    Notes
    -----
    :math:`T_s|\delta| = |b_a| P f_k^2/\sqrt{(f_k^2-f^2)^2+(2\zeta_k f_k f)^2}`, which is
    :math:`Q_k B \Delta P_1` at resonance (paper Sec. III-A; 266 MW at :math:`\zeta = 0.03`).
    :math:`E_\mathrm{eq}` and :math:`f_s` cancel.

    Examples
    --------
    >>> round(float(tie_line_swing_w(0.6, 0.6, 0.03, 0.6388, 24.946e6)) / 1e6)
    266
    """
    fk = np.asarray(mode_frequency_hz, float)
    denom = _resonance_denominator_hz2(f_hz, fk, damping_ratio)
    return np.abs(np.asarray(b_injection, float)) * np.asarray(power_w, float) * fk * fk / denom


def time_constant_s(mode_frequency_hz: ArrayLike, damping_ratio: ArrayLike) -> NDArray:
    r"""Build-up (and decay) time constant :math:`1/(\zeta_k\omega_k)` [s] (8.8 s in Sec. IV-D)."""
    return 1.0 / (np.asarray(damping_ratio, float) * 2.0 * np.pi * np.asarray(mode_frequency_hz))


def crossing_time_s(
    steady_amplitude_hz: ArrayLike,
    limit_hz: ArrayLike,
    mode_frequency_hz: ArrayLike,
    damping_ratio: ArrayLike,
) -> NDArray:
    r"""Time from rest for the build-up envelope to reach the limit, eq. (7) (``eq:tcross``) [s].

    :math:`t_\times = \tau \ln(A / (A - \Delta f_\max))` with :math:`\tau = 1/(\zeta_k\omega_k)`.

    Returns
    -------
    numpy.ndarray
        The crossing time [s]; ``inf`` where the steady amplitude :math:`A` stays within the
        limit (the envelope never reaches it).
    """
    a = np.asarray(steady_amplitude_hz, float)
    lim = np.asarray(limit_hz, float)
    tau = time_constant_s(mode_frequency_hz, damping_ratio)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = tau * np.log(a / (a - lim))
    return np.where(a > lim, t, np.inf)


def threshold_angle_rad(limit_hz: ArrayLike, b_observed: ArrayLike, f_hz: ArrayLike) -> NDArray:
    r"""Relative-angle amplitude at which the observed deviation reaches the limit [rad].

    From :math:`\Delta f_o = |b_o|\,\dot\delta/(2\pi)` at frequency :math:`f`:
    :math:`|\delta| = \Delta f_\max/(|b_o| f)` (Sec. III-D: 0.130 rad on the 39-bus system).
    """
    with np.errstate(divide="ignore"):
        return np.asarray(limit_hz, float) / (np.abs(np.asarray(b_observed, float)) * f_hz)


@dataclass(frozen=True)
class ModalGrid:
    r"""The modes of a grid as arrays, in SI.

    Attributes
    ----------
    mode_names : tuple of str
        One name per mode, length K.
    area_names : tuple of str
        One name per area, length A.
    frequency_hz : numpy.ndarray
        Modal frequencies :math:`f_k`, shape (K,) [Hz]: the midpoint of an uncertain mode's
        interval (what a time-domain simulation runs at; a response is never computed from it
        for such a mode, :meth:`mode_at`).
    damping_ratio : numpy.ndarray
        Modal damping ratios :math:`\zeta_k`, shape (K,) [-] (the midpoint, likewise).
    equivalent_energy_j : numpy.ndarray
        :math:`E_\mathrm{eq}` of each mode, shape (K,) [J].
    participation : numpy.ndarray
        Signed participation :math:`b` of each area in each mode, shape (K, A) [-].
    nominal_frequency_hz : float
        Synchronous frequency :math:`f_s` [Hz].
    frequency_bounds_hz : numpy.ndarray or None
        ``[lo, hi]`` of each mode's frequency, shape (K, 2) [Hz]; None: every mode known
        (``frequency_hz`` on both ends).
    damping_bounds : numpy.ndarray or None
        ``[lo, hi]`` of each mode's damping ratio, shape (K, 2) [-]; None likewise.
    """

    mode_names: tuple[str, ...]
    area_names: tuple[str, ...]
    frequency_hz: NDArray
    damping_ratio: NDArray
    equivalent_energy_j: NDArray
    participation: NDArray
    nominal_frequency_hz: float = 60.0
    frequency_bounds_hz: NDArray | None = None
    damping_bounds: NDArray | None = None

    @classmethod
    def from_groups(
        cls,
        area_energy_j: dict[str, float],
        modes: list[tuple[str, Any, Any, list[str], list[str]]],
        nominal_frequency_hz: float = 60.0,
    ) -> ModalGrid:
        """Build from area kinetic energies and modes given as two groups of areas.

        Parameters
        ----------
        area_energy_j : dict
            Kinetic energy of each area [J].
        modes : list of tuple
            ``(name, frequency_hz, damping_ratio, group1, group2)`` per mode; the frequency
            and the damping each a number or an interval ``(lo, hi)`` [Hz], [-].
        nominal_frequency_hz : float
            Synchronous frequency [Hz].
        """
        areas = tuple(area_energy_j)
        energy = np.array([area_energy_j[a] for a in areas], dtype=float)
        b, e_eq = participations_from_groups(energy, group_masks(areas, [m[3:] for m in modes]))
        f_box = np.array([np.broadcast_to(np.asarray(m[1], float), 2) for m in modes])
        z_box = np.array([np.broadcast_to(np.asarray(m[2], float), 2) for m in modes])
        uncertain = bool((f_box[:, 0] < f_box[:, 1]).any() or (z_box[:, 0] < z_box[:, 1]).any())
        return cls(
            mode_names=tuple(m[0] for m in modes),
            area_names=areas,
            frequency_hz=0.5 * (f_box[:, 0] + f_box[:, 1]),
            damping_ratio=0.5 * (z_box[:, 0] + z_box[:, 1]),
            equivalent_energy_j=e_eq,
            participation=b,
            nominal_frequency_hz=float(nominal_frequency_hz),
            frequency_bounds_hz=f_box if uncertain else None,
            damping_bounds=z_box if uncertain else None,
        )

    @property
    def uncertain(self) -> bool:
        """True when some mode's frequency or damping is an interval of positive width."""
        return self.frequency_bounds_hz is not None

    def mode_at(
        self, f_hz: ArrayLike, mode: ArrayLike, tie_line: bool = False
    ) -> tuple[NDArray, NDArray]:
        r"""The modal frequency and damping every response to a line is computed at [Hz], [-].

        For a known mode its :attr:`frequency_hz` and :attr:`damping_ratio`; for an uncertain
        one the worst of its box for that line (:func:`worst_case_mode`, exact per line). Every
        reader of a mode's frequency or damping that computes a response goes through here.

        Parameters
        ----------
        f_hz : array_like
            Line frequencies [Hz].
        mode : array_like of int
            Mode indices broadcasting against ``f_hz``.
        tie_line : bool
            The worst for the tie-line swing (:math:`f_k^2/D`) instead of the deviation.

        Returns
        -------
        mode_frequency_hz, damping_ratio : numpy.ndarray
            Broadcasting against ``f_hz`` and ``mode`` (the known modes' values are gathered
            only over ``mode``'s shape).
        """
        mode = np.asarray(mode)
        if not self.uncertain:
            return self.frequency_hz[mode], self.damping_ratio[mode]
        f_box, z_box = self.frequency_bounds_hz, self.damping_bounds
        return worst_case_mode(
            f_hz, f_box[mode, 0], f_box[mode, 1], z_box[mode, 0], tie_line=tie_line
        )

    @property
    def frequency_range_hz(self) -> tuple[NDArray, NDArray]:
        """Each mode's least and greatest frequency, shape (K,) each [Hz] (both
        :attr:`frequency_hz` for a known mode)."""
        if not self.uncertain:
            return self.frequency_hz, self.frequency_hz
        return self.frequency_bounds_hz[:, 0], self.frequency_bounds_hz[:, 1]

    @property
    def peak_frequency_hz(self) -> NDArray:
        """Where each mode's gain peaks, shape (K,) [Hz]: :math:`f_k`, or an uncertain mode's
        :math:`f_{lo}` (its worst gain over the box peaks there, at :math:`1/(2\\zeta_{lo}
        f_{lo})` times the gain's other factors; :meth:`gain_lower_bound_hz_per_w`). The
        resonant floor (eq. 9) and the harmonics' floors are read at it."""
        if not self.uncertain:
            return self.frequency_hz
        return self.frequency_bounds_hz[:, 0]

    def sample_modes(
        self, mode: ArrayLike, f_lines_hz: ArrayLike, points: int = 9
    ) -> tuple[NDArray, NDArray, NDArray]:
        r"""Modes of each box to run a time series through, for a figure that has no closed-form
        worst (a trace's own response): for a known mode itself; for an uncertain one, at its
        least damping, ``points`` frequencies uniform in :math:`f_k^2` over the interval (both
        ends) and the worst :math:`f_k` of each line of ``f_lines_hz`` (:meth:`mode_at`).

        Returns
        -------
        owner : numpy.ndarray of int
            The entry of ``mode`` each sample belongs to, shape (M,).
        mode_frequency_hz, damping_ratio : numpy.ndarray
            The samples, shape (M,) [Hz], [-].
        """
        mode = np.atleast_1d(np.asarray(mode, int))
        lines = np.asarray(f_lines_hz, float).ravel()
        owner, fks, zetas = [np.empty(0, int)], [np.empty(0)], [np.empty(0)]
        for i, k in enumerate(mode):
            lo, hi = self.frequency_range_hz[0][k], self.frequency_range_hz[1][k]
            if not self.uncertain or (
                lo == hi and self.damping_bounds[k, 0] == self.damping_bounds[k, 1]
            ):
                fk, zeta = np.array([self.frequency_hz[k]]), np.array([self.damping_ratio[k]])
            else:
                grid = np.sqrt(np.linspace(lo * lo, hi * hi, points))
                grid[0], grid[-1] = lo, hi
                worst, _ = self.mode_at(lines, np.full(lines.size, k))
                fk = np.unique(np.concatenate([grid, worst]))
                zeta = np.full(fk.size, self.damping_bounds[k, 0])
            owner.append(np.full(fk.size, i))
            fks.append(fk)
            zetas.append(zeta)
        return np.concatenate(owner), np.concatenate(fks), np.concatenate(zetas)

    def fastest_decay(self) -> tuple[NDArray, NDArray]:
        r"""The frequency and damping of each mode's box with the shortest time constant
        :math:`1/(\zeta\omega_k)`: its highest ends, shape (K,) each [Hz], [-]. An uncertain
        mode's crossing time (eq. 7) is bounded from below with it (:func:`crossing_time_s`
        falls with the amplitude and rises with the time constant)."""
        if not self.uncertain:
            return self.frequency_hz, self.damping_ratio
        return self.frequency_bounds_hz[:, 1], self.damping_bounds[:, 1]

    def coincidence_hz(self, f_hz: ArrayLike) -> NDArray:
        r"""Under the ``line`` rule, a line at ``f_hz`` and a line of another job add on a mode
        when closer than its half-bandwidth :math:`\zeta_k f_k`, shape (K, *f.shape) [Hz]; for
        an uncertain mode the widest over its box, :math:`\zeta_{hi} f_{hi}` (more lines
        coincide, so the fleet's deviation is a bound over the box)."""
        f = np.asarray(f_hz, float)
        if self.uncertain:
            half = self.damping_bounds[:, 1] * self.frequency_bounds_hz[:, 1]
        else:
            half = self.damping_ratio * self.frequency_hz
        width = half.reshape((-1,) + (1,) * f.ndim)
        return np.broadcast_to(width, (width.shape[0], *f.shape))

    def resonances(self) -> tuple[NDArray, NDArray]:
        """Frequencies [Hz] and damping ratios [-] of the peaks period scans must resolve: each
        mode's, or both ends of an uncertain mode's frequency at its least damping (the worst
        gain over the box peaks at the low end, and bends at the high end), shape (K,) or
        (2K,)."""
        if not self.uncertain:
            return self.frequency_hz, self.damping_ratio
        z = self.damping_bounds[:, 0]
        return self.frequency_bounds_hz.T.ravel(), np.concatenate([z, z])

    def reaches(self, mode: ArrayLike, injection_area: ArrayLike, observed_area: ArrayLike):
        """Whether a job in an area moves an observed area on a mode (both take part in it)."""
        b = self.participation
        return b[mode, injection_area] * b[mode, observed_area] != 0

    def gain_lower_bound_hz_per_w(
        self, f_lo_hz: ArrayLike, f_hi_hz: ArrayLike, injection_area, observed_area
    ) -> NDArray:
        r"""The least gain of every mode over :math:`f \in [f_{lo}, f_{hi}]` [Hz/W], shape
        (K, *S): at an end, since each mode's gain is unimodal in f (peak at :math:`f_k`).

        So is an uncertain mode's worst gain over its box, :math:`G^*(f) = \max_{f_k} G(f;
        f_k, \zeta_{lo})`: every member peaks at its own :math:`f_k \in [f_{lo}, f_{hi}]`
        (:math:`f/D = 1/\sqrt{(f_k^2/f - f)^2 + (2\zeta f_k)^2}`), so :math:`G^*` rises below
        :math:`f_{lo}` and falls above :math:`f_{hi}`; between them the worst member is
        :func:`worst_case_mode`'s, :math:`f_k = f_{lo}` up to :math:`f_{lo}/\sqrt{1-2\zeta^2}`
        (falling, being above that member's peak) and then :math:`G^* \propto 1/(2\zeta f
        \sqrt{1-\zeta^2})` (falling): one peak, at :math:`f_{lo}`."""
        return np.minimum(
            self.gain_hz_per_w(f_lo_hz, injection_area, observed_area),
            self.gain_hz_per_w(f_hi_hz, injection_area, observed_area),
        )

    def gain_hz_per_w(self, f_hz: ArrayLike, injection_area: ArrayLike, observed_area: ArrayLike):
        """Frequency gain of every mode for lines at ``f_hz`` [Hz/W].

        Parameters
        ----------
        f_hz : array_like
            Line frequencies, any shape S [Hz].
        injection_area, observed_area : array_like of int
            Area indices broadcasting against S.

        Returns
        -------
        numpy.ndarray
            Shape (K, *S): :func:`frequency_gain_hz_per_w` for each mode.
        """
        f, inj, obs = np.broadcast_arrays(
            np.asarray(f_hz, float), np.asarray(injection_area), np.asarray(observed_area)
        )
        ex = (slice(None),) + (None,) * f.ndim
        fk, zeta = self.mode_at(f[None, ...], np.arange(len(self.mode_names))[ex])
        return frequency_gain_hz_per_w(
            f[None, ...],
            fk,
            zeta,
            self.equivalent_energy_j[ex],
            self.participation[:, inj],
            self.participation[:, obs],
            self.nominal_frequency_hz,
        )
