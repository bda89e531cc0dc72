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
        Modal frequencies :math:`f_k`, shape (K,) [Hz].
    damping_ratio : numpy.ndarray
        Modal damping ratios :math:`\zeta_k`, shape (K,) [-].
    equivalent_energy_j : numpy.ndarray
        :math:`E_\mathrm{eq}` of each mode, shape (K,) [J].
    participation : numpy.ndarray
        Signed participation :math:`b` of each area in each mode, shape (K, A) [-].
    nominal_frequency_hz : float
        Synchronous frequency :math:`f_s` [Hz].
    """

    mode_names: tuple[str, ...]
    area_names: tuple[str, ...]
    frequency_hz: NDArray
    damping_ratio: NDArray
    equivalent_energy_j: NDArray
    participation: NDArray
    nominal_frequency_hz: float = 60.0

    @classmethod
    def from_groups(
        cls,
        area_energy_j: dict[str, float],
        modes: list[tuple[str, float, float, list[str], list[str]]],
        nominal_frequency_hz: float = 60.0,
    ) -> ModalGrid:
        """Build from area kinetic energies and modes given as two groups of areas.

        Parameters
        ----------
        area_energy_j : dict
            Kinetic energy of each area [J].
        modes : list of tuple
            ``(name, frequency_hz, damping_ratio, group1, group2)`` per mode.
        nominal_frequency_hz : float
            Synchronous frequency [Hz].
        """
        areas = tuple(area_energy_j)
        energy = np.array([area_energy_j[a] for a in areas], dtype=float)
        b, e_eq = participations_from_groups(energy, group_masks(areas, [m[3:] for m in modes]))
        return cls(
            mode_names=tuple(m[0] for m in modes),
            area_names=areas,
            frequency_hz=np.array([m[1] for m in modes], dtype=float),
            damping_ratio=np.array([m[2] for m in modes], dtype=float),
            equivalent_energy_j=e_eq,
            participation=b,
            nominal_frequency_hz=float(nominal_frequency_hz),
        )

    def coincidence_hz(self, f_hz: ArrayLike) -> NDArray:
        r"""Under the ``line`` rule, a line at ``f_hz`` and a line of another job add on a mode
        when closer than its half-bandwidth :math:`\zeta_k f_k`, shape (K, *f.shape) [Hz]."""
        f = np.asarray(f_hz, float)
        width = (self.damping_ratio * self.frequency_hz).reshape((-1,) + (1,) * f.ndim)
        return np.broadcast_to(width, (width.shape[0], *f.shape))

    def resonances(self) -> tuple[NDArray, NDArray]:
        """Frequencies [Hz] and damping ratios [-] of the peaks period scans must resolve."""
        return self.frequency_hz, self.damping_ratio

    def reaches(self, mode: ArrayLike, injection_area: ArrayLike, observed_area: ArrayLike):
        """Whether a job in an area moves an observed area on a mode (both take part in it)."""
        b = self.participation
        return b[mode, injection_area] * b[mode, observed_area] != 0

    def gain_lower_bound_hz_per_w(
        self, f_lo_hz: ArrayLike, f_hi_hz: ArrayLike, injection_area, observed_area
    ) -> NDArray:
        r"""The least gain of every mode over :math:`f \in [f_{lo}, f_{hi}]` [Hz/W], shape
        (K, *S): at an end, since each mode's gain is unimodal in f (peak at :math:`f_k`)."""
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
        return frequency_gain_hz_per_w(
            f[None, ...],
            self.frequency_hz[ex],
            self.damping_ratio[ex],
            self.equivalent_energy_j[ex],
            self.participation[:, inj],
            self.participation[:, obs],
            self.nominal_frequency_hz,
        )
