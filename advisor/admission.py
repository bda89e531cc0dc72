"""Admission of one job beside a running fleet: admit it, admit it changed, or defer it.

The question a scheduler asks at the moment of dispatch: the fleet that runs *now* is fixed (each
job at the site, schedule and size it was admitted with); a new job arrives with what its owner
can change (its knob, its candidate sites, its ``min_gpus``). :func:`decide` answers

- ``admit``: the fleet with the job as requested is within every row's planning limit (every
  mode and observed area, the limit less the planning margin, :mod:`advisor.margin`) and every
  site within its capacities;
- ``admit_changed``: it is not, but a choice within the owner's knob and candidate sites, at a
  size between ``min_gpus`` and the request, is; the one of most throughput (priority × θ × GPUs)
  is taken, ties to the requested site, then the requested schedule, then the nearest period;
- ``defer``: no such choice fits; the answer names the binding row and its margin, the largest
  change that would fit (a smaller size, or another schedule below ``min_gpus``), and the periods
  at which the job as requested would fit beside the fleet (its safe windows).

The check is the screen's own: the fleet deviation of :func:`advisor.criterion.fleet_deviation_hz`
under the case's rule against each row's planning limit (:func:`advisor.screen.screen` gives
the same verdict on the same fleet; the tests compare them). The largest size of each choice is
exact: the fleet deviation is the largest of rows linear in the new job's size (under
``envelope`` the sums per mode and area, under ``line`` each anchor line's sum,
:func:`advisor.criterion.line_terms`), so the size is the least over rows of the row's budget
over the job's per-GPU share of it, floored; the result is re-checked by the screen's sum and
lowered GPU by GPU should rounding leave it a hair over the limit, so no admitted plan is over.

Each job's per-GPU lines depend only on its site, GPU model, period, duty and power smoothing,
so they are computed once per case and kept (:func:`job_lines`), and a decision beside a fleet
of a hundred jobs costs a few array sums.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .case import Case, Job, case_from_dict
from .coefficients import Study
from .criterion import fleet_deviation_hz, line_terms
from .errors import CaseError, Problem
from .jsonable import jsonable
from .margin import study_margins
from .optimizer.options import PADDING_GRID_POINTS, fleet_options

__all__ = [
    "OUTCOMES",
    "Decision",
    "case_hash",
    "decide",
    "fixed_job",
    "fleet_margins",
    "job_lines",
    "validate_request",
    "with_scenario",
]

#: The three answers of :func:`decide`.
OUTCOMES = ("admit", "admit_changed", "defer")


# ---- the case, once ---------------------------------------------------------------------------
@dataclass
class _Grid:
    """What every decision on one case needs: its study maker and its rows' limits."""

    case: Case
    hash: str
    modes: list[str]
    outputs: list[str]
    limit_hz: float
    row_limit_hz: NDArray  # (K, O): the limit less each row's planning margin
    kept_hz: NDArray  # (K, O)
    study_of: Any
    modal: Any  # the study's grid (a ModalGrid, or the network's lines)
    lines: dict[tuple, tuple[NDArray, NDArray]] = field(default_factory=dict)


_GRIDS: OrderedDict[int, _Grid] = OrderedDict()
_GRIDS_KEPT = 16


def case_hash(case: Case) -> str:
    """SHA-256 (hex) of the case's canonical JSON: what an audit record names the case by."""
    return _grid(case).hash


def _hash_of(case: Case) -> str:
    return hashlib.sha256(case.model_dump_json(exclude_none=False).encode()).hexdigest()


def _grid(case: Case) -> _Grid:
    """The case's grid record, built on first use and kept (a few cases, by identity)."""
    key = id(case)
    got = _GRIDS.get(key)
    if got is not None and got.case is case:
        _GRIDS.move_to_end(key)
        return got
    if case.grid is not None:
        from .network.lines import case_network, network_study

        model = case_network(case)

        def study_of(c: Case) -> Study:
            return network_study(c, model)
    else:
        study_of = Study.from_case
    probe = study_of(case.model_copy(update={"jobs": [case.jobs[0]]}) if case.jobs else case)
    margins = study_margins(case, probe)
    got = _Grid(
        case=case,
        hash=_hash_of(case),
        modes=list(probe.grid.mode_names),
        outputs=[probe.grid.area_names[a] for a in probe.observed],
        limit_hz=float(margins.limit_hz),
        row_limit_hz=np.asarray(margins.planning_limit_hz, float),
        kept_hz=np.asarray(margins.kept_hz, float),
        study_of=study_of,
        modal=probe.grid,
    )
    _GRIDS[key] = got
    while len(_GRIDS) > _GRIDS_KEPT:
        _GRIDS.popitem(last=False)
    return got


#: Each job's line key, by the job object (:func:`_line_key`): the job is kept in its entry, so
#: its ``id`` cannot be reused by another object while the entry lives.
_LINE_KEYS: OrderedDict[int, tuple[Job, tuple]] = OrderedDict()
_LINE_KEYS_KEPT = 4096


def _line_key(job: Job) -> tuple:
    """What a job's lines depend on: its site, GPU model, requested period and duty, and power
    smoothing (not its size, name or knob).

    Kept by the job object. That is exact, not a cache that can go stale: a :class:`Job` is
    frozen (pydantic ``frozen=True``, as its schedule and smoothing are), so none of the fields
    the key reads can be assigned after validation; a changed job (``model_copy(update=...)``)
    is a new object with its own entry. The key's inputs are all scalars (no list a caller
    could change in place).
    """
    got = _LINE_KEYS.get(id(job))
    if got is not None and got[0] is job:
        _LINE_KEYS.move_to_end(id(job))  # the running fleet's jobs stay, the trials age out
        return got[1]
    smoothing = None if job.power_smoothing is None else job.power_smoothing.model_dump_json()
    key = (job.site, job.gpu_model, job.requested_period_s, job.requested_duty, smoothing)
    _LINE_KEYS[id(job)] = (job, key)
    if len(_LINE_KEYS) > _LINE_KEYS_KEPT:
        _LINE_KEYS.popitem(last=False)
    return key


def job_lines(case: Case, jobs: Sequence[Job]) -> tuple[NDArray, NDArray]:
    """Each job's line frequencies and per-GPU line deviations on ``case``'s grid.

    Returns
    -------
    f_hz : numpy.ndarray
        Shape (J, N) [Hz].
    c_hz : numpy.ndarray
        Shape (K, O, J, N) [Hz per GPU]: :func:`advisor.coefficients.line_coefficients_hz` of
        each job at its requested schedule (a job's lines do not depend on its size or on the
        other jobs, so they are kept per site, GPU model, schedule and smoothing).
    """
    g = _grid(case)
    keys = [_line_key(j) for j in jobs]
    missing = {k: j for k, j in zip(keys, jobs, strict=True) if k not in g.lines}
    if missing:
        todo = list(missing.values())
        study = g.study_of(case.model_copy(update={"jobs": todo}))
        f, c = study.coefficients()  # (K, O, M, N)
        for i, k in enumerate(missing):
            g.lines[k] = (np.array(f[0, 0, i]), np.array(c[:, :, i]))
    k_, o_ = g.row_limit_hz.shape
    if not jobs:
        n = case.harmonics
        return np.zeros((0, n)), np.zeros((k_, o_, 0, n))
    # each distinct key's lines once, then gathered (a fleet holds few distinct schedules)
    index: dict[tuple, int] = {}
    where = np.array([index.setdefault(k, len(index)) for k in keys])
    distinct = list(index)
    f = np.stack([g.lines[k][0] for k in distinct])[where]
    c = np.stack([g.lines[k][1] for k in distinct], axis=2)[:, :, where]
    return f, c


def _coincidence(case: Case, f_hz: NDArray) -> NDArray:
    """Each line's coincidence width on each mode, shape (K, J, N) [Hz] (the screen's)."""
    g = _grid(case)
    return np.broadcast_to(g.modal.coincidence_hz(f_hz), (len(g.modes), *f_hz.shape))


# ---- requests ---------------------------------------------------------------------------------
def fixed_job(
    job: Job,
    site: str | None = None,
    iteration_period_s: float | None = None,
    duty: float | None = None,
    gpus: int | None = None,
) -> Job:
    """The job pinned at one site, schedule and size: no knob, one site, ``min_gpus = gpus``.

    Defaults are the request's own (its requested site, period, duty and size).
    """
    n = job.gpus if gpus is None else int(gpus)
    return job.model_copy(
        update={
            "site": job.site if site is None else site,
            "sites": None,
            "schedule": None,
            "iteration_period_s": float(
                job.requested_period_s if iteration_period_s is None else iteration_period_s
            ),
            "duty": float(job.requested_duty if duty is None else duty),
            "gpus": n,
            "min_gpus": n,
        }
    )


def validate_request(case: Case, data: Any, source: str = "request", field: str = "job") -> Job:
    """A job request checked by the case file's own schema and references.

    Raises
    ------
    CaseError
        Naming ``source`` and the field path under ``field`` (``job.duty``), as a case file's
        job would be named under ``jobs[0]``.
    """
    dump = case.model_dump(mode="json", exclude_none=True)
    dump["jobs"] = [data]
    try:
        checked = case_from_dict(dump, source)
    except CaseError as err:
        problems = [replace(p, field=_renamed(p.field, field)) for p in err.problems]
        raise CaseError(source, problems) from None
    return checked.jobs[0]


def _renamed(path: str, field: str) -> str:
    if path.startswith("jobs[0]"):
        return field + path[len("jobs[0]") :]
    return path


def with_scenario(case: Case, values: dict[str, float], source: str = "scenario") -> Case:
    """``case`` at an operating point: the sweep's scenario columns replaced.

    Parameters
    ----------
    values : dict
        ``"<mode>.frequency_hz"`` [Hz], ``"<mode>.damping_ratio"`` [-] and
        ``"<area>.kinetic_energy_gws"`` [GW s], any subset (:mod:`advisor.scenarios`' columns).

    Raises
    ------
    CaseError
        Naming the column and its value for an unknown mode or area, an unknown quantity or a
        value out of range.
    """
    modes = {m.name: {} for m in case.modes}
    areas = {a: {} for a in case.areas}
    problems = []
    for column, value in values.items():
        name, _, what = str(column).rpartition(".")
        try:
            v = float(value)
        except (TypeError, ValueError):
            problems.append(Problem(f"values.{column}", "must be a number", value))
            continue
        if not math.isfinite(v) or v <= 0:
            problems.append(Problem(f"values.{column}", "must be a positive number", value))
        elif what in ("frequency_hz", "damping_ratio") and name in modes:
            if what == "damping_ratio" and v >= 1:
                problems.append(Problem(f"values.{column}", "must be below 1", value))
            modes[name][what] = v
        elif what == "kinetic_energy_gws" and name in areas:
            areas[name][what] = v
        else:
            problems.append(
                Problem(
                    f"values.{column}",
                    "not a scenario column: <mode>.frequency_hz, <mode>.damping_ratio or "
                    "<area>.kinetic_energy_gws of the case's modes and areas",
                )
            )
    if problems:
        raise CaseError(source, problems)
    if not any(modes.values()) and not any(areas.values()):
        return case
    new_modes = [m.model_copy(update=modes[m.name]) if modes[m.name] else m for m in case.modes]
    new_areas = {a: s.model_copy(update=areas[a]) if areas[a] else s for a, s in case.areas.items()}
    out = case.model_copy(update={"modes": new_modes, "areas": new_areas})
    out._source = case.source
    return out


# ---- the fleet's rows -------------------------------------------------------------------------
def _deviation_hz(case: Case, jobs: Sequence[Job]) -> NDArray:
    """The fleet deviation of ``jobs`` per mode and observed area, shape (K, O) [Hz]."""
    g = _grid(case)
    if not jobs:
        return np.zeros_like(g.row_limit_hz)
    f, c = job_lines(case, jobs)
    n = np.array([j.gpus for j in jobs], float)
    if case.rule == "line":  # the same rows by the coinciding pairs only (criterion.line_terms)
        amp = c * n[:, None]
        terms = line_terms(f, amp, coincidence_hz=_coincidence(case, f))
        return np.stack([t.sums().max(axis=1) for t in terms])
    return fleet_deviation_hz(f, c, n, case.rule)  # envelope: every line adds, no windows


def fleet_margins(case: Case, running: Sequence[Job]) -> list[dict[str, Any]]:
    """The running fleet's rows: per mode and observed area, the deviation, the limit, the
    margin kept below it, the margin left (planning limit less deviation) and the verdict,
    as the screen's fleet table (:data:`advisor.screen.FLEET_COLUMNS`) [mHz]."""
    return _rows(case, _deviation_hz(case, running))


def _rows(case: Case, deviation_hz: NDArray) -> list[dict[str, Any]]:
    g = _grid(case)
    out = []
    for k, mode in enumerate(g.modes):
        for o, area in enumerate(g.outputs):
            dev, lim = float(deviation_hz[k, o]), float(g.row_limit_hz[k, o])
            out.append(
                {
                    "mode": mode,
                    "area": area,
                    "deviation_mhz": dev * 1e3,
                    "limit_mhz": float(case.max_deviation_mhz),
                    "margin_kept_mhz": float(g.kept_hz[k, o]) * 1e3,
                    "margin_mhz": (lim - dev) * 1e3,
                    "verdict": "safe" if dev <= lim else "unsafe",
                }
            )
    return out


def _binding(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    if not rows:
        return None
    r = min(rows, key=lambda r: r["margin_mhz"])
    return {"mode": r["mode"], "area": r["area"], "margin_mhz": r["margin_mhz"]}


def _room_gpus(case: Case, running: Sequence[Job], cand: Sequence[Job]) -> NDArray:
    """Per candidate (at one GPU), the largest size the rows leave it, floored [GPUs]; -1 where
    the running fleet alone is over a row the candidate cannot help."""
    g = _grid(case)
    lim = g.row_limit_hz.reshape(-1)
    f_run, c_run = job_lines(case, running)
    f_c, c_c = job_lines(case, cand)
    n_run = np.array([j.gpus for j in running], float)
    out = np.empty(len(cand))
    if case.rule == "envelope":
        base = (c_run.sum(axis=-1) * n_run).sum(axis=-1).reshape(-1)  # (R,)
        share = c_c.sum(axis=-1).reshape(len(lim), len(cand))  # (R, C) per GPU
        budget = lim - base
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(share > 0, budget[:, None] / share, np.inf)
        over = (budget < 0)[:, None] & (share <= 0)
        room = np.where(over, -1.0, room)
        out[:] = room.min(axis=0)
    else:  # line: every anchor's sum is linear in the new job's size (criterion.line_terms)
        new = len(running)
        amp_run = c_run * n_run[:, None]
        row_lim = g.row_limit_hz
        for i in range(len(cand)):
            f = np.vstack([f_run, f_c[i : i + 1]])
            amp = np.concatenate([amp_run, c_c[:, :, i : i + 1]], axis=2)  # the new at 1 GPU
            room = np.inf
            for m, t in enumerate(line_terms(f, amp, coincidence_hz=_coincidence(case, f))):
                rest = t.sums(leave_out=new)  # (O, L): every term but the new job's
                slope = np.zeros_like(rest)
                mine = t.other == new
                for q in range(rest.shape[0]):
                    slope[q] = np.bincount(
                        t.anchor[mine], weights=t.best[q, mine], minlength=rest.shape[1]
                    )
                lines = f_c.shape[1]
                own = slice(new * lines, (new + 1) * lines)
                slope[:, own] = t.own[:, own]  # the new job's own anchors grow with it
                rest[:, own] -= t.own[:, own]
                budget = row_lim[m][:, None] - rest
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = np.where(slope > 0, budget / slope, np.inf)
                r = np.where((budget < 0) & (slope <= 0), -1.0, r)
                room = min(room, float(r.min()))
            out[i] = room
    return np.floor(np.minimum(out, 1e12) * (1 + 1e-12))


def _capacity_room_gpus(case: Case, running: Sequence[Job], cand: Sequence[Job]) -> NDArray:
    """Per candidate, the most GPUs its site's capacities leave beside the running fleet."""
    out = np.full(len(cand), np.inf)
    for i, job in enumerate(cand):
        spec = case.sites[job.site]
        there = [j for j in running if j.site == job.site]
        if spec.capacity_gpus is not None:
            out[i] = min(out[i], spec.capacity_gpus - sum(j.gpus for j in there))
        if spec.capacity_mw is not None:
            used_w = sum(j.gpus * case.gpu(j.gpu_model).tdp_w / spec.efficiency for j in there)
            per_w = case.gpu(job.gpu_model).tdp_w / spec.efficiency
            left_w = spec.capacity_mw * 1e6 - (spec.base_load_mw or 0.0) * 1e6 - used_w
            out[i] = min(out[i], math.floor(left_w / per_w * (1 + 1e-12)))
    return out


def _fits(case: Case, running: Sequence[Job], job: Job) -> NDArray | None:
    """The screen's verdict on the fleet with ``job``: its deviation per mode and observed
    area [Hz] when every row is within its planning limit and the job's site within its
    capacities, else None."""
    dev = _deviation_hz(case, [*running, job])
    if not bool(np.all(dev <= _grid(case).row_limit_hz)):
        return None
    room = _capacity_room_gpus(case, running, [job.model_copy(update={"gpus": 0})])[0]
    return dev if room >= job.gpus else None


# ---- the decision -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Decision:
    """The answer to one admission request.

    Attributes
    ----------
    outcome : str
        ``admit``, ``admit_changed`` or ``defer`` (:data:`OUTCOMES`).
    job : Job or None
        The job as it will run (:func:`fixed_job`: its site, period, duty and size); None when
        deferred.
    instruction : str or None
        What the owner is to change, in the owner's knob; None when admitted as requested or
        deferred.
    reason : str
        Why, in words.
    margins : list of dict
        The fleet's rows with the job as admitted (deferred: as requested): per mode and
        observed area the deviation, limit, margin kept and margin left [mHz], and the verdict.
    binding : dict or None
        The row of least margin: ``mode``, ``area``, ``margin_mhz``.
    safe_windows_s : list of [float, float]
        Deferred: the periods at which the job at its requested size (and the duty its knob
        implies) fits beside the fleet [s]; empty otherwise.
    change : dict or None
        Deferred: the change of most throughput that would fit, below what the owner allowed
        (``site``, ``iteration_period_s``, ``duty``, ``gpus``, ``text``); None if none would.
    case_hash : str
        :func:`case_hash` of the case decided on.
    """

    outcome: str
    job: Job | None
    instruction: str | None
    reason: str
    margins: list[dict[str, Any]]
    binding: dict[str, Any] | None
    safe_windows_s: list[list[float]]
    change: dict[str, Any] | None
    case_hash: str

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values (the job as a case-file job, non-finite numbers as None)."""
        return jsonable(
            {
                "outcome": self.outcome,
                "job": None
                if self.job is None
                else self.job.model_dump(mode="json", exclude_none=True),
                "instruction": self.instruction,
                "reason": self.reason,
                "margins": self.margins,
                "binding": self.binding,
                "safe_windows_s": self.safe_windows_s,
                "change": self.change,
                "case_hash": self.case_hash,
            }
        )


@dataclass(frozen=True)
class _Choice:
    site: str
    x: int  # the option of the request's knob (0: the request)
    period_s: float
    duty: float
    theta: float
    steps: int
    room: int  # the most GPUs the rows and capacities leave it


def _choices(case: Case, running: Sequence[Job], request: Job) -> tuple[list[_Choice], Any, Case]:
    """Every choice of the request's knob at every candidate site, each with the most GPUs the
    rows and capacities leave it."""
    one = case.model_copy(update={"jobs": [request]})
    opts = fleet_options(one, PADDING_GRID_POINTS)
    cand: list[Job] = []
    meta: list[tuple[str, int]] = []
    for site in request.candidate_sites:
        for x in range(opts.job.size):
            cand.append(
                fixed_job(request, site, float(opts.period_s[x]), float(opts.duty[x]), gpus=1)
            )
            meta.append((site, x))
    room = np.minimum(_room_gpus(case, running, cand), _capacity_room_gpus(case, running, cand))
    out = [
        _Choice(
            site=s,
            x=x,
            period_s=float(opts.period_s[x]),
            duty=float(opts.duty[x]),
            theta=float(min(1.0, opts.throughput[x])),
            steps=int(opts.steps[x]),
            room=int(min(room[i], request.gpus)) if np.isfinite(room[i]) else request.gpus,
        )
        for i, (s, x) in enumerate(meta)
    ]
    return out, opts, one


def _settle(case: Case, running: Sequence[Job], job: Job) -> tuple[Job, NDArray] | None:
    """The job at its size, lowered GPU by GPU (a few at most) until the screen's own sums find
    the fleet within every row, with the fleet's deviation (K, O) [Hz]; None if it cannot be."""
    n = job.gpus
    for _ in range(8):
        if n < 1:
            return None
        trial = job.model_copy(update={"gpus": n, "min_gpus": n})
        dev = _fits(case, running, trial)
        if dev is not None:
            return trial, dev
        n -= 1
    return None


def _text(case: Case, request: Job, opts, one: Case, ch: _Choice, n: int) -> str:
    from .optimizer.instructions import describe_schedule

    parts = []
    if ch.site != request.site:
        parts.append(f"run at {ch.site} instead of {request.site}")
    if ch.x != 0:
        parts.append(describe_schedule(one, opts, ch.x))
    if n != request.gpus:
        parts.append(f"run {n:,} GPUs of {request.gpus:,}")
    return ", and ".join(parts) if parts else "keep the request"


def _windows(case: Case, running: Sequence[Job], request: Job) -> list[list[float]]:
    """The periods at which the request (its size, its knob's duty) fits beside the fleet [s]
    (:func:`advisor.optimizer.instructions.safe_windows`, at the requested site)."""
    from .optimizer.instructions import safe_windows
    from .optimizer.plan import _build

    jobs = [*running, request.model_copy(update={"sites": None})]
    fleet = case.model_copy(update={"jobs": jobs})
    g = _grid(case)
    study = g.study_of(fleet)
    p = _build(fleet, study, padding_points=2)
    choice = np.array([int(p.opts.of(j)[0]) for j in range(len(jobs))])
    gpus = np.array([float(j.gpus) for j in jobs])
    # only the request's own windows: a case of the request alone standing for the plan's last
    # job (``of``), beside the budgets the running fleet leaves it
    alone = case.model_copy(update={"jobs": [jobs[-1]]})
    windows = safe_windows(
        alone, g.study_of(alone), p.opts, p.deviation, p.programme.limit_hz, choice, gpus,
        of=np.array([len(jobs) - 1]),
    )  # fmt: skip
    return [[float(a), float(b)] for a, b in windows[0]]


def decide(case: Case, running: Sequence[Job], request: Job, windows: bool = True) -> Decision:
    """Admit, admit changed, or defer ``request`` beside the ``running`` fleet.

    Parameters
    ----------
    case : Case
        The grid, the sites, the limit, the rule and the margins (its own ``jobs`` are not the
        fleet).
    running : sequence of Job
        The running fleet, each job fixed (:func:`fixed_job`) at the site it runs at.
    request : Job
        The request, validated against the case (:func:`validate_request`), with its knob,
        candidate sites and ``min_gpus``.
    windows : bool
        When deferring, also compute the safe windows (a scan of the job's period).

    Returns
    -------
    Decision
    """
    g = _grid(case)
    as_requested = fixed_job(request)
    # admitted as requested exactly when the screen's own sums find the fleet with it within
    # every row and its site within its capacities
    dev = _fits(case, running, as_requested)
    if dev is not None:
        rows = _rows(case, dev)
        return Decision(
            "admit", as_requested, None, "the fleet with the job as requested is within every "
            "row's planning limit", rows, _binding(rows), [], None, g.hash,
        )  # fmt: skip
    smallest = max(1, request.smallest_gpus)
    priority = request.priority

    def rank(ch: _Choice, n: int) -> tuple:
        return (
            -priority * ch.theta * n,
            ch.site != request.site,
            ch.x != 0,
            abs(ch.period_s - request.requested_period_s),
        )

    choices, opts, one = _choices(case, running, request)
    fitting = sorted((c for c in choices if c.room >= smallest), key=lambda c: rank(c, c.room))
    for ch in fitting:
        job = fixed_job(request, ch.site, ch.period_s, ch.duty, gpus=ch.room)
        settled = _settle(case, running, job)
        if settled is None or settled[0].gpus < smallest:
            continue
        admitted, dev = settled
        rows = _rows(case, dev)
        text = _text(case, request, opts, one, ch, admitted.gpus)
        return Decision(
            "admit_changed", admitted, text,
            "the request does not fit; this is the change of most throughput within the "
            "owner's knob, candidate sites and min_gpus that does", rows, _binding(rows), [],
            None, g.hash,
        )  # fmt: skip
    rows = _rows(case, _deviation_hz(case, [*running, as_requested]))
    binding = _binding(rows)
    change = None
    below = sorted((c for c in choices if c.room >= 1), key=lambda c: rank(c, c.room))
    for ch in below:
        settled = _settle(case, running, fixed_job(request, ch.site, ch.period_s, ch.duty, ch.room))
        if settled is not None:
            job = settled[0]
            change = {
                "site": job.site,
                "iteration_period_s": job.iteration_period_s,
                "duty": job.duty,
                "gpus": job.gpus,
                "text": _text(case, request, opts, one, ch, job.gpus),
            }
            break
    run_rows = _rows(case, _deviation_hz(case, running))
    if any(r["verdict"] == "unsafe" for r in run_rows):
        worst = _binding(run_rows)
        reason = (
            f"the running fleet alone is over the planning limit on {worst['mode']} at "
            f"{worst['area']} ({worst['margin_mhz']:.2f} mHz)"
        )
    elif binding is not None and binding["margin_mhz"] >= 0:
        reason = f"site {request.site} has no capacity left for the request"
    else:
        reason = (
            f"no choice within the owner's knob, candidate sites and min_gpus fits: as "
            f"requested {binding['mode']} at {binding['area']} would be "
            f"{-binding['margin_mhz']:.2f} mHz over its planning limit"
        )
    safe = _windows(case, running, request) if windows else []
    return Decision("defer", None, None, reason, rows, binding, safe, change, g.hash)
