r"""Nonlinear validation: ANDES time-domain simulation of a job's square wave at its bus.

For each period, the dynamic case is simulated with the job's grid-side square wave as a
constant-power load at its bus (a PQ device carrying it, and a ZIP device at 100 % constant
power whose ``pp0`` is set at every step through ``TDS.callpert``: ANDES turns ordinary PQ
loads into constant impedance in simulation), with the trapezoid method at a fixed 1/32 s step
(``../shared/notes/andes.md``). Over the steady window (after ``settle_s``) each output is
fitted by least squares with a constant, a ramp and the lines of the period:

- an area's centre-of-inertia frequency :math:`f_s \sum_i E_i \omega_i / \sum_i E_i` directly;
- a bus's frequency from its angle: the line n of :math:`\Delta f = \dot\theta / 2\pi` has the
  amplitude :math:`(n/T)\,|\theta_n|` (the ideal frequency, as in
  :mod:`advisor.network.response`; the ramp carries the steady offset the mean load leaves).

Each line's amplitude is set beside the network response's :math:`|H|\,a_n`, and, where the
output belongs to one of the case's two-area areas, beside the two-area formula's (eq. 5) for
the case's own modes: :func:`validation` tabulates all three per line and under the case's rule.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..case import Case, load_case
from ..coefficients import Study, line_coefficients_hz
from ..criterion import rule_deviation_per_gpu_hz
from ..errors import CaseError
from ..forcing import harmonic_amplitude_w, swing_power_w
from .lines import (
    case_network,
    check_buses,
    default_centres,
    network_eigen,
    network_modes,
    network_provenance,
    observed_outputs,
    site_loads_w,
)
from .model import (
    NetworkModel,
    _andes,
    _load_items,
    _machines,
    _quiet,
    _resolve,
    add_constant_power_loads,
    bus_key,
    load_network,
)
from .response import frequency_response

__all__ = [
    "LINE_COLUMNS",
    "MAX_LINE_HZ",
    "NEWTON_TOL",
    "SIM_STEP_S",
    "STRONG_LINE",
    "SUMMARY_COLUMNS",
    "VALIDATION_FILES",
    "Validation",
    "check_periods",
    "merged_validation",
    "simulate_lines",
    "validation",
    "validation_block",
    "write_validated_case",
]

#: Fixed integration step [s] (1/32 s converges; 1/30 s and 0.01 s can end on a zero-length step).
SIM_STEP_S = 1.0 / 32.0
#: Newton tolerance of each step [pu]: ANDES's default 1e-4 is the size of the frequency swings
#: compared here (6 mHz is 1e-4 pu); at 1e-8 a vanished harmonic's residue falls fourfold.
NEWTON_TOL = 1e-8
#: Highest line fitted [Hz]: the stepped load and the trapezoid rule shave a line by about
#: (pi f h)^2 / 2, 2 % at 2 Hz and 1/32 s; the electromechanical modes lie below.
MAX_LINE_HZ = 2.0
#: A line counts in the per-line comparison when it is at least this share of the strongest line
#: of its output and period (a vanishing harmonic has no meaningful ratio).
STRONG_LINE = 0.1

#: What ``advisor validate --out`` writes.
VALIDATION_FILES = ("summary.csv", "lines.csv", "curves.csv", "validation.json", "validation.png")

LINE_COLUMNS = [
    "job",
    "bus",
    "iteration_period_s",
    "output",
    "harmonic",
    "frequency_hz",
    "simulated_mhz",
    "network_mhz",
    "two_area_mhz",
    "ratio",
    "strong",
]
SUMMARY_COLUMNS = [
    "job",
    "bus",
    "iteration_period_s",
    "output",
    "simulated_mhz",
    "network_mhz",
    "two_area_mhz",
    "ratio",
    "two_area_ratio",
]


def simulate_lines(
    network_case: str,
    bus,
    periods_s: Sequence[float],
    duty: float,
    swing_w: float,
    harmonics: int = 5,
    duration_s: float = 60.0,
    settle_s: float = 30.0,
    observe_buses: Sequence = (),
    centres: Mapping[str, Sequence[int]] | None = None,
    dyr: str | None = None,
    model: NetworkModel | None = None,
    loads_w: Mapping | None = None,
) -> pd.DataFrame:
    """Line amplitudes of bus and centre-of-inertia frequencies, simulated and linear.

    Parameters
    ----------
    network_case : str
        ANDES case file or name.
    bus
        The load's bus.
    periods_s : sequence of float
        Iteration periods to simulate [s].
    duty, swing_w : float
        The square wave's duty [-] and grid-side swing [W]. The wave swings about the bus's
        mean load in ``loads_w`` (its floor and mean are part of the operating point).
    harmonics : int
        Lines fitted and compared (those above :data:`MAX_LINE_HZ` are left out).
    duration_s, settle_s : float
        Simulated time, and the start of the steady window [s]; the window holds at least two
        whole periods.
    observe_buses : sequence
        Buses whose frequency to compare.
    centres : mapping, optional
        Output name -> machine indices (of the model) whose centre of inertia to compare (one
        machine: its speed); default the coherent groups of the inter-area modes
        (:func:`advisor.network.lines.default_centres`).
    dyr : str, optional
        PSS/E dyr file beside a raw case.
    model : NetworkModel, optional
        The linearised case at the operating point of ``loads_w``, when loaded before.
    loads_w : mapping, optional
        The operating point: bus -> mean load [W] added as a constant-power load, in the
        simulation and in the linearisation alike (every site's mean draw, for a case:
        :func:`advisor.network.lines.site_loads_w`). Default none: the case as shipped, the
        wave then swinging about zero.

    Returns
    -------
    pandas.DataFrame
        ``iteration_period_s, output, harmonic, frequency_hz, simulated_mhz, network_mhz,
        ratio``.
    """
    andes = _andes()
    source, path = _resolve(network_case, andes)
    model = model or load_network(network_case, dyr, loads_w)
    centres = default_centres(model)[0] if centres is None else dict(centres)
    observe_buses = list(observe_buses)
    rows = []
    check_periods([float(p) for p in periods_s], duration_s, settle_s)
    for period in map(float, periods_s):
        n = np.arange(1, harmonics + 1)
        n = n[n / period <= MAX_LINE_HZ]  # the fundamental is, by check_periods
        t, omega, theta = _simulate(
            andes, source, path, dyr, bus, period, duty, swing_w, duration_s, observe_buses,
            _load_items(loads_w),
        )  # fmt: skip
        keep = t >= duration_s - period * math.floor((duration_s - settle_s) / period) - 1e-9
        tt = t[keep]
        arg = 2 * math.pi * np.outer(tt, n) / period
        design = np.hstack(
            [np.ones((tt.size, 1)), (tt - tt.mean())[:, None], np.cos(arg), np.sin(arg)]
        )
        if tt.size < 2 * design.shape[1]:
            raise CaseError.single(source, "", "the steady window holds too few samples", settle_s)
        amp = harmonic_amplitude_w(n, duty, swing_w)
        lin_bus, lin_area = frequency_response(model, bus, n / period, observe_buses, centres)
        series, linear, scale = [], [], []
        for q in range(len(observe_buses)):
            series.append(theta[:, q])
            linear.append(np.abs(lin_bus[:, q]) * amp)
            scale.append(n / period)  # |Δf_n| = (n/T) |θ_n|
        fs = model.nominal_frequency_hz
        for q, machines in enumerate(centres.values()):
            idx = np.asarray(machines, dtype=int)
            e = model.machine_energy_j[idx]
            series.append((omega[:, idx] @ e) / e.sum() * fs)
            linear.append(np.abs(lin_area[:, q]) * amp)
            scale.append(np.ones(n.size))
        coef = np.linalg.lstsq(design, np.stack(series, axis=1)[keep], rcond=None)[0]
        k = n.size
        sim = np.hypot(coef[2 : 2 + k], coef[2 + k :]).T * np.asarray(scale)  # (Q, N)
        names = [f"bus {b}" for b in observe_buses] + list(centres)
        for q, name in enumerate(names):
            for i, h in enumerate(n):
                net = linear[q][i]
                rows.append(
                    {
                        "iteration_period_s": period,
                        "output": name,
                        "harmonic": int(h),
                        "frequency_hz": h / period,
                        "simulated_mhz": sim[q, i] * 1e3,
                        "network_mhz": net * 1e3,
                        "ratio": sim[q, i] / net if net > 0 else math.nan,
                    }
                )
    return pd.DataFrame(rows)


def _simulate(
    andes, source, path, dyr, bus, period, duty, swing_w, duration_s, observe_buses, loads
):
    """Times [s], rotor speeds [pu] of every machine (the model's order) and the observed buses'
    angles [rad] under the square wave, about the operating point of ``loads`` [(bus, W)]."""
    kwargs = {"setup": False, "no_output": True, "default_config": True}
    if dyr is not None:
        kwargs["addfile"] = str(dyr)
    with _quiet():
        ss = andes.load(str(path), **kwargs)
        driven = bus_key(ss, bus, source)
        zips = add_constant_power_loads(ss, loads, source)
        mine = [z for z, b in zips if b == driven]
        if not mine:  # no mean load at the bus: a load of zero mean carries the wave
            mine = [z for z, _ in add_constant_power_loads(ss, [(bus, 0.0)], source, len(zips))]
        ss.setup()
        ss.PFlow.run()
        if not ss.PFlow.converged:
            raise CaseError.single(source, "power flow", "did not converge with the added load")
        ss.TDS.config.tf = float(duration_s)
        ss.TDS.config.tstep = SIM_STEP_S
        ss.TDS.config.no_tqdm = 1
        ss.TDS.config.tol = NEWTON_TOL
        ss.TDS.init()
        zip_i = ss.ZIP.idx.v.index(mine[0])
        pp0 = ss.ZIP.pp0.v  # after init: the arrays are reallocated there
        base_pu = float(pp0[zip_i])  # the bus's mean load, as the power flow took it
        on_pu = swing_w / (ss.config.mva * 1e6)
        on_share = _on_share(period, duty)

        def pert(t, system):
            # the value set at t acts at the step's end t + h: the wave's mean over the step
            # around it, so that its edges fall between steps as they do in time (a sampled
            # wave would move them to the steps and change the duty); about the bus's mean
            # load, which is part of the operating point
            pp0[zip_i] = base_pu + on_pu * (
                on_share(t + 0.5 * SIM_STEP_S, t + 1.5 * SIM_STEP_S) - duty
            )

        ss.TDS.callpert = pert
        ss.TDS.run()
    t = np.asarray(ss.dae.ts.t, float)
    if t.size == 0 or t[-1] < 0.99 * duration_s:
        raise CaseError.single(
            source, "", f"the simulation stopped at {t[-1] if t.size else 0:g} s"
        )
    omega = np.asarray(ss.dae.ts.x)[:, _machines(ss)[3]]
    angle_at = [ss.Bus.a.a[ss.Bus.idx.v.index(_bus_key(ss, b))] for b in observe_buses]
    theta = np.asarray(ss.dae.ts.y)[:, np.asarray(angle_at, dtype=int)]
    return t, omega, theta.reshape(t.size, len(observe_buses))


def _on_share(period: float, duty: float):
    """The share of ``[a, b]`` a square wave (on over the first ``duty`` of each period from 0)
    spends on, exactly: from its running integral."""
    on = duty * period

    def integral(x: float) -> float:
        k = math.floor(x / period)
        return k * on + min(x - k * period, on)

    return lambda a, b: (integral(b) - integral(a)) / (b - a)


def _bus_key(ss, bus):
    """The ANDES idx of a bus given as in the case (number or name)."""
    if bus in ss.Bus.idx.v:
        return bus
    names = list(ss.Bus.name.v)
    if str(bus) in names:
        return ss.Bus.idx.v[names.index(str(bus))]
    raise CaseError.single("observe_buses", "", "no such bus in the model", bus)


@dataclass(frozen=True)
class Validation:
    """The comparison of :func:`validation`.

    Attributes
    ----------
    lines : pandas.DataFrame
        One row per job, period, output and line (:data:`LINE_COLUMNS`): simulated, network
        response and two-area amplitudes [mHz], ``ratio`` simulated / network, ``strong`` where
        the line counts in the per-line comparison (:data:`STRONG_LINE`).
    summary : pandas.DataFrame
        One row per job, period and output (:data:`SUMMARY_COLUMNS`): the deviation under the
        case's rule from the simulated lines, the network response's and the two-area formula's
        over the same lines [mHz]; ``ratio`` simulated / network, ``two_area_ratio`` two-area /
        simulated.
    swing_w : dict
        Each job's grid-side swing [W].
    outputs : dict
        Output -> the two-area area it is compared with (None: no two-area figure).
    curves : pandas.DataFrame
        The two linear screens on a fine grid of periods over the range simulated, for plots:
        ``job, iteration_period_s, output, network_mhz, two_area_mhz`` (the same lines and rule
        as ``summary``).
    case_name : str
        The case's name.
    provenance : dict
        The model, the operating point simulated and linearised about, and the outputs'
        machines (:func:`advisor.network.lines.network_provenance`).
    """

    lines: pd.DataFrame
    summary: pd.DataFrame
    swing_w: dict
    outputs: dict
    curves: pd.DataFrame
    case_name: str = ""
    provenance: dict = field(default_factory=dict)


def two_area_outputs(case: Case, model: NetworkModel, outputs=None) -> dict[str, str | None]:
    """Each output of the network screen (:func:`advisor.network.lines.observed_outputs`) ->
    the case's two-area area it is compared with (None: no two-area figure).

    The case's areas are identified with machines of the model when they are the areas
    ``advisor modes --write-case`` writes for the model's inter-area modes
    (:func:`advisor.network.casefile.area_members`): a centre ``area X`` then has the two-area
    figure of area X when it holds the same machines, and a bus that of the area it swings
    with (:func:`advisor.network.casefile.bus_areas`). Otherwise only the site buses have a
    two-area figure (their site's area).
    """
    from .casefile import area_members, bus_areas

    outputs = outputs or observed_outputs(case, model)
    inter = [m for m in network_modes(model) if m.kind == "inter-area"]
    members = area_members(model, inter) if inter else {}
    matched = bool(members) and set(members) <= set(case.areas)
    where = bus_areas(model, inter) if matched else {}
    by_bus = {}
    for site in case.sites.values():
        if site.bus is not None:
            by_bus[model.bus_ids[model.bus_position(site.bus)]] = site.area
    out: dict[str, str | None] = {}
    for b in outputs.buses:
        key = model.bus_ids[model.bus_position(b)]
        out[f"bus {b}"] = where.get(key, by_bus.get(key))
    for name, idx in outputs.centres.items():
        area = name.removeprefix("area ") if name.startswith("area ") else None
        same = (
            matched
            and area in members
            and set(np.asarray(members[area]).tolist()) == set(np.asarray(idx).tolist())
        )
        out[name] = area if same else None
    return out


def validation(
    case: str | Path | Case,
    jobs: Sequence[str],
    periods_s: Sequence[float],
    harmonics: int | None = None,
    duration_s: float = 60.0,
    settle_s: float = 30.0,
    workers: int = 1,
    model: NetworkModel | None = None,
) -> Validation:
    """Simulate jobs' square waves at their buses and compare with both screens.

    Every job is simulated alone at each period (its requested duty and size), swinging about
    the case's operating point (every site's mean draw added at its bus as a constant-power
    load, :func:`advisor.network.lines.site_loads_w`), which is also the point the network
    response is linearised about. Each output of the network screen (the observed buses and
    centres, :func:`advisor.network.lines.observed_outputs`), with the two-area figure of
    :func:`two_area_outputs`, is compared line by line and under the case's rule over the lines
    fitted (up to ``harmonics``, default the case's, and :data:`MAX_LINE_HZ`).

    Parameters
    ----------
    case : str, pathlib.Path or Case
        A case with a network grid (``grid: {model: network, ...}``).
    jobs : sequence of str
        Names of the jobs to simulate.
    periods_s : sequence of float
        Iteration periods [s].
    harmonics : int, optional
        Lines compared; default the case's ``harmonics``.
    duration_s, settle_s : float
        Simulated time per period and the start of its steady window [s].
    workers : int
        Simulations run at once (processes); each takes one core.
    model : NetworkModel, optional
        The case's network at its operating point (:func:`advisor.network.lines.case_network`),
        when loaded before.

    Raises
    ------
    CaseError
        No network grid, an unknown job, a window too short for a period, a failed simulation.
    """
    case = load_case(case)
    if case.grid is None:
        raise CaseError.single(case.source, "grid", "the case has no network grid model")
    names = [j.name for j in case.jobs]
    for name in jobs:
        if name not in names:
            raise CaseError.single(
                case.source, "jobs", f"no job of that name ({', '.join(names)})", name
            )
    if settle_s >= duration_s:
        raise CaseError.single("settle_s", "", f"must be below duration_s {duration_s:g}", settle_s)
    check_periods(periods_s, duration_s, settle_s)
    model = model or case_network(case)
    check_buses(case, model)
    observed = observed_outputs(case, model)
    outputs = two_area_outputs(case, model, observed)
    centres = observed.centres
    loads = site_loads_w(case)
    harmonics = int(harmonics or case.harmonics)
    swing, tasks = {}, []
    for name in jobs:
        spec = case.jobs[names.index(name)]
        site = case.sites[spec.site]
        gpu = case.gpu(spec.gpu_model)
        swing[name] = float(swing_power_w(spec.gpus, gpu.tdp_w, gpu.idle_w, site.efficiency))
        for period in periods_s:
            tasks.append((name, site.bus, float(period), spec.requested_duty, swing[name]))
    common = {
        "harmonics": harmonics,
        "duration_s": duration_s,
        "settle_s": settle_s,
        "observe_buses": list(observed.buses),
        "centres": centres,
        "dyr": case.grid.dyr,
        "loads_w": loads,
    }
    if workers > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [
                pool.submit(simulate_lines, case.grid.case, b, [p], d, w, model=model, **common)
                for _, b, p, d, w in tasks
            ]
            frames = [f.result() for f in futures]
    else:
        frames = [
            simulate_lines(case.grid.case, b, [p], d, w, model=model, **common)
            for _, b, p, d, w in tasks
        ]
    for (name, b, *_), df in zip(tasks, frames, strict=True):
        df.insert(0, "bus", b)
        df.insert(0, "job", name)
    lines = pd.concat(frames, ignore_index=True)
    lines["two_area_mhz"] = _two_area_mhz(case, lines, outputs)
    top = lines.groupby(["job", "iteration_period_s", "output"])["network_mhz"].transform("max")
    lines["strong"] = lines["network_mhz"] >= STRONG_LINE * top
    summary = _summary(lines, case.rule)
    curves = _curves(case, model, jobs, periods_s, harmonics, observed, outputs)
    return Validation(
        lines[LINE_COLUMNS],
        summary[SUMMARY_COLUMNS],
        swing,
        outputs,
        curves,
        case.name,
        network_provenance(case, model, observed),
    )


def validation_block(result: Validation, source: str | None = None) -> dict:
    r"""The ``validation:`` block of a case from a study (``advisor validate --write-case``).

    Per output of the network screen, the study's worst model error: over every job and
    period simulated, :math:`|D_\mathrm{sim} - D_\mathrm{net}| / D_\mathrm{sim}`, the
    deviation under the case's rule from the simulated lines against the network response's
    (``summary``), as a share of the simulated response; and the amplitude it was measured at,
    the grid-side swing of that job's square wave (its full step, compute to communication)
    [MW]. :mod:`advisor.margin` makes each error the least planning margin there, as a share
    of the limit. Rows without a simulated response (0 mHz) carry no error.

    Raises
    ------
    CaseError
        When the study has no output with a response, or the model is off by the whole
        response somewhere (no margin below the limit could cover it).
    """
    rows = []
    summary = result.summary
    for output, g in summary.groupby("output", sort=False):
        sim = g["simulated_mhz"].to_numpy(float)
        net = g["network_mhz"].to_numpy(float)
        ok = np.flatnonzero(sim > 0)
        if ok.size == 0:
            continue
        error = np.abs(sim[ok] - net[ok]) / sim[ok]
        worst = ok[int(np.argmax(error))]
        share = float(error.max())
        if not share < 1.0:
            raise CaseError.single(
                "--write-case", "", f"the model is off by {100 * share:.0f} % at {output}", share
            )
        rows.append(
            {
                "output": str(output),
                "error_share": share,
                "amplitude_mw": float(result.swing_w[g["job"].iloc[worst]]) / 1e6,
            }
        )
    if not rows:
        raise CaseError.single("--write-case", "", "no output of the study has a response")
    block: dict = {"outputs": rows}
    if source:
        block["source"] = source
    return block


def merged_validation(old: object, block: dict) -> dict:
    """The ``validation:`` block to write in place of ``old`` (what the case holds, if anything).

    A study at another amplitude is kept beside the new one (the error grows with the swing:
    :func:`advisor.margin.validated_error_share` reads the entries of every amplitude); an entry
    of ``old`` for the same output, mode and amplitude as one of ``block`` is replaced by it.
    Both sources are kept, joined by ``"; "``. Without an ``old`` block of entries, ``block``.
    """
    if not (isinstance(old, dict) and isinstance(old.get("outputs"), list)):
        return block
    new = {(e["output"], e.get("mode"), e["amplitude_mw"]) for e in block["outputs"]}
    kept = [
        e
        for e in old["outputs"]
        if not isinstance(e, dict)
        or (e.get("output"), e.get("mode"), e.get("amplitude_mw")) not in new
    ]
    sources = [x for x in (old.get("source"), block.get("source")) if x]
    return {
        "outputs": kept + block["outputs"],
        **({"source": "; ".join(sources)} if sources else {}),
    }


def write_validated_case(case: str | Path, path: str | Path, block: dict) -> Path:
    """Write the case's own data with its ``validation:`` block merged with ``block``
    (:func:`merged_validation`) to ``path`` as YAML, whole or not at all
    (``advisor validate --write-case``).

    Raises
    ------
    CaseError
        When the case cannot be read, or the case written would not load (checked before it is
        written), naming ``path``.
    """
    import yaml

    from ..case import case_from_dict, read_case_data
    from ..files import write_text_atomic

    data, _ = read_case_data(case)
    old = data.get("validation") if isinstance(data, dict) else None
    data = {**data, "validation": merged_validation(old, block)}
    case_from_dict(data, str(path))  # what is written loads
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    return write_text_atomic(path, text)


def check_periods(
    periods_s: Sequence[float],
    duration_s: float,
    settle_s: float,
    field: str = "periods_s",
    shown: Sequence | None = None,
) -> None:
    """Every period can be simulated and fitted: positive, two whole periods in the steady
    window, the fundamental at or below :data:`MAX_LINE_HZ`.

    Raises
    ------
    CaseError
        Naming ``field`` and the period (as ``shown``, e.g. the text given on the command line).
    """
    for period, text in zip(periods_s, shown or periods_s, strict=True):
        if not (math.isfinite(period) and period > 0):
            raise CaseError.single(field, "", "must be a positive period in s", text)
        if settle_s + 2 * period > duration_s:
            raise CaseError.single(
                field, "", f"the steady window from {settle_s:g} s to {duration_s:g} s holds "
                "under two periods: simulate longer", text
            )  # fmt: skip
        if 1.0 / period > MAX_LINE_HZ:
            raise CaseError.single(
                field, "", f"the fundamental is above {MAX_LINE_HZ:g} Hz, the highest line "
                "fitted", text
            )  # fmt: skip


def _curves(case, model, jobs, periods_s, harmonics, observed, outputs, points: int = 400):
    """Both linear screens over a fine grid of periods (see :class:`Validation`)."""
    from .response import modal_response

    lo, hi = float(min(periods_s)), float(max(periods_s))
    periods = np.geomspace(lo, hi, points) if hi > lo else np.array([lo])
    n = np.arange(1, harmonics + 1)
    f = n[None, :] / periods[:, None]  # (P, N)
    fitted = f <= MAX_LINE_HZ
    study = Study.from_case(case)
    grid, fl = study.grid, study.fleet
    index = {a: i for i, a in enumerate(grid.area_names)}
    observe = list(observed.buses)
    eig = network_eigen(model)
    frames = []
    for name in jobs:
        j = list(fl.names).index(name)
        bus = case.sites[case.jobs[j].site].bus
        resp = modal_response(model, bus, observe, observed.centres, eig=eig)
        resp = dataclasses.replace(resp, outputs=observed.names)
        amp = harmonic_amplitude_w(n, fl.duty[j], fl.swing_w[j] * fl.n_gpu[j])
        net = np.abs(resp(f)) * amp[None, :, None] * fitted[..., None]  # (P, N, Q)
        net = rule_deviation_per_gpu_hz(np.moveaxis(net, 1, -1), case.rule)  # (P, Q)
        for q, out in enumerate(resp.outputs):
            two = np.full(periods.size, np.nan)
            if outputs.get(out) is not None:
                _, c = line_coefficients_hz(
                    grid,
                    n,
                    np.arange(len(grid.mode_names))[:, None],
                    fl.area_index[j],
                    index[outputs[out]],
                    periods[None, :],
                    fl.duty[j],
                    fl.swing_w[j],
                )  # (K, P, N)
                c = c * fitted[None] * fl.n_gpu[j]
                two = rule_deviation_per_gpu_hz(c, case.rule).max(axis=0)
            frames.append(
                pd.DataFrame(
                    {
                        "job": name,
                        "iteration_period_s": periods,
                        "output": out,
                        "network_mhz": net[:, q] * 1e3,
                        "two_area_mhz": two * 1e3,
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def _two_area_mhz(case: Case, lines: pd.DataFrame, outputs: dict) -> NDArray:
    """Each line's deviation in the two-area screen [mHz]: the worst of the case's modes at the
    output's area (NaN where the output has no two-area area)."""
    study = Study.from_case(case)
    grid, fl = study.grid, study.fleet
    index = {a: i for i, a in enumerate(grid.area_names)}
    names = list(fl.names)
    out = np.full(len(lines), np.nan)
    obs_area = lines["output"].map(outputs)
    ok = obs_area.notna().to_numpy()
    if not ok.any():
        return out
    sel = lines[ok]
    j = np.array([names.index(x) for x in sel["job"]])
    o = np.array([index[a] for a in obs_area[ok]])
    n = sel["harmonic"].to_numpy()
    _, c = line_coefficients_hz(
        grid,
        np.arange(1, n.max() + 1),
        np.arange(len(grid.mode_names))[:, None],
        fl.area_index[j][None, :],
        o[None, :],
        sel["iteration_period_s"].to_numpy(),
        fl.duty[j],
        fl.swing_w[j],
    )  # (K, L, n_max) per GPU
    line = c[:, np.arange(n.size), n - 1]  # each row's own line, (K, L)
    out[ok] = line.max(axis=0) * fl.n_gpu[j] * 1e3
    return out


def _summary(lines: pd.DataFrame, rule: str) -> pd.DataFrame:
    """The case's rule over each job, period and output's lines."""
    rows = []
    for (job, bus, period, output), g in lines.groupby(
        ["job", "bus", "iteration_period_s", "output"], sort=False
    ):
        sim = float(rule_deviation_per_gpu_hz(g["simulated_mhz"].to_numpy(), rule))
        net = float(rule_deviation_per_gpu_hz(g["network_mhz"].to_numpy(), rule))
        two = g["two_area_mhz"].to_numpy()
        two_v = float(rule_deviation_per_gpu_hz(two, rule)) if np.isfinite(two).all() else math.nan
        rows.append(
            {
                "job": job,
                "bus": bus,
                "iteration_period_s": period,
                "output": output,
                "simulated_mhz": sim,
                "network_mhz": net,
                "two_area_mhz": two_v,
                "ratio": sim / net if net > 0 else math.nan,
                "two_area_ratio": two_v / sim if sim > 0 else math.nan,
            }
        )
    return pd.DataFrame(rows)
