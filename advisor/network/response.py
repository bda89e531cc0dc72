r"""Frequency response of the linearised network to an active-power injection at a bus.

For each frequency f, one sparse LU factorisation of :math:`s\,\mathrm{diag}\,T - J` at
:math:`s = j2\pi f` (:mod:`advisor.network.model`) and one solve give every variable's response
to a unit injection at the bus. Read off:

- a bus's frequency deviation, :math:`\Delta f = s\,\Delta\theta / 2\pi` from its angle [Hz]
  (the ideal frequency; ANDES's BusFreq device adds a measurement filter of a few tens of ms);
- an area's centre-of-inertia frequency, :math:`f_s \sum_i E_i \Delta\omega_i / \sum_i E_i` over
  its machines [Hz].

Results are per watt injected: multiply by a line's amplitude [W] to get its deviation [Hz]. The
magnitude is what the screen uses; the phase is kept for validation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from .model import NetworkModel

__all__ = ["frequency_response"]


def frequency_response(
    model: NetworkModel,
    bus,
    f_hz: ArrayLike,
    observe_buses: Sequence = (),
    areas: Mapping[str, Sequence[int]] | None = None,
) -> tuple[NDArray, NDArray]:
    """Response of bus and area frequencies to an injection at ``bus`` [Hz per W].

    Parameters
    ----------
    model : NetworkModel
        The linearised case.
    bus
        The injection bus (case number or name).
    f_hz : array_like
        Frequencies of the injected line, shape (F,) [Hz].
    observe_buses : sequence
        Buses whose frequency to return.
    areas : mapping, optional
        Area name -> machine indices whose centre-of-inertia frequency to return.

    Returns
    -------
    bus_hz_per_w : numpy.ndarray of complex
        Shape (F, len(observe_buses)) [Hz/W].
    area_hz_per_w : numpy.ndarray of complex
        Shape (F, len(areas)) [Hz/W].
    """
    f = np.atleast_1d(np.asarray(f_hz, float))
    size = model.jacobian.shape[0]
    rhs = np.zeros(size, dtype=complex)
    # a load of +ΔP at the bus: its active-power balance is the bus angle's equation
    rhs[model.bus_angle[model.bus_position(bus)]] = 1.0 / (model.base_mva * 1e6)
    obs = np.array([model.bus_angle[model.bus_position(b)] for b in observe_buses], dtype=int)
    areas = dict(areas or {})
    weights = []
    for machines in areas.values():
        idx = np.asarray(machines, dtype=int)
        e = model.machine_energy_j[idx]
        weights.append((model.machine_omega[idx], e / e.sum()))
    t = sp.diags(model.time_constants, format="csc")
    jac = model.jacobian.tocsc()
    out_bus = np.empty((f.size, obs.size), dtype=complex)
    out_area = np.empty((f.size, len(weights)), dtype=complex)
    fs = model.nominal_frequency_hz
    for i, fi in enumerate(f):
        s = 2j * np.pi * fi
        z = spla.splu((s * t - jac).tocsc()).solve(rhs)
        out_bus[i] = s * z[obs] / (2 * np.pi)
        for a, (omega, w) in enumerate(weights):
            out_area[i, a] = fs * (w @ z[omega])
    return out_bus, out_area
