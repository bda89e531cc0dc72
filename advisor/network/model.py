r"""A dynamic case through ANDES: power flow, initialisation and the linearised DAE.

ANDES writes a dynamic model as :math:`T \dot x = f(x, y)`, :math:`0 = g(x, y)`, with the time
constants :math:`T` on the diagonal (a state with :math:`T = 0` is algebraic: a lag or lead-lag
whose time constant is zero). Linearised at the operating point, an active-power injection
:math:`\Delta P` at bus k enters the bus's active-power balance, the equation of its angle
variable, and the response at :math:`s = j 2\pi f` solves

.. math::

    \begin{bmatrix} sT - f_x & -f_y \\ -g_x & -g_y \end{bmatrix}
    \begin{bmatrix} \Delta x \\ \Delta y \end{bmatrix}
    = \begin{bmatrix} 0 \\ e_k\, \Delta P / S_\mathrm{base} \end{bmatrix},

one sparse factorisation per frequency (:mod:`advisor.network.response`). Everything here is in
ANDES's per-unit on the system base; conversion to SI happens at the edges (W, Hz, J).

References
----------
.. [1] H. Cui, F. Li and K. Tomsovic, "Hybrid Symbolic-Numeric Framework for Power System
   Modeling and Analysis", IEEE Trans. Power Systems 36(2), 2021 (ANDES).
.. [2] ``../shared/notes/andes.md``: facts measured here on ANDES 2.0 and the IEEE 39-bus case.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import warnings
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..errors import CaseError, Problem

__all__ = [
    "CACHE_SIZE",
    "LOAD_PREFIX",
    "NetworkModel",
    "UnknownBus",
    "add_constant_power_loads",
    "area_machines",
    "bus_key",
    "load_network",
]

#: Operating points kept in memory by :func:`load_network` (each a few MB for IEEE 39).
CACHE_SIZE = 8
#: Prefix of the ``idx`` of the PQ and ZIP devices :func:`add_constant_power_loads` adds.
LOAD_PREFIX = "advisor_load_"


class UnknownBus(CaseError):
    """A load was asked for at a bus the model does not have (``bus`` holds it)."""

    def __init__(self, source: str, bus, known: str) -> None:
        super().__init__(source, [Problem("loads", f"no such bus (buses: {known})", bus)])
        self.bus = bus
        self.known = known

    def __reduce__(self):  # raised in a worker process, it must cross back
        return (UnknownBus, (self.source, self.bus, self.known))


def _andes():
    try:
        import andes
    except ImportError:
        msg = "the network model needs ANDES: pip install 'advisor[network]'"
        raise CaseError.single("andes", "", msg) from None
    andes.config_logger(stream_level=logging.CRITICAL)  # problems are reported as CaseError
    return andes


@dataclass(frozen=True)
class NetworkModel:
    """A dynamic case linearised at its operating point (ANDES per unit inside).

    Attributes
    ----------
    source, sha256 : str
        The model file and its SHA-256 (None for a built-in case ANDES could not name a file for).
    base_mva, nominal_frequency_hz : float
        System base [MVA] and nominal frequency [Hz].
    jacobian : scipy.sparse.csc_matrix
        :math:`[[f_x, f_y], [g_x, g_y]]`, states first, shape (n + m, n + m) [pu].
    time_constants : numpy.ndarray
        :math:`T` of every state, then 0 for every algebraic variable, shape (n + m,) [s].
    n_states : int
        n.
    variable_names : tuple of str
        The n + m variable names, as ANDES gives them.
    bus_ids : tuple
        ANDES bus indices (the case's bus numbers).
    bus_angle : numpy.ndarray of int
        Position of each bus's angle variable (and of its active-power balance) in the
        variables, shape (B,).
    bus_area : numpy.ndarray
        The area number of each bus (ANDES ``Bus.area``), shape (B,).
    machine_names : tuple of str
        Synchronous machines (GENROU, GENCLS), in ANDES order.
    machine_bus : numpy.ndarray
        Bus of each machine, shape (G,).
    machine_energy_j : numpy.ndarray
        Kinetic energy :math:`E = M S_n / 2` of each machine on its own rating [J], shape (G,).
    machine_omega, machine_delta : numpy.ndarray of int
        Positions of each machine's rotor speed and angle states.
    operating_point : dict
        Total load and generation [MW] and the power-flow iterations, for the record.
    """

    source: str
    sha256: str | None
    base_mva: float
    nominal_frequency_hz: float
    jacobian: sp.csc_matrix
    time_constants: NDArray
    n_states: int
    variable_names: tuple[str, ...]
    bus_ids: tuple
    bus_angle: NDArray
    bus_area: NDArray
    machine_names: tuple[str, ...]
    machine_bus: NDArray
    machine_energy_j: NDArray
    machine_omega: NDArray
    machine_delta: NDArray
    operating_point: dict

    def bus_position(self, bus) -> int:
        """Index of a bus (by its case number or name) in :attr:`bus_ids`."""
        for i, b in enumerate(self.bus_ids):
            if b == bus or str(b) == str(bus):
                return i
        known = ", ".join(map(str, self.bus_ids[:12])) + (" ..." if len(self.bus_ids) > 12 else "")
        raise CaseError.single(self.source, "bus", f"no such bus (buses: {known})", bus)


def _sparse(m) -> sp.csc_matrix:
    """A kvxopt sparse matrix as scipy's."""
    rows, cols = m.size
    i = np.array(m.I, dtype=int).ravel()
    j = np.array(m.J, dtype=int).ravel()
    v = np.array(m.V, dtype=float).ravel()
    return sp.csc_matrix((v, (i, j)), shape=(rows, cols))


def _resolve(case: str | Path, andes) -> tuple[str, Path | None]:
    path = Path(case)
    if path.is_file():
        return str(path), path
    try:
        found = andes.get_case(str(case), check=True)
    except Exception:  # ANDES raises FileNotFoundError or a bare Exception
        found = None
    if found:
        return str(case), Path(found)
    raise CaseError.single(
        str(case), "", "no such file, and no ANDES case of that name (e.g. ieee39/ieee39_full.xlsx)"
    )


def load_network(
    case: str | Path,
    dyr: str | Path | None = None,
    loads_w: Mapping | None = None,
) -> NetworkModel:
    """Load a dynamic case, add loads, solve its power flow, initialise it and linearise it.

    Parameters
    ----------
    case : str or pathlib.Path
        A model file in a format ANDES reads (xlsx, json, PSS/E ``raw``), or the name of a
        case shipped with ANDES (``"ieee39/ieee39_full.xlsx"``).
    dyr : str or pathlib.Path, optional
        The PSS/E ``dyr`` file of dynamic data beside a ``raw`` file.
    loads_w : mapping, optional
        Bus (case number or name) -> active power [W] to add there as a constant-power load
        before the power flow (:func:`add_constant_power_loads`): the operating point to
        linearise about. Default none: the case as shipped.

    Returns
    -------
    NetworkModel
        Cached in memory per model file, dyr file and loads (their SHA-256 and values, the
        :data:`CACHE_SIZE` most recent): the same operating point is loaded once per process.
        Treat it as read-only.

    Raises
    ------
    CaseError
        When the file cannot be read, the power flow does not converge, the case has no
        synchronous machine, or the initialisation fails; naming the file. :class:`UnknownBus`
        when a load's bus is not in the model.
    """
    andes = _andes()
    source, path = _resolve(case, andes)
    kwargs = {"setup": False, "no_output": True, "default_config": True}
    if dyr is not None:
        if not Path(dyr).is_file():
            raise CaseError.single(str(dyr), "", "no such file")
        kwargs["addfile"] = str(dyr)
    loads = _load_items(loads_w)
    key = (
        _sha256(path),
        _sha256(Path(dyr)) if dyr is not None else None,
        tuple((str(b), w) for b, w in loads),
    )
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    with _quiet():
        model = _load(andes, source, path, kwargs, loads)
    _CACHE[key] = model
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return model


_CACHE: OrderedDict[tuple, NetworkModel] = OrderedDict()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _load_items(loads_w: Mapping | None) -> list[tuple[object, float]]:
    """The loads as (bus, W) in a fixed order (by the bus's text), rounded to the milliwatt
    (one operating point whatever the last bits of a sum), zero loads left out."""
    items = [(b, round(float(w), 3)) for b, w in (loads_w or {}).items()]
    items = [(b, w) for b, w in items if w != 0.0]
    return sorted(items, key=lambda x: str(x[0]))


def add_constant_power_loads(
    ss, loads: list[tuple[object, float]], source: str, first: int = 0
) -> list[tuple[str, object]]:
    r"""Add each load as a PQ device (:math:`P`, :math:`Q = 0`) with a ZIP at 100 % constant
    power on it, to a system not yet set up; returns each ZIP's ``idx`` and ANDES bus, in order.

    ANDES turns a plain PQ load into a constant impedance for dynamics; the ZIP keeps the
    added load at constant power in the linearisation and in simulation, as a data centre's
    power electronics draw it; ``first`` numbers the devices' ``idx``. Reactive power is taken
    as zero: the campus's front ends (active power-factor correction) run at about unity power
    factor, and a modest reactive draw moves the voltages, not the electromechanical response
    compared here.

    Raises
    ------
    UnknownBus
        When a bus is not in the model.
    """
    zips = []
    for i, (bus, watts) in enumerate(loads, start=first):
        key = bus_key(ss, bus, source)
        pq, zp = f"{LOAD_PREFIX}pq_{i}", f"{LOAD_PREFIX}zip_{i}"
        ss.add("PQ", {"idx": pq, "bus": key, "p0": watts / (ss.config.mva * 1e6), "q0": 0.0})
        ss.add(
            "ZIP",
            {"idx": zp, "pq": pq, "kpp": 100.0, "kpi": 0.0, "kpz": 0.0,
             "kqp": 100.0, "kqi": 0.0, "kqz": 0.0},
        )  # fmt: skip
        zips.append((zp, key))
    return zips


def bus_key(ss, bus, source: str):
    """The ANDES ``idx`` of a bus given by its number or name.

    Raises
    ------
    UnknownBus
        When the model has no such bus.
    """
    ids = list(ss.Bus.idx.v)
    if bus in ids:
        return bus
    names = [str(x) for x in ss.Bus.name.v]
    if str(bus) in names:
        return ids[names.index(str(bus))]
    text = [str(x) for x in ids]
    if str(bus) in text:
        return ids[text.index(str(bus))]
    known = ", ".join(text[:12]) + (" ..." if len(ids) > 12 else "")
    raise UnknownBus(source, bus, known)


@contextlib.contextmanager
def _quiet():
    """ANDES's banners and its dependencies' deprecation warnings (pandas, on its own calls)
    are not the user's concern: problems come back as CaseError."""
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def _load(
    andes, source: str, path: Path, kwargs: dict, loads: list[tuple[object, float]]
) -> NetworkModel:
    try:
        ss = andes.load(str(path), **kwargs)
    except Exception as err:  # ANDES's parsers raise many kinds
        raise CaseError.single(source, "", f"ANDES cannot read the case: {err}") from None
    if ss is None:
        raise CaseError.single(source, "", "ANDES cannot read the case")
    base_load_mw = float(np.sum(ss.PQ.p0.v) * ss.config.mva) if ss.PQ.n else 0.0
    add_constant_power_loads(ss, loads, source)
    try:
        ss.setup()
    except Exception as err:
        raise CaseError.single(source, "", f"ANDES cannot set the case up: {err}") from None
    ss.PFlow.run()
    if not ss.PFlow.converged:
        added = f" with {sum(w for _, w in loads) / 1e6:.1f} MW added" if loads else ""
        raise CaseError.single(
            source,
            "power flow",
            f"did not converge{added} ({ss.PFlow.niter} iterations, "
            f"mismatch {ss.PFlow.mis[-1]:.3g} pu)",
        )
    machines = [m for m in ("GENROU", "GENCLS") if getattr(ss, m).n > 0]
    if not machines:
        raise CaseError.single(source, "", "the case has no synchronous machine (GENROU, GENCLS)")
    op = _operating_point(ss, loads, base_load_mw)
    op["andes"] = str(andes.__version__)
    ok = ss.TDS.init()
    if ok is False or not ss.TDS.initialized:
        raise CaseError.single(source, "", "the dynamic initialisation failed")
    dae = ss.dae
    n, m = dae.n, dae.m
    jac = sp.bmat(
        [[_sparse(dae.fx), _sparse(dae.fy)], [_sparse(dae.gx), _sparse(dae.gy)]], format="csc"
    )
    tc = np.concatenate([np.asarray(dae.Tf, float), np.zeros(m)])
    names = tuple(dae.x_name) + tuple(dae.y_name)
    bus_ids = tuple(ss.Bus.idx.v)
    bus_angle = n + np.asarray(ss.Bus.a.a, dtype=int)
    mach_names, mach_bus, energy, omega, delta = _machines(ss)
    return NetworkModel(
        source=source,
        sha256=_sha256(path) if path is not None else None,
        base_mva=float(ss.config.mva),
        nominal_frequency_hz=float(ss.config.freq),
        jacobian=jac,
        time_constants=tc,
        n_states=int(n),
        variable_names=names,
        bus_ids=bus_ids,
        bus_angle=bus_angle,
        bus_area=np.asarray(ss.Bus.area.v),
        machine_names=mach_names,
        machine_bus=mach_bus,
        machine_energy_j=energy,
        machine_omega=omega,
        machine_delta=delta,
        operating_point=op,
    )


def _operating_point(ss, loads: list[tuple[object, float]], base_load_mw: float) -> dict:
    """The power flow's result, for the record: loads added [MW per bus], total load and
    generation [MW], the slack's output [MW], the loaded buses' voltages [pu, deg]."""
    mva = ss.config.mva
    gen_p = 0.0
    for name in ("PV", "Slack"):
        dev = getattr(ss, name)
        if dev.n:
            gen_p += float(np.sum(np.asarray(dev.p.v) * np.asarray(dev.u.v)))
    slack = float(np.sum(np.asarray(ss.Slack.p.v) * np.asarray(ss.Slack.u.v))) if ss.Slack.n else 0
    ids = list(ss.Bus.idx.v)
    added = {}
    voltage = {}
    for dev_i in range(ss.PQ.n):
        idx = ss.PQ.idx.v[dev_i]
        if str(idx).startswith(LOAD_PREFIX):
            bus = ss.PQ.bus.v[dev_i]
            added[str(bus)] = added.get(str(bus), 0.0) + float(ss.PQ.p0.v[dev_i]) * mva
            k = ids.index(bus)
            voltage[str(bus)] = {
                "v_pu": round(float(ss.Bus.v.v[k]), 6),
                "angle_deg": round(float(np.degrees(ss.Bus.a.v[k])), 4),
            }
    return {
        "added_loads_mw": {b: round(w, 6) for b, w in added.items()},
        "added_reactive_mvar": 0.0,
        "added_load_model": "constant power (PQ + ZIP 100 % P), unity power factor",
        "case_load_mw": round(base_load_mw, 6),
        "load_mw": round(base_load_mw + sum(added.values()), 6),
        "generation_mw": round(gen_p * mva, 6),
        "slack_generation_mw": round(slack * mva, 6),
        "loaded_bus_voltages": voltage,
        "power_flow_iterations": int(ss.PFlow.niter),
        "power_flow_converged": bool(ss.PFlow.converged),
    }


def _machines(ss) -> tuple[tuple[str, ...], NDArray, NDArray, NDArray, NDArray]:
    """Online synchronous machines: names, buses, kinetic energies [J], and the addresses of
    their rotor speeds and angles among the states, in one order (GENROU, then GENCLS)."""
    names, buses, energy, omega, delta = [], [], [], [], []
    for mname in ("GENROU", "GENCLS"):
        dev = getattr(ss, mname)
        if dev.n == 0:
            continue
        on = np.asarray(dev.u.v, float) > 0
        names += [str(i) for i, u in zip(dev.idx.v, on, strict=True) if u]
        buses += [b for b, u in zip(dev.bus.v, on, strict=True) if u]
        # the case gives M = 2H on each machine's own rating Sn; after setup ANDES holds it on
        # the system base, M_sys = M Sn / S_base, so E = H Sn = M_sys S_base / 2 [MJ]
        energy += list(0.5 * np.asarray(dev.M.v)[on] * ss.config.mva * 1e6)
        omega += list(np.asarray(dev.omega.a)[on])
        delta += list(np.asarray(dev.delta.a)[on])
    return (
        tuple(names),
        np.asarray(buses),
        np.asarray(energy, float),
        np.asarray(omega, dtype=int),
        np.asarray(delta, dtype=int),
    )


def area_machines(model: NetworkModel) -> dict[str, NDArray]:
    """Each area of the model (the case's own ``area`` of each bus) -> its machines' indices.

    Areas without a machine are left out: they have no centre of inertia.
    """
    bus_area = dict(zip(model.bus_ids, model.bus_area, strict=True))
    out: dict[str, NDArray] = {}
    for a in sorted({bus_area[b] for b in model.machine_bus}, key=str):
        out[str(a)] = np.flatnonzero([bus_area[b] == a for b in model.machine_bus])
    return out
