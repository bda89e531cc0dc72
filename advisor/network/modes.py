r"""Electromechanical modes of a linearised network: frequency, damping, shapes, coherent groups.

The modes are the finite eigenvalues of the pencil :math:`(J, \mathrm{diag}\,T)` of
:mod:`advisor.network.model` (the algebraic variables and zero-time-constant states kept, so
nothing is inverted that may be singular), from one dense generalised eigensolve with left and
right eigenvectors (LAPACK through scipy; about 8 s for the IEEE 39-bus case's 699 variables).
A mode is electromechanical when the rotor angles and speeds hold at least
:data:`ELECTROMECHANICAL_SHARE` of its participation (on the IEEE 39-bus case they hold 10-20 %
of each of its ten electromechanical modes, the rest being mostly subtransient fluxes and
governor lags, and none of the others),
:math:`p_{ik} = |w_{ik}||v_{ik}| / \sum_i |w_{ik}||v_{ik}|` over the states. Its rotor-speed
mode shape, turned so that the machine that swings most has phase 0, splits the machines into
two coherent groups by the sign of its real part; the groups' kinetic energies (on each machine's
own rating) give the two-group equivalent :math:`E_\mathrm{eq} = E_1E_2/(E_1+E_2)` and
:math:`B = E_2/(E_1+E_2)` of the screening core. A mode is *inter-area* when the smaller group
is swung by the system at large: the machines swinging at least :data:`SWING_SHARE` of the
largest swing hold at least :data:`INTER_AREA_SHARE` of the kinetic energy; *local* (one plant
or a few against the rest) otherwise. On the IEEE 39-bus case this marks the 0.641 Hz mode
alone, where every machine swings at least 0.41 of the largest; in the eight others the
machines swinging a quarter of the largest hold 6-21 % of the kinetic energy.

References
----------
.. [1] P. Kundur, *Power System Stability and Control*, McGraw-Hill, 1994, sec. 12.2-12.3
   (participation factors, mode shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

from .model import NetworkModel

__all__ = [
    "ELECTROMECHANICAL_SHARE",
    "INTER_AREA_SHARE",
    "SWING_SHARE",
    "NetworkMode",
    "electromechanical_modes",
]

#: Share of a mode's participation in rotor angles and speeds that makes it electromechanical.
ELECTROMECHANICAL_SHARE = 0.08
#: A machine swings in a mode when its rotor-speed amplitude is this share of the largest.
SWING_SHARE = 0.25
#: Share of the kinetic energy the swinging machines must hold for an inter-area mode.
INTER_AREA_SHARE = 0.5


@dataclass(frozen=True)
class NetworkMode:
    """One electromechanical mode.

    Attributes
    ----------
    frequency_hz, damping_ratio : float
        :math:`f = \\Im\\lambda / 2\\pi` [Hz] and :math:`\\zeta = -\\Re\\lambda / |\\lambda|` [-].
    eigenvalue : complex
        :math:`\\lambda` [1/s].
    electromechanical_share : float
        Share of the participation in rotor angles and speeds [-].
    machine_participation : numpy.ndarray
        Per machine, the participation of its angle and speed [-], shape (G,).
    shape : numpy.ndarray of complex
        Rotor-speed mode shape, largest entry 1 at phase 0, shape (G,).
    groups : tuple of numpy.ndarray
        Machine indices of the two coherent groups (group 1 holds the largest swing).
    group_energy_j : tuple of float
        :math:`E_1, E_2` [J].
    kind : str
        ``inter-area`` or ``local``.
    bus_shape : numpy.ndarray of complex
        Bus-angle mode shape, relative to the rotor angle of the machine that swings most, shape
        (B,): a bus swings with group 1 where its real part is positive.
    """

    frequency_hz: float
    damping_ratio: float
    eigenvalue: complex
    electromechanical_share: float
    machine_participation: NDArray
    shape: NDArray
    groups: tuple[NDArray, NDArray]
    group_energy_j: tuple[float, float]
    kind: str
    bus_shape: NDArray | None = None

    @property
    def equivalent_energy_j(self) -> float:
        """:math:`E_\\mathrm{eq} = E_1E_2/(E_1+E_2)` [J]."""
        e1, e2 = self.group_energy_j
        return e1 * e2 / (e1 + e2)

    @property
    def participation_b(self) -> float:
        """:math:`B = E_2/(E_1+E_2)`, group 1's participation [-]."""
        e1, e2 = self.group_energy_j
        return e2 / (e1 + e2)


def eigen(model: NetworkModel) -> tuple[NDArray, NDArray, NDArray]:
    """Finite eigenvalues [1/s] of the linearised DAE and their left and right eigenvectors."""
    a = model.jacobian.toarray()
    e = np.diag(model.time_constants)
    lam, left, right = la.eig(a, e, left=True, right=True)
    finite = np.isfinite(lam) & (np.abs(lam) < 1e6)
    return lam[finite], left[:, finite], right[:, finite]


def electromechanical_modes(
    model: NetworkModel, f_min_hz: float = 0.05, f_max_hz: float = 3.0
) -> list[NetworkMode]:
    """The electromechanical modes between ``f_min_hz`` and ``f_max_hz``, by frequency."""
    lam, left, right = eigen(model)
    n = model.n_states
    f = lam.imag / (2 * np.pi)
    keep = (f >= f_min_hz) & (f <= f_max_hz)
    out = []
    g = model.machine_energy_j
    for k in np.flatnonzero(keep):
        p = np.abs(left[:n, k]) * np.abs(right[:n, k])
        if p.sum() <= 0:
            continue
        p = p / p.sum()
        per_machine = p[model.machine_omega] + p[model.machine_delta]
        share = float(per_machine.sum())
        if share < ELECTROMECHANICAL_SHARE:
            continue
        shape = right[model.machine_omega, k]
        top = int(np.argmax(np.abs(shape)))
        bus_shape = right[model.bus_angle, k] / right[model.machine_delta[top], k]
        shape = shape / shape[top]  # largest swing 1 at phase 0
        one = np.flatnonzero(shape.real >= 0)
        two = np.flatnonzero(shape.real < 0)
        if two.size == 0:
            continue  # every machine in phase: not an oscillation between groups
        e1, e2 = float(g[one].sum()), float(g[two].sum())
        swinging = float(g[np.abs(shape) >= SWING_SHARE].sum())
        kind = "inter-area" if swinging >= INTER_AREA_SHARE * g.sum() else "local"
        out.append(
            NetworkMode(
                frequency_hz=float(f[k]),
                damping_ratio=float(-lam[k].real / abs(lam[k])),
                eigenvalue=complex(lam[k]),
                electromechanical_share=share,
                machine_participation=per_machine,
                shape=shape,
                groups=(one, two),
                group_energy_j=(e1, e2),
                kind=kind,
                bus_shape=bus_shape,
            )
        )
    return sorted(out, key=lambda m: m.frequency_hz)
