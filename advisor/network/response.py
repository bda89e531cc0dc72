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
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from .model import NetworkModel

__all__ = ["ModalResponse", "frequency_response", "modal_response"]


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


@dataclass(frozen=True)
class ModalResponse:
    r"""Frequency responses as partial fractions over the model's modes, cheap at any frequency.

    :math:`H(s) = e\,s + d + \sum_k r_k / (s - \lambda_k)`: the residues
    :math:`r_k = (c^\top v_k)(w_k^H b) / (w_k^H T v_k)` from the left and right eigenvectors of
    the pencil, the constant from one direct solve (the algebraic network answers an injection at
    once: a bus angle has a feedthrough the finite modes do not carry), the slope :math:`e` for a
    bus frequency :math:`s\theta/2\pi` (its angle's feedthrough over :math:`2\pi`). Built once,
    then evaluated at any number of frequencies by one matrix product.

    Attributes
    ----------
    poles : numpy.ndarray of complex
        :math:`\lambda_k` [1/s], shape (P,).
    residues : numpy.ndarray of complex
        Shape (Q, P): one row per output (the observed buses, then the areas).
    constant, slope : numpy.ndarray of complex
        :math:`d` [Hz/W] and :math:`e` [Hz s/W], shape (Q,).
    outputs : tuple of str
        Names of the Q outputs.
    check_error : float
        Largest relative difference from direct sparse solves at the check frequencies.
    """

    poles: NDArray
    residues: NDArray
    constant: NDArray
    slope: NDArray
    outputs: tuple[str, ...]
    check_error: float

    def __call__(self, f_hz: ArrayLike) -> NDArray:
        """The responses at ``f_hz``, shape (*f.shape, Q) [Hz/W]."""
        f = np.asarray(f_hz, float)
        s = 2j * np.pi * f[..., None]
        return (1.0 / (s - self.poles)) @ self.residues.T + self.constant + self.slope * s


def _solve(model: NetworkModel, bus, f_hz: float) -> NDArray:
    """Every variable's response to a unit injection [W] at ``bus`` at ``f_hz``."""
    size = model.jacobian.shape[0]
    rhs = np.zeros(size, dtype=complex)
    rhs[model.bus_angle[model.bus_position(bus)]] = 1.0 / (model.base_mva * 1e6)
    s = 2j * np.pi * f_hz
    pencil = s * sp.diags(model.time_constants, format="csc") - model.jacobian.tocsc()
    return spla.splu(pencil.tocsc()).solve(rhs)


def modal_response(
    model: NetworkModel,
    bus,
    observe_buses: Sequence = (),
    areas: Mapping[str, Sequence[int]] | None = None,
    check_hz: Sequence[float] = (0.1, 0.3, 0.6, 1.0, 3.0),
    eig=None,
) -> ModalResponse:
    """:class:`ModalResponse` of the bus and area frequencies to an injection at ``bus``.

    Checked against :func:`frequency_response` (direct sparse solves) at ``check_hz``: a model
    whose eigenvectors are too ill-conditioned for partial fractions shows there
    (``check_error``). ``eig`` may pass :func:`advisor.network.modes.eigen` computed before.
    """
    from .modes import eigen

    lam, left, right = eigen(model) if eig is None else eig
    size = model.jacobian.shape[0]
    b = np.zeros(size)
    b[model.bus_angle[model.bus_position(bus)]] = 1.0 / (model.base_mva * 1e6)
    norm = np.einsum("ik,i,ik->k", left.conj(), model.time_constants, right)
    weight = (left.conj().T @ b) / norm  # (P,)
    # the base quantities: bus angles [rad/W] and area speeds [Hz/W], as rows over variables
    base, is_bus, names = [], [], []
    for ob in observe_buses:
        row = np.zeros(size)
        row[model.bus_angle[model.bus_position(ob)]] = 1.0
        base.append(row)
        is_bus.append(True)
        names.append(f"bus {ob}")
    for name, machines in (areas or {}).items():
        idx = np.asarray(machines, dtype=int)
        e = model.machine_energy_j[idx]
        row = np.zeros(size)
        row[model.machine_omega[idx]] = model.nominal_frequency_hz * e / e.sum()
        base.append(row)
        is_bus.append(False)
        names.append(f"area {name}")
    c = np.array(base).reshape(len(names), size)
    is_bus = np.array(is_bus, dtype=bool)
    r = (c @ right) * weight  # (Q, P) residues of the base quantities
    # their feedthrough from one direct solve
    f0 = float(check_hz[0]) if len(check_hz) else 1.0
    s0 = 2j * np.pi * f0
    feed = c @ _solve(model, bus, f0) - (1.0 / (s0 - lam)) @ r.T
    two_pi = 2 * np.pi
    residues = np.where(is_bus[:, None], lam * r / two_pi, r)
    constant = np.where(is_bus, r.sum(axis=1) / two_pi, feed)
    slope = np.where(is_bus, feed / two_pi, 0.0)
    out = ModalResponse(lam, residues, constant, slope, tuple(names), 0.0)
    direct = np.hstack(frequency_response(model, bus, check_hz, observe_buses, areas))
    got = out(np.asarray(check_hz, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.abs(got - direct) / np.maximum(np.abs(direct), 1e-300)
    return ModalResponse(
        lam, residues, constant, slope, out.outputs, float(err.max()) if err.size else 0.0
    )
