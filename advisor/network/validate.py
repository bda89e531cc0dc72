r"""Nonlinear validation: ANDES time-domain simulation of a job's square wave at its bus.

For each period, the dynamic case is simulated with the job's grid-side square wave as a
constant-power load at its bus (a PQ device carrying it, and a ZIP device at 100 % constant
power whose ``pp0`` is set at every step through ``TDS.callpert``: ANDES turns ordinary PQ
loads into constant impedance in simulation), with the trapezoid method at a fixed 1/32 s step
(``../shared/notes/andes.md``). The steady part of each area's centre-of-inertia frequency (after
``settle_s``) is fitted with the lines of the period by least squares, and each line's amplitude
is set beside the network response's :math:`|H| a_n` (:mod:`advisor.network.response`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..errors import CaseError
from ..forcing import harmonic_amplitude_w
from .model import _andes, _quiet, _resolve, load_network
from .response import frequency_response

__all__ = ["SIM_STEP_S", "simulate_lines"]

#: Fixed integration step [s] (1/32 s converges; 1/30 s and 0.01 s can end on a zero-length step).
SIM_STEP_S = 1.0 / 32.0


def simulate_lines(
    network_case: str,
    bus,
    periods_s: Sequence[float],
    duty: float,
    swing_w: float,
    harmonics: int = 5,
    duration_s: float = 60.0,
    settle_s: float = 30.0,
) -> pd.DataFrame:
    """Line amplitudes of each area's centre-of-inertia frequency, simulated and linear.

    Parameters
    ----------
    network_case : str
        ANDES case file or name.
    bus
        The load's bus.
    periods_s : sequence of float
        Iteration periods to simulate [s].
    duty, swing_w : float
        The square wave's duty [-] and grid-side swing [W] (its floor is left out: a constant
        load moves the operating point by a little, not the lines).
    harmonics : int
        Lines fitted and compared.
    duration_s, settle_s : float
        Simulated time, and the start of the steady window [s].

    Returns
    -------
    pandas.DataFrame
        ``iteration_period_s, area, harmonic, frequency_hz, simulated_mhz, network_mhz, ratio``.
    """
    andes = _andes()
    source, path = _resolve(network_case, andes)
    model = load_network(network_case)
    bus_area = dict(zip(model.bus_ids, model.bus_area, strict=True))
    areas = {}
    for a in sorted({bus_area[b] for b in model.machine_bus}, key=str):
        areas[str(a)] = np.flatnonzero([bus_area[b] == a for b in model.machine_bus])
    n = np.arange(1, harmonics + 1)
    rows = []
    for period in periods_s:
        t, omega = _simulate(andes, source, path, bus, float(period), duty, swing_w, duration_s)
        keep = t >= settle_s
        if keep.sum() < 8 * harmonics:
            raise CaseError.single(source, "", "the steady window holds too few samples", settle_s)
        tt = t[keep]
        arg = 2 * math.pi * np.outer(tt, n) / period
        design = np.hstack([np.ones((tt.size, 1)), np.cos(arg), np.sin(arg)])
        amp = harmonic_amplitude_w(n, duty, swing_w)
        _, lin = frequency_response(model, bus, n / period, areas=areas)
        for q, (name, machines) in enumerate(areas.items()):
            e = model.machine_energy_j[machines]
            coi = (omega[:, machines] @ e) / e.sum() * model.nominal_frequency_hz
            coef = np.linalg.lstsq(design, coi[keep], rcond=None)[0]
            sim = np.hypot(coef[1 : harmonics + 1], coef[harmonics + 1 :])
            net = np.abs(lin[:, q]) * amp
            for i, k in enumerate(n):
                rows.append(
                    {
                        "iteration_period_s": float(period),
                        "area": name,
                        "harmonic": int(k),
                        "frequency_hz": k / period,
                        "simulated_mhz": sim[i] * 1e3,
                        "network_mhz": net[i] * 1e3,
                        "ratio": sim[i] / net[i] if net[i] > 0 else math.nan,
                    }
                )
    return pd.DataFrame(rows)


def _simulate(andes, source, path, bus, period, duty, swing_w, duration_s):
    """Times [s] and rotor speeds [pu] of every GENROU machine under the square wave."""
    with _quiet():
        ss = andes.load(str(path), setup=False, no_output=True, default_config=True)
        ss.add("PQ", {"idx": "PQ_advisor", "bus": bus, "p0": 0.0, "q0": 0.0})
        ss.add(
            "ZIP",
            {
                "idx": "ZIP_advisor",
                "pq": "PQ_advisor",
                "kpp": 100.0,
                "kpi": 0.0,
                "kpz": 0.0,
                "kqp": 100.0,
                "kqi": 0.0,
                "kqz": 0.0,
            },
        )
        ss.setup()
        ss.PFlow.run()
        if not ss.PFlow.converged:
            raise CaseError.single(source, "power flow", "did not converge with the added load")
        ss.TDS.config.tf = float(duration_s)
        ss.TDS.config.tstep = SIM_STEP_S
        ss.TDS.config.no_tqdm = 1
        ss.TDS.init()
        zip_i = ss.ZIP.idx.v.index("ZIP_advisor")
        pp0 = ss.ZIP.pp0.v  # after init: the arrays are reallocated there
        on_pu = swing_w / (ss.config.mva * 1e6)

        def pert(t, system):
            pp0[zip_i] = on_pu if (t % period) < duty * period else 0.0

        ss.TDS.callpert = pert
        ss.TDS.run()
    t = np.asarray(ss.dae.ts.t, float)
    if t.size == 0 or t[-1] < 0.99 * duration_s:
        raise CaseError.single(
            source, "", f"the simulation stopped at {t[-1] if t.size else 0:g} s"
        )
    omega = np.asarray(ss.dae.ts.x)[:, ss.GENROU.omega.a]
    return t, omega
