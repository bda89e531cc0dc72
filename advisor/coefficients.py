r"""The coefficient tensor: per-GPU frequency deviation of every spectral line.

This is the one computation every consumer shares (``docs/architecture.md``). For job ``j`` at
schedule (T, d), harmonic ``n``, mode ``k`` and observed area ``o``,

.. math::

    c_{k o j n} = a_n(d_j)\, G_k(n / T_j;\ b_{k,\mathrm{site}(j)},\ b_{k o})
    \qquad [\mathrm{Hz\ per\ GPU}],

the harmonic amplitude per GPU (:func:`advisor.forcing.harmonic_amplitude_w`) times the modal
gain (:func:`advisor.grid.frequency_gain_hz_per_w`). A job of :math:`N_j` GPUs deviates the
observed frequency by :math:`N_j c_{kojn}` through line ``n`` of mode ``k``. For an uncertain
mode (intervals of frequency and damping) each line's gain is at the worst mode of the box for
that line (:meth:`advisor.grid.ModalGrid.mode_at`), so :math:`c_{kojn}` bounds the line over the
box exactly, and every sum of them (the ``envelope`` rule, the fleet) is the sum of per-line
worsts, a safe bound (:func:`advisor.grid.worst_case_mode`). The screen reads it
at the requested schedules, danger bands over a scan of periods, the optimiser over every
admissible schedule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .case import Case
from .forcing import harmonic_amplitude_w, harmonic_frequency_hz, harmonic_orders, swing_per_gpu_w
from .grid import GWS_TO_J, ModalGrid, frequency_gain_hz_per_w
from .smoothing import SmoothingProfile, fleet_amplitudes_w

__all__ = ["Fleet", "Study", "line_coefficients_hz"]


def line_coefficients_hz(
    grid: ModalGrid,
    harmonics: NDArray,
    mode: ArrayLike,
    injection_area: ArrayLike,
    observed_area: ArrayLike,
    iteration_period_s: ArrayLike,
    duty: ArrayLike,
    swing_w: ArrayLike,
    amplitude_w: NDArray | None = None,
) -> tuple[NDArray, NDArray]:
    """Frequencies and per-GPU deviations of the spectral lines of square-wave schedules.

    All index and schedule arguments broadcast against each other to a shape S; the harmonic
    axis is appended last.

    Parameters
    ----------
    grid : ModalGrid or advisor.network.lines.NetworkLines
        The modes, or the network's response (which computes the lines itself).
    harmonics : numpy.ndarray of int
        Harmonic orders counted, shape (N,).
    mode, injection_area, observed_area : array_like of int
        Mode index, area index of the job's site, observed area index.
    iteration_period_s : array_like
        Iteration period T [s].
    duty : array_like
        Compute duty d in (0, 1) [-].
    swing_w : array_like
        Grid-side swing per GPU, (P_TDP - P_idle)/η [W].
    amplitude_w : numpy.ndarray, optional
        The lines per GPU in place of the square wave's, broadcasting to (*S, N) [W]: a
        smoothed job's (:func:`advisor.smoothing.fleet_amplitudes_w`).

    Returns
    -------
    f_hz : numpy.ndarray
        Line frequencies n/T, shape (*S, N) [Hz].
    c_hz : numpy.ndarray
        Per-GPU deviation of each line, shape (*S, N) [Hz per GPU]; exactly 0 for a vanished
        harmonic and for an area outside the mode.
    """
    if not isinstance(grid, ModalGrid):  # the network's response (advisor.network.lines)
        return grid.line_coefficients_hz(
            harmonics,
            mode,
            injection_area,
            observed_area,
            iteration_period_s,
            duty,
            swing_w,
            amplitude_w=amplitude_w,
        )
    n = np.asarray(harmonics, dtype=float)
    mode, inj, obs = (np.asarray(x) for x in (mode, injection_area, observed_area))
    period = np.asarray(iteration_period_s, dtype=float)[..., None]
    # each factor is computed over the axes it depends on; only the product is full size
    f_hz = harmonic_frequency_hz(n, period)
    if amplitude_w is None:
        amplitude_w = harmonic_amplitude_w(
            n, np.asarray(duty, float)[..., None], np.asarray(swing_w, float)[..., None]
        )
    # the gain is linear in |b_a b_o|: evaluate it with unit participations over (period, mode)
    # and weight it by the participations and amplitudes over (mode, areas, job)
    # an uncertain mode's worst frequency and damping for each line (grid.mode_at)
    fk, zeta = grid.mode_at(f_hz, mode[..., None])
    unit_gain = frequency_gain_hz_per_w(
        f_hz,
        fk,
        zeta,
        grid.equivalent_energy_j[mode][..., None],
        1.0,
        1.0,
        grid.nominal_frequency_hz,
    )
    weight = np.abs(grid.participation[mode, inj] * grid.participation[mode, obs])[..., None]
    c_hz = unit_gain * (weight * amplitude_w)
    return np.broadcast_to(f_hz, c_hz.shape), c_hz


@dataclass(frozen=True)
class Fleet:
    """The jobs of a case as arrays (length J), SI units.

    Attributes
    ----------
    names : tuple of str
        Job names.
    n_gpu : numpy.ndarray
        Requested size [GPUs].
    iteration_period_s : numpy.ndarray
        Requested iteration period [s].
    duty : numpy.ndarray
        Requested compute duty [-].
    swing_w : numpy.ndarray
        Grid-side swing per GPU (P_TDP - P_idle)/η [W].
    tdp_w, idle_w, efficiency : numpy.ndarray
        Board powers [W] and power-chain efficiency [-] behind ``swing_w``.
    area_index : numpy.ndarray of int
        Index of each job's site area in the grid's areas.
    smoothing : tuple of SmoothingProfile or None
        Each job's declared power smoothing (empty: none).
    """

    names: tuple[str, ...]
    n_gpu: NDArray
    iteration_period_s: NDArray
    duty: NDArray
    swing_w: NDArray
    tdp_w: NDArray
    idle_w: NDArray
    efficiency: NDArray
    area_index: NDArray
    smoothing: tuple[SmoothingProfile | None, ...] = ()


@dataclass(frozen=True)
class Study:
    r"""Everything the physics needs from a case, as arrays.

    Attributes
    ----------
    grid : ModalGrid
        The modes (K) over the areas.
    fleet : Fleet
        The jobs (J).
    observed : numpy.ndarray of int
        Indices of the observed areas (O).
    harmonics : numpy.ndarray of int
        Harmonic orders counted (N).
    limit_hz : float
        Largest admissible deviation at an observed area :math:`\Delta f_\max` [Hz].
    rule : str
        ``"line"`` or ``"envelope"``.
    scan_periods_s : tuple of float
        Shortest and longest iteration period scanned for danger bands [s].
    """

    grid: ModalGrid
    fleet: Fleet
    observed: NDArray
    harmonics: NDArray
    limit_hz: float
    rule: str
    scan_periods_s: tuple[float, float]

    @classmethod
    def from_case(cls, case: Case) -> Study:
        """Turn a validated case into arrays (GW s to J, mHz to Hz)."""
        grid = ModalGrid.from_groups(
            {a: spec.kinetic_energy_gws * GWS_TO_J for a, spec in case.areas.items()},
            [(m.name, m.frequency_bounds_hz, m.damping_bounds, *m.between) for m in case.modes],
            case.nominal_frequency_hz,
        )
        area_index = {a: i for i, a in enumerate(grid.area_names)}
        gpus = [case.gpu(j.gpu_model) for j in case.jobs]
        sites = [case.sites[j.site] for j in case.jobs]
        tdp = np.array([g.tdp_w for g in gpus])
        idle = np.array([g.idle_w for g in gpus])
        eff = np.array([s.efficiency for s in sites])
        fleet = Fleet(
            names=tuple(j.name for j in case.jobs),
            n_gpu=np.array([j.gpus for j in case.jobs], dtype=float),
            iteration_period_s=np.array([j.requested_period_s for j in case.jobs]),
            duty=np.array([j.requested_duty for j in case.jobs]),
            swing_w=swing_per_gpu_w(tdp, idle, eff),
            tdp_w=tdp,
            idle_w=idle,
            efficiency=eff,
            area_index=np.array([area_index[s.area] for s in sites], dtype=int),
            smoothing=tuple(
                None if j.power_smoothing is None else SmoothingProfile.from_spec(j.power_smoothing)
                for j in case.jobs
            ),
        )
        return cls(
            grid=grid,
            fleet=fleet,
            observed=np.array([area_index[a] for a in case.observed_areas], dtype=int),
            harmonics=harmonic_orders(case.harmonics),
            limit_hz=case.max_deviation_mhz / 1e3,  # mHz to Hz, correctly rounded
            rule=case.rule,
            scan_periods_s=(case.scan_periods_s[0], case.scan_periods_s[1]),
        )

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(K modes, O observed areas, J jobs, N harmonics)."""
        return (
            len(self.grid.mode_names),
            len(self.observed),
            len(self.fleet.names),
            len(self.harmonics),
        )

    def coefficients(
        self,
        iteration_period_s: ArrayLike | None = None,
        duty: ArrayLike | None = None,
        harmonics: ArrayLike | None = None,
    ) -> tuple[NDArray, NDArray]:
        """The coefficient tensor at the requested schedules or at others.

        Parameters
        ----------
        iteration_period_s, duty : array_like, optional
            Schedules broadcasting against (K, O, J) [s], [-]: shape (J,) for one schedule per
            job, (P, 1, 1, J) or (P, 1, 1, 1) for a scan, (K, 1, 1) for one period per mode;
            default the requested ones.
        harmonics : array_like of int, optional
            Orders to evaluate; default the case's ``1 .. harmonics``.

        Returns
        -------
        f_hz : numpy.ndarray
            Line frequencies n/T, shape (..., K, O, J, N), the same along K and O [Hz].
        c_hz : numpy.ndarray
            Per-GPU deviations, shape (..., K, O, J, N) [Hz per GPU].
        """
        fl = self.fleet
        period = fl.iteration_period_s if iteration_period_s is None else iteration_period_s
        duty = fl.duty if duty is None else duty
        n = self.harmonics if harmonics is None else np.atleast_1d(np.asarray(harmonics))
        k = len(self.grid.mode_names)
        return line_coefficients_hz(
            self.grid,
            n,
            np.arange(k)[:, None, None],
            fl.area_index[None, None, :],
            self.observed[None, :, None],
            period,
            duty,
            fl.swing_w,
            amplitude_w=fleet_amplitudes_w(fl, n, period, duty),
        )
