"""What to tell each job's owner: ranked instructions, safe windows, and why a fleet cannot fit.

Everything here is computed *given the rest of the plan*: for job j the other jobs stay as
planned, which leaves each (mode, observed area) row a budget
:math:`\\Delta f_\\max - \\sum_{i \\ne j} N_i c_{r i}`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..case import AccumulationSchedule, Case, PaddingSchedule
from ..coefficients import Study, line_coefficients_hz
from ..criterion import danger_bands, rule_deviation_per_gpu_hz, scan_grid_s, study_scan_grid_s
from ..remedies import (
    HOURS_PER_DAY,
    energy_cost_per_day,
    floor_energy_mwh_per_day,
    floor_scale,
    floor_setting_w,
    power_floor_w,
    priced,
    storage_cost_per_day,
    storage_each,
    throughput_cost_per_day,
)
from ..smoothing import describe, fleet_amplitudes_w, floor_remedy
from . import status as st
from .options import Options

__all__ = [
    "Alternative",
    "describe_schedule",
    "instructions",
    "safe_windows",
    "time_domain_rows",
]


@dataclass(frozen=True)
class Alternative:
    """One change for one job, with what it costs.

    ``cost_per_day`` is in the case's ``costs.currency`` (None where the case gives no price);
    the hardware quantities are NaN for a schedule change.
    """

    job: str
    action: str
    detail: str
    throughput_change: float
    margin_mhz: float
    recommended: bool
    binding: str = ""
    cost_per_day: float | None = None
    energy_mwh_per_day: float = math.nan
    power_floor_w: float = math.nan
    storage_mw: float = math.nan
    storage_kwh: float = math.nan


def describe_schedule(case: Case, opts: Options, x: int) -> str:
    """The owner's own words for option ``x``."""
    j = int(opts.job[x])
    job = case.jobs[j]
    t, d = opts.period_s[x], opts.duty[x]
    knob = opts.knob[j]
    if knob == "accumulation":
        return (
            f"set gradient accumulation to {opts.steps[x]} steps (T_iter {t:.3f} s, duty {d:.2f})"
        )
    if knob == "padding":
        return f"pad the communication phase to T_iter {t:.3f} s (duty {d:.2f})"
    if knob == "options":
        i = int(x - opts.of(j)[0])
        return f"switch to schedule option {i} (T_iter {t:.3f} s, duty {d:.2f})"
    return f"keep T_iter {job.requested_period_s:.3f} s"


def _budget(deviation: NDArray, limit_hz: float, choice: NDArray, gpus: NDArray, j: int):
    """Row budgets left for job j by the rest of the plan [Hz], shape (R,)."""
    used = deviation[:, choice] @ gpus - deviation[:, choice[j]] * gpus[j]
    return limit_hz - used


def _largest_size(c: NDArray, budget: NDArray, cap: int) -> int:
    """Largest whole size with ``size * c <= budget`` on every row, at most ``cap``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(c > 0, budget / c, np.inf)
    best = float(np.min(room)) if room.size else math.inf
    if best < 0:
        return -1
    return int(min(cap, math.floor(best * (1 + 1e-12))))


def instructions(
    case: Case,
    opts: Options,
    deviation: NDArray,
    limit_hz: float,
    choice: NDArray,
    gpus: NDArray,
    row_names: list[tuple[str, str]],
    alternatives: int = 2,
    study: Study | None = None,
    moved: dict[int, tuple[str, str]] | None = None,
) -> list[Alternative]:
    """Ranked changes for every job whose request the plan does not keep.

    ``case``, ``opts`` and ``deviation`` are those of the plan's placement (each job requested
    at its planned site); ``moved`` maps each job the plan runs away from its requested site to
    ``(requested site, planned site)``. A moved job's changes are all at its planned site: the
    plan's change is a ``move`` (with its reschedule or resize, if any), and each change that
    runs GPUs there is priced with ``costs.move_per_gpu_day`` per GPU, beside its throughput.

    Per job: the plan's change (``recommended``), alternatives (another schedule at the full
    size, a cap of the size at the requested schedule: N* given the rest of the plan,
    deferral) and, given the ``study``, the hardware remedies at the request (the lowest safe
    power floor and the cheapest store, :mod:`advisor.remedies`). Each with the job's
    throughput change relative to its request, the margin it leaves on its binding row (the
    (mode, area) the job reaches with the least margin left) and its cost per day.

    Ranking: with ``costs`` in the case, every change of a job by its cost per day (unpriced
    ones last); without, the plan's change first, then the schedule changes by throughput lost,
    then the hardware remedies.
    """
    rows: list[Alternative] = []
    moved = moved or {}
    changed = [
        j
        for j, job in enumerate(case.jobs)
        if j in moved or not (int(choice[j]) == opts.of(j)[0] and int(gpus[j]) == job.gpus)
    ]
    move_price = None if case.costs is None else case.costs.move_per_gpu_day
    budgets = {j: _budget(deviation, limit_hz, choice, gpus, j) for j in changed}
    stores, lines_of = (
        _stores(case, study, changed, budgets) if study is not None and changed else ({}, {})
    )
    for j in changed:
        job = case.jobs[j]
        xs = opts.of(j)
        request = xs[0]
        x_plan, n_plan = int(choice[j]), int(gpus[j])
        budget = budgets[j]

        reach = (deviation[:, xs] > 0).any(axis=1)

        def margin(x: int, n: int, budget=budget, reach=reach) -> tuple[float, str]:
            rows_ = np.flatnonzero(reach | (deviation[:, x] > 0))
            if rows_.size == 0:
                return math.inf, ""
            left = budget[rows_] - deviation[rows_, x] * n
            r = int(rows_[np.argmin(left)])
            return float(left.min()) * 1e3, f"{row_names[r][0]} at {row_names[r][1]}"

        away = j in moved

        def alt(action: str, detail: str, x: int, n: int, recommended: bool = False, job=job,
                away=away):  # fmt: skip
            left, where = margin(x, n)
            change = n * min(1.0, float(opts.throughput[x])) / job.gpus - 1.0
            lost_gpu_h = max(0.0, -change) * job.gpus * HOURS_PER_DAY
            cost = throughput_cost_per_day(case.costs, lost_gpu_h)
            if away and n > 0:  # GPUs running away from the requested site
                cost = None if cost is None or move_price is None else cost + move_price * n
            return Alternative(job.name, action, detail, change, left, recommended, where, cost)

        plan_text = _plan_text(case, opts, x_plan, n_plan, request)
        action = _action(x_plan, n_plan, request, job.gpus)
        if away and n_plan > 0:
            t = float(opts.period_s[x_plan])
            where_to = (
                f"run {job.name} at {moved[j][1]} (requested at {moved[j][0]}): "
                f"{n_plan:,} GPUs at T_iter {t:.3f} s"
            )
            same = x_plan == request and n_plan == job.gpus
            plan_text = where_to if same else f"{where_to}; {plan_text}"
            action = "move" if same else f"move+{action}"
        rec = alt(action, plan_text, x_plan, n_plan, True)
        # another schedule at the full size
        shifts: list[Alternative] = []
        for x in map(int, xs[1:]):
            same = math.isclose(opts.period_s[x], opts.period_s[x_plan], rel_tol=1e-3) and (
                math.isclose(opts.duty[x], opts.duty[x_plan], rel_tol=1e-3)
            )
            if same and n_plan == job.gpus:
                continue  # the plan's own schedule, or one that reads the same
            if _largest_size(deviation[:, x], budget, job.gpus) >= job.gpus:
                shifts.append(alt("reschedule", describe_schedule(case, opts, x), x, job.gpus))
        # the best other schedules: most throughput, then most margin
        shifts.sort(key=lambda a: (-a.throughput_change, -a.margin_mhz))
        cands = shifts[:alternatives]
        # cap at the requested schedule
        cap = _largest_size(deviation[:, request], budget, job.gpus)
        if 1 <= cap < job.gpus and not (x_plan == request and cap == n_plan):
            note = (
                "" if cap >= job.smallest_gpus else f" (below its min_gpus {job.smallest_gpus:,})"
            )
            text = f"cap the job at {cap:,} GPUs of {job.gpus:,} at its requested schedule{note}"
            cands.append(alt("resize", text, int(request), cap))
        if n_plan > 0:
            note = "" if job.smallest_gpus == 0 else f" (its min_gpus is {job.smallest_gpus:,})"
            cands.append(alt("defer", f"defer the job{note}", int(request), 0))
        cands.sort(key=lambda a: -a.throughput_change)
        hardware = (
            _hardware(
                case,
                study,
                j,
                deviation[:, request],
                budget,
                row_names,
                stores.get(j),
                lines_of.get(j),
            )
            if study is not None
            else []
        )
        if priced(case.costs):
            # one ranking by the case's prices; unpriced changes after the priced ones
            every = [rec, *cands, *hardware]
            every.sort(
                key=lambda a: (a.cost_per_day is None, a.cost_per_day or 0.0, -a.throughput_change)
            )
            rows.extend(every)
        else:
            rows.append(rec)
            rows.extend(cands)
            rows.extend(hardware)
    return rows


def _stores(case: Case, study: Study, jobs: list[int], budgets: dict[int, NDArray]):
    """The cheapest store of each job at its request beside the rest of the plan, in one solve
    of the stacked independent programmes (:func:`advisor.remedies.storage_each`); and each
    job's lines per row and harmonic at its request [Hz], from the one coefficient tensor."""
    k, o, _, _ = study.shape
    fl = study.fleet
    _, c = study.coefficients()
    idx = np.array(jobs)
    lines = (c[:, :, idx, :] * fl.n_gpu[idx][:, None]).reshape(k * o, idx.size, -1)
    designs = storage_each(
        lines,
        np.stack([budgets[j] for j in jobs], axis=1),
        study.rule,
        study.harmonics,
        fl.iteration_period_s[idx],
        fl.duty[idx],
        fl.swing_w[idx] * fl.n_gpu[idx],
        case.costs,
    )
    return dict(zip(jobs, designs, strict=True)), {j: lines[:, i] for i, j in enumerate(jobs)}


def _hardware(
    case: Case,
    study: Study,
    j: int,
    per_gpu_hz: NDArray,
    budget: NDArray,
    row_names: list[tuple[str, str]],
    design,
    lines: NDArray,
) -> list[Alternative]:
    """A power floor and a store (``design`` and the job's ``lines`` per row and harmonic [Hz],
    from :func:`_stores`) for job j at its request, beside the rest of the plan."""
    job = case.jobs[j]
    fl = study.fleet
    n = float(job.gpus)
    dev = per_gpu_hz * n
    reach = dev > 0
    out: list[Alternative] = []

    def binding(left: NDArray) -> tuple[float, str]:
        left = np.where(reach, left, np.inf)
        r = int(np.argmin(left))
        return float(left[r]) * 1e3, f"{row_names[r][0]} at {row_names[r][1]}"

    s = floor_scale(dev, budget)
    if s is not None and s < 1:
        exact = power_floor_w(fl.tdp_w[j], fl.idle_w[j], s)
        floor = max(float(fl.idle_w[j]), floor_setting_w(exact, fl.tdp_w[j]))
        s_set = (fl.tdp_w[j] - floor) / (fl.tdp_w[j] - fl.idle_w[j])
        mwh = floor_energy_mwh_per_day(n, floor, fl.idle_w[j], fl.duty[j], fl.efficiency[j])
        margin, where = binding(budget - s_set * dev)
        nvml = floor_remedy(
            exact,
            s,
            study.harmonics,
            float(fl.iteration_period_s[j]),
            float(fl.duty[j]),
            float(fl.tdp_w[j]),
            float(fl.idle_w[j]),
            float(fl.efficiency[j]),
            n,
        )
        out.append(
            Alternative(
                job.name,
                "power floor",
                f"floor at {floor:,.0f} W per GPU (idle {fl.idle_w[j]:,.0f} W) at the requested "
                f"schedule and size: +{mwh:,.1f} MWh/day; {describe(nvml)}",
                0.0,
                margin,
                False,
                where,
                energy_cost_per_day(case.costs, mwh),
                energy_mwh_per_day=mwh,
                power_floor_w=floor,
            )
        )
    if design is not None and st.has_solution(design.status) and design.power_w > 0:
        left = lines * (1 - design.removed)[None, :]
        margin, where = binding(budget - rule_deviation_per_gpu_hz(left, study.rule))
        which = ", ".join(str(x) for x in design.lines)
        out.append(
            Alternative(
                job.name,
                "storage",
                f"storage at site {job.site}: {design.power_w / 1e6:,.2f} MW, "
                f"{design.energy_kwh:,.2f} kWh per cycle (on lines {which}) at the requested "
                f"schedule and size; round-trip losses {design.loss_mwh_per_day:,.1f} MWh/day; "
                f"{3600 * design.energy_kwh / max(design.power_w / 1e3, 1e-12):,.1f} s at full "
                f"power, {86_400 / fl.iteration_period_s[j]:,.0f} cycles a day (a "
                "supercapacitor or flywheel duty)",
                0.0,
                margin,
                False,
                where,
                storage_cost_per_day(case.costs, design),
                energy_mwh_per_day=design.loss_mwh_per_day,
                storage_mw=design.power_w / 1e6,
                storage_kwh=design.energy_kwh,
            )
        )
    return out


def _action(x: int, n: int, request: int, requested: int) -> str:
    if n == 0:
        return "defer"
    if x == request and n == requested:
        return "keep"
    if x != request and n != requested:
        return "reschedule+resize"
    return "reschedule" if x != request else "resize"


def _plan_text(case: Case, opts: Options, x: int, n: int, request: int) -> str:
    j = int(opts.job[x])
    job = case.jobs[j]
    if n == 0:
        return "defer the job"
    parts = []
    if x != request:
        parts.append(describe_schedule(case, opts, x))
    if n != job.gpus:
        parts.append(f"run {n:,} GPUs of {job.gpus:,}")
    return ", and ".join(parts)


def time_domain_rows(
    case: Case, plan_gpus: NDArray, plan_theta: NDArray, check, plan_period_s=None
) -> list[Alternative]:
    """Per planned job, the change that fixes a run from rest that exceeds the limit.

    ``check`` is the :class:`~advisor.simulate.TimeDomainCheck` of the plan simulated from rest
    (``plan_gpus`` its sizes, ``plan_theta`` its throughputs relative to the requests and
    ``plan_period_s`` its periods, default the requested ones, one per job of ``case``).
    Where only the start-up exceeds, every planned job gets a ``soft start`` row of the
    computed length (:func:`~advisor.simulate.shortest_soft_start_s`: every job ramped in
    together) and, where a stagger was found (:func:`~advisor.simulate.shortest_stagger_s`),
    every planned job after the first a ``stagger start`` row; the remedy that loses fewer
    GPU-hours in all is ``recommended``. Where the steady state exceeds too, a resize to the
    share of the sizes at which the run peaks at the limit, on the mode that exceeds. The
    wording is the check's own (:meth:`~advisor.simulate.TimeDomainCheck.remedy`), so the
    instructions say what the report and the terminal say.

    ``throughput_change`` is relative to the request, the plan's change included: a soft start
    or a wait loses the GPU-hours not computed while ramping
    (:func:`~advisor.simulate.soft_start_lost_s`) or waiting, counted at one start a day
    (:data:`~advisor.remedies.HOURS_PER_DAY`); ``cost_per_day`` prices them at the case's
    ``lost_throughput_per_gpu_hour``.
    """
    from ..simulate import soft_start_lost_s

    if not check.exceeds:
        return []
    study = Study.from_case(case)
    k = study.grid.mode_names.index(check.mode)
    soft = check.startup_exceeds and not check.steady_exceeds
    where = f"{check.mode} at {check.area}"
    without = (
        f"without it, from rest the plan peaks at {check.peak_mhz:.2f} mHz against "
        f"{check.limit_mhz:g} mHz on {where}"
        + (
            f", first at {check.crossing_time_s:.1f} s"
            if math.isfinite(check.crossing_time_s)
            else ""
        )
    )
    periods = (
        np.array([j.requested_period_s for j in case.jobs])
        if plan_period_s is None
        else np.asarray(plan_period_s, float)
    )
    day_s = HOURS_PER_DAY * 3600.0
    planned = [j for j in range(len(case.jobs)) if plan_gpus[j] > 0]

    def share_kept(j: int) -> float:
        return float(plan_gpus[j]) * min(1.0, float(plan_theta[j])) / case.jobs[j].gpus

    def cost(j: int, lost_s: float) -> tuple[float, float, str]:
        gpu_h = float(plan_gpus[j]) * lost_s / 3600.0
        change = share_kept(j) * (1.0 - lost_s / day_s) - 1.0
        text = (
            f"{gpu_h:,.1f} GPU-h per start ({lost_s:.1f} s of full compute), counted at one "
            "start a day"
        )
        return change, gpu_h, text

    rows = []
    if soft:
        soft_lost = {j: soft_start_lost_s(periods[j], check.soft_start_s) for j in planned}
        first = planned[0] if planned else 0
        wait = {j: i * check.stagger_s for i, j in enumerate(planned)}
        soft_gpu_h = sum(cost(j, soft_lost[j])[1] for j in planned)
        wait_gpu_h = sum(cost(j, wait[j])[1] for j in planned) if check.stagger_suffices else 0
        stagger_first = check.stagger_suffices and (
            not check.soft_start_suffices or wait_gpu_h < soft_gpu_h
        )
        left = check.soft_start_peak_mhz if check.soft_start_suffices else check.peak_mhz
        for j in planned:
            change, _, text = cost(j, soft_lost[j])
            rows.append(
                Alternative(
                    case.jobs[j].name,
                    "soft start",
                    f"{check.remedy()}; the soft start costs {text}; {without}",
                    float(change),
                    check.limit_mhz - float(left),
                    not stagger_first,
                    where,
                    cost_per_day=throughput_cost_per_day(case.costs, cost(j, soft_lost[j])[1]),
                )
            )
            if check.stagger_suffices and wait[j] > 0:
                change, gpu_h, text = cost(j, wait[j])
                rows.append(
                    Alternative(
                        case.jobs[j].name,
                        "stagger start",
                        f"start {wait[j]:g} s after {case.jobs[first].name} "
                        f"({check._stagger_text()}); the wait costs {text}; {without}",
                        float(change),
                        check.limit_mhz - float(check.stagger_peak_mhz),
                        stagger_first,
                        where,
                        cost_per_day=throughput_cost_per_day(case.costs, gpu_h),
                    )
                )
        return rows
    for j in planned:
        if study.grid.participation[k, study.fleet.area_index[j]] == 0:
            continue
        share = check.size_share
        rows.append(
            Alternative(
                case.jobs[j].name,
                "resize",
                f"{check.remedy()}; {without}",
                float(share_kept(j) * share - 1.0),
                check.limit_mhz - float(check.peak_mhz * share),
                True,
                where,
            )
        )
    return rows


#: Floats of one block of the windows' scan (jobs × periods × rows × harmonics), so that memory
#: stays bounded whatever the fleet.
_WINDOW_BLOCK_ELEMENTS = 2_000_000


def _duty_model(job, duty_plan: float):
    """Duty as the period moves along the job's knob: t_comp or all-reduce fixed, else held."""
    sched = job.schedule
    if isinstance(sched, PaddingSchedule):
        t_comp = job.requested_duty * job.requested_period_s
        return (lambda t: t_comp / t), t_comp
    if isinstance(sched, AccumulationSchedule):
        ar = sched.allreduce_s
        return (lambda t: (t - ar) / t), ar
    return (lambda t: np.full_like(np.asarray(t, float), duty_plan)), 0.0


def _duties(kind: NDArray, fixed_s: NDArray, duty_plan: NDArray, t: NDArray, jobs: NDArray):
    """The duty of each (job, period) column as the period moves along the job's knob
    (:func:`_duty_model`, vectorised): ``kind`` 1 padding (``fixed_s`` the compute time),
    2 accumulation (``fixed_s`` the all-reduce time), 0 the planned duty held [-]."""
    k, f = kind[jobs], fixed_s[jobs]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(k == 1, f / t, np.where(k == 2, (t - f) / t, duty_plan[jobs]))


def safe_windows(
    case: Case,
    study: Study,
    opts: Options,
    deviation: NDArray,
    limit_hz: float,
    choice: NDArray,
    gpus: NDArray,
    of: NDArray | None = None,
) -> list[list[list[float]]]:
    """Per job, the intervals of T_iter at which it fits beside the rest of the plan [s].

    The budget each job has on a row is the plan's (``deviation`` at ``choice`` and ``gpus``);
    the job itself is evaluated in ``case`` and ``study``, which may put it at another site
    than the plan's (its windows there beside the plan as it stands). ``of`` gives, for each
    job of ``case``, the plan's job it stands for (default each its own): a case of several
    copies of plan jobs at other sites has the windows of each copy beside the rest of the plan.

    The job is taken at its planned size (its requested size if the plan defers it), with the
    duty its knob implies as the period moves (padding: t_comp fixed; accumulation: the
    all-reduce time fixed; otherwise the planned duty), over the scan range of the screen.
    Only the rows the job reaches can bind it (its site and the area both in the mode).

    Vectorised over jobs: the jobs whose windows start at the same period share one scan grid,
    on which their largest excesses over the rows they reach are computed in blocks of jobs.
    The group's bands are then searched by one call of :func:`advisor.criterion.danger_bands`,
    each job a row: its refinements near the limit and its bisections are elementwise, so each
    job's windows are those a loop over jobs would find, and every iteration of all of them is
    one vectorised evaluation.
    """
    scan = study_scan_grid_s(study)
    n_jobs = len(case.jobs)
    of = np.arange(n_jobs) if of is None else np.asarray(of, int)
    size = np.array(
        [float(gpus[i] if gpus[i] > 0 else job.gpus) for i, job in zip(of, case.jobs, strict=True)]
    )
    used = deviation[:, choice] @ gpus
    budget = limit_hz - (used[:, None] - deviation[:, choice] * gpus)  # (R, J), _budget's
    budget = budget[:, of]
    kind, fixed, lows = np.zeros(n_jobs, int), np.zeros(n_jobs), np.zeros(n_jobs)
    for j, job in enumerate(case.jobs):
        _, floor_s = _duty_model(job, 0.0)  # the time its knob holds fixed, if any
        sched = job.schedule
        kind[j] = (
            1 if isinstance(sched, PaddingSchedule) else 2 * isinstance(sched, AccumulationSchedule)
        )
        fixed[j] = floor_s
        lows[j] = max(float(scan[0]), floor_s * 1.02 if floor_s else 0.0)
    duty_plan = np.asarray(opts.duty, float)[np.asarray(choice, int)[of]]
    hi = float(scan[-1])
    n_obs = len(study.observed)
    k_idx, o_idx = np.divmod(np.arange(budget.shape[0]), n_obs)
    reach = study.grid.reaches(
        k_idx[:, None], study.fleet.area_index[None, :], study.observed[o_idx][:, None]
    )  # (R, J)
    out: list[list[list[float]]] = [[] for _ in range(n_jobs)]
    for j in range(n_jobs):
        if lows[j] < hi and not reach[:, j].any():
            out[j] = [[float(lows[j]), hi]]
    scanned = (lows < hi) & reach.any(axis=0)
    f_peak, z_peak = study.grid.resonances()
    peaks = study.harmonics[None, :] / f_peak[:, None]

    fl, k, o = study.fleet, len(study.grid.mode_names), len(study.observed)
    near = 0.02 * limit_hz

    def excess_at(t: NDArray, jobs: NDArray, modes: NDArray | None = None) -> NDArray:
        """The largest excess over the rows each job reaches, at periods ``t`` and ``jobs``
        broadcasting to a shape S [Hz]. The lines' gains depend on the period alone, so a scan
        passes ``t`` (P, 1) and ``jobs`` (1, J'): they are computed over the periods only;
        ``modes`` (default all) may leave out modes none of the jobs reaches."""
        t, jobs = np.asarray(t, float), np.asarray(jobs, int)
        modes = np.arange(k) if modes is None else modes
        rows = (modes[:, None] * o + np.arange(o)).ravel()
        lead = (1,) * max(t.ndim, jobs.ndim)
        period, duty = t[None, None], _duties(kind, fixed, duty_plan, t, jobs)[None, None]
        _, c = line_coefficients_hz(
            study.grid,
            study.harmonics,
            modes.reshape(-1, 1, *lead),
            fl.area_index[jobs][None, None],
            study.observed.reshape(1, o, *lead),
            period,
            duty,
            fl.swing_w[jobs][None, None],
            amplitude_w=fleet_amplitudes_w(
                fl, study.harmonics, period, duty, jobs=jobs[None, None]
            ),
        )
        c = rule_deviation_per_gpu_hz(c, study.rule)
        left = size[jobs] * c.reshape(rows.size, *c.shape[2:]) - budget[rows][:, jobs]
        return np.max(np.where(reach[rows][:, jobs], left, -np.inf), axis=0)

    reached_modes = reach.reshape(k, o, n_jobs).any(axis=1)  # (K, J)
    for lo in np.unique(lows[scanned]):
        group = np.flatnonzero(scanned & (lows == lo))
        periods = scan_grid_s(float(lo), hi, z_peak, peaks)
        excess = np.empty((periods.size, group.size))
        # the scan in blocks of jobs that reach the same modes (the others' rows left out)
        _, pattern = np.unique(reached_modes[:, group].T, axis=0, return_inverse=True)
        for same in np.unique(pattern):
            cols = np.flatnonzero(pattern.ravel() == same)
            modes = np.flatnonzero(reached_modes[:, group[cols[0]]])
            per_block = max(
                1, _WINDOW_BLOCK_ELEMENTS // (periods.size * modes.size * o * peaks.shape[1])
            )
            for b in range(0, cols.size, per_block):
                part = cols[b : b + per_block]
                excess[:, part] = excess_at(periods[:, None], group[part][None, :], modes)
        bands = danger_bands(
            periods, excess, lambda t, rows, g=group: excess_at(t, g[rows]), near_hz=near
        )
        for j, job_bands in zip(group, bands, strict=True):
            edges = [float(lo), *[e for band in job_bands for e in band], hi]
            out[j] = [[a, b] for a, b in zip(edges[0::2], edges[1::2], strict=True) if b - a > 1e-9]
    return out
