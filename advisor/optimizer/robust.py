r"""Plans robust over scenarios (issue 18, item 3): one plan safe in every listed hour.

A scenario table (:mod:`advisor.scenarios`: per hour, the modes' frequencies and dampings and
the areas' kinetic energies) turns the plan's rows into one set per hour: the plan must keep
every mode and observed area within the limit in each hour, besides the case's own modes.
8 760 hours of 3 modes at 4 observed areas are 105 120 rows, of which a handful bind; they are
added lazily, as a cutting-plane loop:

1. Identical hours are merged (the same frequencies, dampings and energies to the bit): one
   set of rows stands for all of them.
2. The programme starts with the case's rows and, per row (mode, observed area), the hour in
   which the *request* exceeds it most (:func:`hour_rows_hz`).
3. The optimiser (:func:`advisor.optimizer.plan._optimize`, the whole pipeline: relaxation,
   restricted MILP, tie-break, refinement) plans with those hours' rows as extra rows
   (:class:`~advisor.optimizer.plan.ExtraRows`); the plan is then screened in *every* listed
   hour, on the optimiser's rows and on the screen's fleet rule (:func:`hour_rows_hz`).
4. Where some hour is over the limit, the hour in which each violated row is most over enters
   the programme, and step 3 runs again; a plan safe in every hour ends the loop.

The rounds start as drafts, solved to a relative gap of :data:`DRAFT_GAP` (1e-4; their plans
only show which hours bind, and a plan short of the optimum is not tie-broken, nor are its
remedies priced); once a draft is safe in every hour the rounds go on at the gap asked (by
default the optimum's), from the hours entered so far, until a plan solved at that gap is safe
in every hour. Each round starts from the last round's plan where it still fits (sizes cut to
the new rows; ``plan._solve_restricted``'s ``start``): a better incumbent than the rounding
makes the exact restriction smaller.

Why the result holds. Every programme solved is a relaxation of the robust one (a subset of
its rows), so its proven bound bounds every plan safe in all the hours; the plan returned is
re-checked in every hour, so it is one of them: ``optimal`` when the last solve proved its
optimum, at the bound it proved. The loop ends: each round adds at least one hour not yet in
the programme (an hour already in it cannot be violated by a plan that keeps its rows), so
after at most as many rounds as distinct hours; :data:`ROBUST_ROUNDS` caps it, and a plan still
over some hour then is no plan (``failed``).

What is promised is only about the listed hours and the case's own modes: the plan's JSON gives
each hour's margin (``hours``), and the summary (``robust``) how many hours were listed, how many
distinct, how many entered the programme and in how many rounds.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..case import Case, load_case
from ..coefficients import Study
from ..criterion import fleet_deviation_many_hz, rule_deviation_per_gpu_hz
from ..errors import CaseError
from ..scenarios import Scenarios
from . import status as st
from .options import option_coefficients_hz
from .plan import OptimizeResult, _check_time_domain, _expanded, _optimize, _placing

__all__ = ["ROBUST_ROUNDS", "hour_rows_hz", "merge_hours", "optimize_robust"]

#: Rounds of the cutting-plane loop at most (module doc).
ROBUST_ROUNDS = 25

#: The relative gap of the loop's draft rounds: they only find the hours that bind; once a
#: draft plan is safe in every hour, the rounds go on at the gap asked (module doc).
DRAFT_GAP = 1e-4


def merge_hours(scenarios: Scenarios) -> tuple[Scenarios, NDArray]:
    """The distinct hours of a table and, per listed hour, its distinct hour's index.

    Two hours are the same when their frequencies, dampings and kinetic energies are equal to
    the bit; their rows are then the same, and one set stands for both.
    """
    key = np.hstack([scenarios.frequency_hz, scenarios.damping_ratio, scenarios.kinetic_energy_j])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # the distinct hours in the table's order
    rank = np.empty(first.size, int)
    rank[order] = np.arange(first.size)
    first = first[order]
    distinct = scenarios.take(first)
    return distinct, rank[inverse.ravel()]


def hour_rows_hz(case: Case, scenarios: Scenarios) -> tuple[NDArray, NDArray]:
    """Each hour's rows for the case's jobs as requested: the optimiser's and the screen's.

    Returns
    -------
    rows, fleet : numpy.ndarray
        Shape (S, K * O) each [Hz]: the optimiser's row (each job's deviation under the case's
        rule, summed over jobs: :func:`~advisor.criterion.rule_deviation_per_gpu_hz`) and the
        screen's fleet rule (:func:`~advisor.criterion.fleet_deviation_many_hz`) per mode and
        observed area, in every scenario. Zero rows for a case without jobs.
    """
    from ..sweep import blocks, scenario_coefficients_hz

    k, o = len(case.modes), len(case.observed_areas)
    if not case.jobs:
        zero = np.zeros((len(scenarios), k * o))
        return zero, zero.copy()
    study = Study.from_case(case)
    fl = study.fleet
    rows_out, fleet_out = [], []
    for part in blocks(case, scenarios):
        c = scenario_coefficients_hz(study, scenarios, case, part)  # (B, K, O, J, N)
        rows = (rule_deviation_per_gpu_hz(c, study.rule) * fl.n_gpu).sum(axis=-1)
        f_lines = study.harmonics[None, :] / fl.iteration_period_s[:, None]
        coincidence = scenarios.damping_ratio[part] * scenarios.frequency_hz[part]
        fleet = fleet_deviation_many_hz(f_lines, c, fl.n_gpu, study.rule, coincidence)
        rows_out.append(rows.reshape(rows.shape[0], k * o))
        fleet_out.append(fleet.reshape(fleet.shape[0], k * o))
    return np.concatenate(rows_out), np.concatenate(fleet_out)


class _HourRows:
    """The extra rows of the hours in the programme (:class:`~advisor.optimizer.plan.ExtraRows`):
    per hour, every mode and observed area, the per-GPU deviation of each option at that hour's
    modes and energies (the case's own study at the scenario, :meth:`Scenarios.case_at`)."""

    def __init__(self, scenarios: Scenarios, hours: list[int]):
        self.scenarios = scenarios
        self.hours = list(hours)
        self._studies: dict[tuple[int, int], tuple[Case, Study]] = {}

    def _study(self, case: Case, s: int) -> Study:
        key = (id(case), s)
        if key not in self._studies:  # the case kept beside its study: its id stays its own
            self._studies[key] = (case, Study.from_case(self.scenarios.case_at(case, s)))
        return self._studies[key][1]

    def __call__(self, case: Case, columns, periods_s, duties):
        out, names = [], []
        for s in self.hours:
            study = self._study(case, s)
            k, o, _, _ = study.shape
            c = option_coefficients_hz(study, np.asarray(columns, int), periods_s, duties)
            out.append(c.reshape(k * o, -1))
            label = _label(self.scenarios.hours[s])
            names += [
                (m, f"{study.grid.area_names[a]}, hour {label}")
                for m in study.grid.mode_names
                for a in study.observed
            ]
        if not out:
            return np.zeros((0, np.size(columns))), []
        return np.vstack(out), names


def _label(hour) -> str:
    h = float(hour)
    return str(int(h)) if h.is_integer() else f"{h:g}"


def _worst_hours(over: NDArray, excess: NDArray, known: set[int]) -> list[int]:
    """Per violated row, the hour (not yet in the programme) in which it is most over."""
    picked: list[int] = []
    masked = np.where(over, excess, -np.inf)
    for r in np.flatnonzero(over.any(axis=0)):
        for s in np.argsort(-masked[:, r]):
            if not np.isfinite(masked[s, r]):
                break
            if int(s) not in known and int(s) not in picked:
                picked.append(int(s))
                break
    return picked


def optimize_robust(
    case: str | Path | Case,
    scenarios: Scenarios,
    time_limit_s: float | None = None,
    remedies: bool = True,
    gap: float | None = None,
    max_rounds: int = ROBUST_ROUNDS,
    share: float | None = None,
) -> OptimizeResult:
    """One plan safe in the case's own modes and in every hour of a scenario table (module doc).

    Parameters
    ----------
    case : str, pathlib.Path or Case
        The case (a two-area grid: the scenarios move its modes and areas).
    scenarios : Scenarios
        The hours (:func:`advisor.scenarios.read_scenarios`), checked against the case.
    time_limit_s : float, optional
        Wall-time limit of the whole loop [s]; each round's solves get what is left of it.
    remedies : bool
        Price the hardware remedies and simulate the plan from rest, as :func:`optimize` does.
    gap : float, optional
        The relative gap at which each round's search stops (:func:`optimize`'s ``gap``).
    max_rounds : int
        Rounds of the cutting-plane loop at most.
    share : float, optional
        In (0, 1]: a plan safe in at least this share of the listed hours (and always in the
        case's own modes), by removing the hours that bind (:func:`_with_share`); default 1,
        every hour.

    Returns
    -------
    OptimizeResult
        The plan, with ``hours`` (per listed hour its least margin on the optimiser's rows and
        the screen's fleet rule, the mode and area it is on) and ``robust`` (the loop's summary).
    """
    from ..remedies import request_remedies

    case = load_case(case)
    scenarios.check_case(case)
    if case.grid is not None:
        raise CaseError.single(
            str(case.source or case.name),
            "grid",
            "scenario-robust plans move the two-area modes; plan a network grid's case with "
            "--two-area, or give its hours' uncertainty as a validated margin",
            case.grid.model,
        )
    if share is not None and not 0.0 < share <= 1.0:
        raise CaseError.single("share", "", "must be in (0, 1]", share)
    gap_asked = st.MIP_REL_GAP if gap is None else float(gap)
    start = time.perf_counter()
    distinct, of_hour = merge_hours(scenarios)
    pl = _placing(case)
    study = Study.from_case(_expanded(case, pl))
    keep = np.ones(len(distinct), bool)
    request = hour_rows_hz(case, distinct)  # once: every loop starts from it
    loop = lambda keep, warm=None: _loop(  # noqa: E731
        case, study, distinct, keep, time_limit_s, start, remedies, gap_asked, max_rounds,
        request, warm,
    )  # fmt: skip
    result, active, rounds = loop(keep)
    summary: dict[str, Any] = {
        "hours_listed": len(scenarios),
        "hours_distinct": len(distinct),
        "hours_in_programme": len(active),
        "rounds": rounds,
        "source": scenarios.source,
    }
    if share is not None and share < 1.0:
        result, summary = _with_share(
            case, study, pl, distinct, of_hour, share, result, loop, summary
        )
    result.solve_seconds = time.perf_counter() - start
    if not result.plan.empty and st.has_solution(result.status):
        hours = _hours_table(case, result, distinct, of_hour, scenarios)
        margin = hours["margin_mhz"].to_numpy()
        safe = int((margin >= 0).sum())
        summary |= {
            "hours_safe": safe,
            "least_margin_mhz": float(margin.min()),
            "margin_quantiles_mhz": {
                q: float(np.quantile(margin, float(q))) for q in ("0.01", "0.1", "0.5", "0.9")
            },
        }
        result.hours = hours
        which = (
            f"every one of the {len(scenarios):,} listed hours"
            if safe == len(scenarios)
            else f"{safe:,} of the {len(scenarios):,} listed hours "
            f"({100 * safe / len(scenarios):.2f} %)"
        )
        result.notes.append(
            f"safe in the case's own modes and in {which} ({len(distinct):,} distinct; "
            f"{summary['hours_in_programme']:,} entered the programme as rows, in "
            f"{summary['rounds']} round(s)); least margin over the hours "
            f"{summary['least_margin_mhz']:.3f} mHz; instructions, windows and margins "
            "elsewhere are at the case's own modes"
        )
        if remedies:
            result.remedies = request_remedies(case, Study.from_case(case))
            _check_time_domain(result)
    result.robust = summary
    return result


def row_limits_hz(case: Case) -> NDArray:
    """Each row's planning limit (the limit less its planning margin, :mod:`advisor.margin`),
    per mode and observed area, shape (K * O,) [Hz]: what every hour's row is held within."""
    from ..margin import study_margins

    study = Study.from_case(case)
    return study_margins(case, study).planning_limit_hz.reshape(-1)


def _loop(case, study, distinct, keep, time_limit_s, start, remedies, gap_asked, max_rounds,
          request, warm=None):  # fmt: skip
    """The cutting-plane loop (module doc) over the distinct hours where ``keep``: the result,
    the hours entered (indices of ``distinct``) and the rounds. ``request``: the request's
    rows in every distinct hour (:func:`hour_rows_hz`), which pick the first hours."""
    limit = row_limits_hz(case)[None, :]
    rows, fleet = request
    over = ((rows > limit) | (fleet > limit)) & keep[:, None]
    active = _worst_hours(over, np.maximum(rows, fleet) - limit, set())
    rounds, result = 0, None
    draft = gap_asked < DRAFT_GAP
    while True:
        rounds += 1
        spent = time.perf_counter() - start
        left = None if time_limit_s is None else max(0.01, time_limit_s - spent)
        extra = _HourRows(distinct, active) if active else None
        at = DRAFT_GAP if draft else gap_asked
        if result is not None:
            warm = getattr(result, "_grid_plan", None)
        result = _optimize(
            case, study, left, remedies and not draft, gap=at, extra=extra, start_plan=warm
        )
        if result.plan.empty or not st.has_solution(result.status):
            break
        rows, fleet = _plan_rows(case, result, distinct)
        over = ((rows > limit) | (fleet > limit)) & keep[:, None]
        if not over.any():
            if draft:  # the hours that bind are in: solve them at the gap asked
                draft = False
                continue
            break
        new = _worst_hours(over, np.maximum(rows, fleet) - limit, set(active))
        if not new or rounds >= max_rounds:
            result.notes.append(
                f"after {rounds} round(s) the plan is still over the limit in "
                f"{int(over.any(axis=1).sum()):,} distinct hour(s): no plan is reported"
            )
            result.status = st.FAILED
            result.plan = result.plan.iloc[0:0]
            result.instructions = result.instructions.iloc[0:0]
            result.windows = {}
            break
        active += new
    return result, active, rounds


#: Times the share's loop removes the hours that bind and plans again, at most.
SHARE_ROUNDS = 8
#: An hour binds the plan when its margin is within this share of the limit (the plans keep
#: their rows 1e-9 inside, and whole GPUs leave a few parts in a million).
BINDS = 1e-5


def _with_share(case, study, pl, distinct, of_hour, share, result, loop, summary):
    r"""A plan safe in at least ``share`` of the listed hours, and its proven bound.

    The plan: from the plan safe in every kept hour, the kept hours on which it binds (margin
    within :data:`BINDS` of the limit), least margin first, are removed while the listed hours they
    stand for fit in the budget :math:`b = \lfloor (1 - q) S \rfloor`, and the loop plans again
    over the rest, at most :data:`SHARE_ROUNDS` times. Every plan is counted over *all* the
    listed hours, so the share it keeps is measured, not assumed: at least
    :math:`S - b \ge q S`.

    The bound. A plan safe in a set H of at least :math:`\lceil qS \rceil` listed hours is
    worth at most :math:`\min_{s \in H} U_s`, :math:`U_s` any upper bound of the plans safe
    in the case's modes and hour s alone; the least of :math:`\lceil qS \rceil` values of the
    multiset :math:`\{U_s\}` (each listed hour once) is at most its :math:`\lceil qS
    \rceil`-th largest, which therefore bounds every such plan. :math:`U_s` is the Lagrangian
    bound at the simplex multipliers of the relaxation with hour s's rows
    (:meth:`Programme.vertex`, valid whatever their accuracy), computed for the hardest hours
    (those where the plan safe everywhere has the least margin) until they stand for
    :math:`2(b + 1)` listed hours; every other hour takes the bound with no hour's rows, which
    is above each of its :math:`U_s`. Only what is proved is claimed: ``optimal`` only where
    the plan reaches that bound.
    """
    from dataclasses import replace

    from .plan import _build, _relaxation

    s_listed = of_hour.size
    weight = np.bincount(of_hour, minlength=len(distinct))
    budget = int(np.floor((1.0 - share) * s_listed + 1e-9))
    need = int(np.ceil(share * s_listed - 1e-9))
    limit = row_limits_hz(case)[None, :]
    ranked = result
    if result.plan.empty or not st.has_solution(result.status):
        # no plan is safe in every hour: the hours ranked by the plan at the case's modes alone
        ranked, _, _ = loop(np.zeros(len(distinct), bool))
    if ranked.plan.empty or not st.has_solution(ranked.status):
        return result, summary  # not even the case's own modes admit a plan
    rows, fleet = _plan_rows(case, ranked, distinct)
    margins = (limit - np.maximum(rows, fleet)).min(axis=1)
    # the bound (docstring)
    base = _build(case, study, pl=pl)
    top = _relaxation(base).vertex().bound
    bounds = np.full(len(distinct), np.inf if top is None else float(top))
    covered = 0
    k, o, _, _ = study.shape
    for s in np.argsort(margins, kind="stable"):
        if covered >= 2 * (budget + 1):
            break
        more, names = _HourRows(distinct, [int(s)])(
            base.case if pl is None else pl.expanded, base.opts.columns, base.opts.period_s,
            base.opts.duty,
        )  # fmt: skip
        prog = base.programme
        dev = np.vstack([prog.deviation[: k * o], more, prog.deviation[k * o :]])
        p_s = replace(base, programme=replace(prog, deviation=dev), n_extra=len(names))
        vertex = _relaxation(p_s).vertex()
        if vertex.bound is not None:
            bounds[s] = min(bounds[s], vertex.bound)
        covered += int(weight[s])
    per_listed = np.sort(bounds[of_hour])[::-1]
    upper = float(per_listed[need - 1]) if need >= 1 else float(top or np.inf)
    removed = np.zeros(len(distinct), bool)
    spent = 0
    rounds_removed = 0
    best = result
    for _ in range(SHARE_ROUNDS):
        planless = best.plan.empty or not st.has_solution(best.status)
        if not planless:
            rows, fleet = _plan_rows(case, best, distinct)
            margins = (limit - np.maximum(rows, fleet)).min(axis=1)
        # with a plan, the hours it binds on; without one, the hardest for the case's own plan
        tight = BINDS * float(limit.min())
        binding = [int(s) for s in np.argsort(margins, kind="stable")
                   if not removed[s] and (planless or margins[s] <= tight)]  # fmt: skip
        picked = []
        for s in binding:
            if spent + weight[s] <= budget:
                picked.append(s)
                spent += int(weight[s])
        if not picked:
            break
        removed[picked] = True
        rounds_removed += 1
        again, active, rounds = loop(~removed, getattr(best, "_grid_plan", None))
        summary["rounds"] += rounds
        if again.plan.empty or not st.has_solution(again.status):
            if planless:
                continue  # still no plan: remove more of the hardest hours
            break
        if planless or again.objective >= best.objective:
            best = again
            summary["hours_in_programme"] = len(active)
    value = best.objective
    if value is not None and st.has_solution(best.status) and not best.plan.empty:
        if not np.isfinite(upper) or upper < value * (1 - 1e-7):
            best.notes.append("no bound over the share: the per-hour bounds did not give one")
            best.upper_bound, best.gap, best.status = None, None, st.FEASIBLE
        else:
            best.upper_bound = max(upper, value)
            best.gap = max(0.0, (best.upper_bound - value) / best.upper_bound)
            best.status = st.OPTIMAL if best.gap <= st.MIP_REL_GAP else st.FEASIBLE
    summary |= {
        "share_asked": share,
        "hours_allowed_over": budget,
        "hours_removed": int(weight[removed].sum()),
        "removal_rounds": rounds_removed,
        "bound_hours": covered,
    }
    best.notes.append(
        f"asked safe in at least {100 * share:g} % of the listed hours: the hours that bound "
        f"the plan removed ({int(weight[removed].sum()):,} listed, in {rounds_removed} "
        f"round(s)); the bound is the {need:,}-th largest of per-hour relaxation bounds "
        f"(computed for the {covered:,} hardest listed hours, the case's own for the rest)"
    )
    return best, summary


def _plan_rows(case: Case, result: OptimizeResult, scenarios: Scenarios):
    """The plan's rows in every hour (:func:`hour_rows_hz` of the planned case), computed once
    per result and table (the loop's check, the share's ranking and the hours' table all read
    them: about 1.2 s each at 8 760 hours)."""
    from ..simulate import planned_case

    cached = getattr(result, "_hour_rows", None)
    if cached is not None and cached[0] is scenarios:
        return cached[1], cached[2]
    rows, fleet = hour_rows_hz(planned_case(case, result), scenarios)
    result._hour_rows = (scenarios, rows, fleet)
    return rows, fleet


def _hours_table(
    case: Case, result: OptimizeResult, distinct: Scenarios, of_hour: NDArray, listed: Scenarios
) -> pd.DataFrame:
    """Per listed hour: the plan's least margin left [mHz] (each row's planning limit less its
    deviation), and the row it is on, with its deviation [mHz]."""
    rows, fleet = _plan_rows(case, result, distinct)
    worst = np.maximum(rows, fleet)  # (S_distinct, K * O)
    left = row_limits_hz(case)[None, :] - worst  # the margin left on each row
    r = left.argmin(axis=1)
    names = [(m.name, a) for m in case.modes for a in case.observed_areas]
    per_distinct = pd.DataFrame(
        {
            "deviation_mhz": worst[np.arange(r.size), r] * 1e3,
            "margin_mhz": left.min(axis=1) * 1e3,
            "mode": [names[i][0] for i in r],
            "area": [names[i][1] for i in r],
        }
    )
    out = per_distinct.iloc[of_hour].reset_index(drop=True)
    out.insert(0, "hour", listed.hours)
    return out
