r"""Benchmark of the sweep over operating points: screening throughput, its growth, and planning.

What is measured
----------------
*Screening throughput.* The case is ``make_fleet.fleet_case(30, seed)`` (four areas, three
modes, every area observed, 10 harmonics, 50 mHz), built with
:func:`advisor.case.case_from_dict`, under the envelope rule and again under the line rule
(``data["rule"] = "line"``, whose fleet aggregation is the costly part). The scenarios are
``monte_carlo(case, 8760, seed, damping_sigma=0.3, frequency_sigma=0.05, energy_sigma=0.1)``.

- *vectorised*: :func:`advisor.sweep.sweep_screen` in this process, best of ``--repeats``
  (default 3), gc off, :func:`time.perf_counter`;
- *serial loop*: ``advisor.screen.screen(scenarios.case_at(case, s))`` over ``--loop-scenarios``
  (default 300) scenarios evenly strided over the table, one timed pass. ``screen`` does more
  than the sweep (N* at the fundamental and the resonant floor, danger bands, crossing times,
  tie-line swings), so a *core loop* is timed as well on the same scenarios: per scenario only
  what the sweep computes (``Study``, the coefficients, the rule's per-job deviation and
  :func:`advisor.criterion.fleet_deviation_hz`).

Both are reported in scenarios per second, with the ratios. Before anything is recorded, the
loops must agree with the sweep on every looped scenario, to rel 1e-9: the fleet's worst
deviation (``result.fleet.deviation_mhz`` of the scenario against the maximum of
``screen(...).fleet.deviation_mhz``) and each job's worst deviation (``result.jobs`` rows of the
scenario against the maximum over the job's rows of ``screen(...).jobs.deviation_mhz``); the run
raises otherwise. The sweep is also timed on a ``dask.distributed.LocalCluster`` of
``--workers`` (default 2) single-threaded worker processes, through ``client=``, best of
``--repeats``; the cluster's start-up (and the workers' first imports) is timed apart, and its
tables must equal the in-process ones (``pandas.testing.assert_frame_equal``).

*Growth.* ``sweep_screen`` wall time over jobs (``--growth-jobs``, default 10 30 100) at
``--scenarios`` scenarios and over scenarios (``--growth-scenarios``, default 876 8760 26280)
at 30 jobs, for each rule; best of ``--growth-repeats`` (default 3), but a point stops repeating
once its runs have taken ``--growth-budget`` seconds (default 60). A point equal to the
throughput measurement reuses it. Recorded: the seconds, the exponent between successive
points and the log-log fit (time ~ S^a, ~ J^b), as ``growth()`` of ``bench_optimize.py``.

*Planning over the hours.* ``advisor.sweep.sweep_optimize`` (when the package has it) on
``bench_optimize.fleet_data(30, seed, overload)`` (12 schedule options per job, the request at
3x the limit, so every hour needs a solve) over a Monte Carlo table of ``--opt-hours`` (default
24) rows with the sigmas above, ``time_limit_s=--time-limit``: once in this process (one
worker) and once on the cluster; the two ``hours`` tables must agree on status and objective
(rel 1e-9) and the ``jobs`` tables must be equal. Recorded: wall seconds, seconds per hour, the
speed-up, the solver's own per-hour seconds, and an *extrapolation* (not a measurement) to 8760
hours: seconds per hour x 8760 / workers. Without ``sweep_optimize`` the part is skipped and
recorded as such.

*The sweep's parallel scaling (``--scaling``, issue 16; only this part runs).* The whole
command ``advisor sweep CASE --scenarios TABLE --optimize --format json`` timed as a process
(``time.perf_counter`` around ``subprocess.run``, start to exit; the console script beside this
interpreter, this checkout first on ``PYTHONPATH``, ``--time-limit`` passed on). CASE is
``bench_optimize.fleet_data(30, seed, overload)`` written as YAML; TABLE is the first
``--scaling-hours`` (default :data:`SCALING_HOURS`) rows of the 8 760-hour Monte Carlo table
with the sigmas above, written as Parquet (exact): a stated subset, since every hour of this
fleet needs a solve of seconds. It runs three times: ``--workers 1`` (the command's own process)
and ``--scheduler`` at a fresh ``LocalCluster`` of 1 and then 2 single-threaded worker
processes, whose start-up is timed apart. The speed-up per worker is t1 / (2 t2) over the
1- and 2-worker clusters (issue 16's goal: at least 0.8), and t_in / (2 t2) against the
command's own process. Beside each cluster run: per worker, the seconds its threads ran on a CPU
and waited in the run queue for one (``/proc/<pid>/task/*/schedstat``, read on the worker before
and after the command: waiting is time the machine's other processes took), its busy seconds and
each solve task's compute seconds from the scheduler's task stream (idle workers, or one long
task at the end, show there). Then the command runs once more (``--workers 1``) over all 8 760
hours on the fleet scaled to :data:`YEAR_FIT_OVERLOAD` of the limit, where the request fits in
every hour and nothing is solved: the command's serial part at a full year, which no worker
shares. The three runs' plans
must agree (status and objective per hour to rel 1e-9, every plan row equal), or the command
exits 1 after writing
``benchmarks/results/sweep-scaling.json``. A per-hour extrapolation to 8 760 hours is written
and labelled as one.

How to run
----------
From the repository root, with ``advisor[sweep]`` (dask[distributed], pyarrow) installed::

    python benchmarks/bench_sweep.py
    python benchmarks/bench_sweep.py --quick --out /tmp/sweep-quick.json
    python benchmarks/bench_sweep.py --scaling                   # 48 hours, 1 and 2 workers
    python benchmarks/bench_sweep.py --scaling --scaling-hours 720 --time-limit 60

``--quick`` shrinks every part for a smoke run (876 scenarios, 50 looped, growth over 10 30
jobs and 876 2628 scenarios, 4 planned hours, one repeat); options given with it win. Results
go to ``benchmarks/results/sweep.json`` (``--out``) with the machine facts and the settings.
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
import yaml
from bench_optimize import advisor_command, fleet_data, git_commit, process_env
from machine import machine_facts
from make_fleet import fleet_case

import advisor.sweep
from advisor.case import Case, case_from_dict
from advisor.coefficients import Study
from advisor.criterion import fleet_deviation_hz, rule_deviation_per_gpu_hz
from advisor.scenarios import Scenarios, monte_carlo
from advisor.screen import screen
from advisor.sweep import sweep_screen

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "sweep.json"
#: Results of ``--scaling`` (issue 16's sweep at 1 and 2 workers) and its default hours.
SCALING_OUT = Path(__file__).resolve().parent / "results" / "sweep-scaling.json"
SCALING_HOURS = 48
#: The request's worst row, as a multiple of the limit, of the fleet that fits in every hour.
YEAR_FIT_OVERLOAD = 0.2
#: Spread of the Monte Carlo scenarios (lognormal sigmas about the case's values).
SIGMAS = {"damping_sigma": 0.3, "frequency_sigma": 0.05, "energy_sigma": 0.1}
#: Jobs of the throughput case, of the scenario-growth series and of the planned fleet.
JOBS = 30
#: Hours of a year, for the extrapolation of the planning time.
YEAR_HOURS = 8760
#: Agreement of the loops with the sweep, and of the two planning runs (relative).
RTOL = 1e-9
DEFAULTS = {
    "scenarios": 8760,
    "loop_scenarios": 300,
    "repeats": 3,
    "growth_jobs": [10, 30, 100],
    "growth_scenarios": [876, 8760, 26280],
    "growth_repeats": 3,
    "opt_hours": 24,
}
QUICK = {
    "scenarios": 876,
    "loop_scenarios": 50,
    "repeats": 1,
    "growth_jobs": [10, 30],
    "growth_scenarios": [876, 2628],
    "growth_repeats": 1,
    "opt_hours": 4,
}


def log(msg: str) -> None:
    """Progress, on stderr."""
    print(msg, file=sys.stderr, flush=True)


# ---- timing -----------------------------------------------------------------------------------
def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """One call of ``fn`` with gc off: (seconds, result)."""
    gc.collect()
    gc.disable()
    try:
        start = time.perf_counter()
        out = fn()
        seconds = time.perf_counter() - start
    finally:
        gc.enable()
    return seconds, out


def best_of(
    fn: Callable[[], Any], repeats: int, budget_s: float = math.inf
) -> tuple[list[float], Any]:
    """Up to ``repeats`` calls (at least one; no new one once ``budget_s`` is spent): the
    seconds of each and the last result."""
    times: list[float] = []
    out = None
    for _ in range(repeats):
        seconds, out = timed(fn)
        times.append(seconds)
        if sum(times) >= budget_s:
            break
    return times, out


# ---- the cases --------------------------------------------------------------------------------
def screen_case(n_jobs: int, rule: str, seed: int) -> Case:
    """make_fleet's fleet of ``n_jobs`` under ``rule``."""
    data = fleet_case(n_jobs, seed=seed)
    data["rule"] = rule
    data["name"] = f"{data['name']}, {rule} rule"
    return case_from_dict(data)


def scenarios_for(case: Case, draws: int, seed: int) -> Scenarios:
    """The Monte Carlo table of the benchmark."""
    return monte_carlo(case, draws, seed=seed, **SIGMAS)


# ---- the serial references --------------------------------------------------------------------
def screen_core(case: Case) -> tuple[np.ndarray, float]:
    """What the sweep computes for one operating point, through the screening core alone:
    each job's worst deviation and the fleet's [mHz]."""
    study = Study.from_case(case)
    fl, grid = study.fleet, study.grid
    f_hz, c = study.coefficients()  # (K, O, J, N)
    per_job = rule_deviation_per_gpu_hz(c, study.rule) * fl.n_gpu  # (K, O, J)
    fleet = fleet_deviation_hz(
        f_hz, c, fl.n_gpu, study.rule, coincidence_hz=grid.damping_ratio * grid.frequency_hz
    )
    return per_job.max(axis=(0, 1)) * 1e3, float(fleet.max()) * 1e3


def loop_screen(case: Case, scenarios: Scenarios, picks: np.ndarray, names: list[str]):
    """``screen(scenarios.case_at(case, s))`` for s in ``picks``: per-job and fleet worst [mHz]."""
    per_job = np.empty((picks.size, len(names)))
    fleet = np.empty(picks.size)
    for i, s in enumerate(picks):
        res = screen(scenarios.case_at(case, int(s)))
        worst = res.jobs.groupby("job", sort=False)["deviation_mhz"].max()
        per_job[i] = worst.reindex(names).to_numpy()
        fleet[i] = float(res.fleet["deviation_mhz"].max())
    return per_job, fleet


def loop_core(case: Case, scenarios: Scenarios, picks: np.ndarray, n_jobs: int):
    """:func:`screen_core` of ``scenarios.case_at(case, s)`` for s in ``picks``."""
    per_job = np.empty((picks.size, n_jobs))
    fleet = np.empty(picks.size)
    for i, s in enumerate(picks):
        per_job[i], fleet[i] = screen_core(scenarios.case_at(case, int(s)))
    return per_job, fleet


def max_rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b| / max(|a|, |b|) (0 where both are 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.abs(a), np.abs(b))
    diff = np.abs(a - b)
    rel = np.divide(diff, scale, out=np.zeros_like(diff), where=scale > 0)
    return float(rel.max()) if rel.size else 0.0


def check_loop(
    what: str, result: Any, picks: np.ndarray, per_job: np.ndarray, fleet: np.ndarray, j: int
) -> dict[str, float]:
    """The sweep's per-job and fleet worst deviations against a loop's; raise if they differ."""
    sweep_fleet = result.fleet["deviation_mhz"].to_numpy()[picks]
    sweep_jobs = result.jobs["deviation_mhz"].to_numpy().reshape(-1, j)[picks]
    names = result.jobs["job"].to_numpy()[:j]
    if not (result.jobs["job"].to_numpy().reshape(-1, j) == names).all():
        msg = "sweep_screen's jobs table is not ordered scenario by scenario, job by job"
        raise AssertionError(msg)
    rel_fleet, rel_jobs = max_rel(sweep_fleet, fleet), max_rel(sweep_jobs, per_job)
    if not (rel_fleet <= RTOL and rel_jobs <= RTOL):
        bad = np.flatnonzero(
            np.abs(sweep_fleet - fleet) > RTOL * np.maximum(np.abs(sweep_fleet), np.abs(fleet))
        )
        msg = (
            f"{what} and sweep_screen disagree: fleet rel {rel_fleet:.3g}, jobs rel "
            f"{rel_jobs:.3g} (tolerance {RTOL:g}); fleet differs at scenarios "
            f"{picks[bad][:10].tolist()}"
        )
        raise AssertionError(msg)
    return {"fleet_max_rel": rel_fleet, "jobs_max_rel": rel_jobs}


def assert_same_sweep(a: Any, b: Any) -> None:
    """The cluster's tables equal the in-process ones."""
    for name in ("jobs", "fleet", "summary"):
        pd.testing.assert_frame_equal(getattr(a, name), getattr(b, name), check_exact=True)


# ---- the cluster ------------------------------------------------------------------------------
def _warm() -> str:
    """Imports a worker needs, done before anything is timed."""
    import advisor.optimizer
    import advisor.sweep

    return advisor.__version__


class Cluster:
    """A LocalCluster and its client, started on first use and timed."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.client = None
        self.cluster = None
        self.facts: dict[str, Any] = {}

    def get(self):
        """The client (starting the cluster the first time)."""
        if self.client is None:
            from dask.distributed import Client, LocalCluster

            log(f"starting a LocalCluster of {self.workers} worker processes")
            start = time.perf_counter()
            self.cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",
            )
            self.client = Client(self.cluster)
            self.client.wait_for_workers(self.workers)
            started = time.perf_counter() - start
            start = time.perf_counter()
            self.client.run(_warm)
            warm = time.perf_counter() - start
            self.facts = {
                "workers": self.workers,
                "threads_per_worker": 1,
                "processes": True,
                "startup_s": started,
                "worker_imports_s": warm,
            }
        return self.client

    def close(self) -> None:
        """Stop the client and the cluster."""
        if self.client is not None:
            self.client.close()
            self.cluster.close()
            self.client = self.cluster = None


# ---- part 1: throughput -----------------------------------------------------------------------
def bench_throughput(rule: str, args: argparse.Namespace) -> tuple[dict[str, Any], tuple]:
    """The vectorised sweep and the serial loops on one rule, in this process; also the case,
    scenarios and result, for the cluster's run."""
    case = screen_case(JOBS, rule, args.seed)
    sc = scenarios_for(case, args.scenarios, args.seed)
    j = len(case.jobs)
    n_blocks = len(advisor.sweep.blocks(case, sc))
    log(f"[{rule}] sweep_screen: {len(sc)} scenarios x {j} jobs ({n_blocks} blocks)")
    times, result = best_of(lambda: sweep_screen(case, sc), args.repeats)
    sweep_s = min(times)

    picks = np.unique(np.linspace(0, len(sc) - 1, min(args.loop_scenarios, len(sc))).astype(int))
    names = list(result.jobs["job"].to_numpy()[:j])
    log(f"[{rule}] serial loop of screen(case_at): {picks.size} scenarios")
    loop_s, (loop_jobs, loop_fleet) = timed(lambda: loop_screen(case, sc, picks, names))
    log(f"[{rule}] serial loop of the screening core: {picks.size} scenarios")
    core_s, (core_jobs, core_fleet) = timed(lambda: loop_core(case, sc, picks, j))
    agree_screen = check_loop("screen(case_at)", result, picks, loop_jobs, loop_fleet, j)
    agree_core = check_loop("the core loop", result, picks, core_jobs, core_fleet, j)

    rate = len(sc) / sweep_s
    loop_rate = picks.size / loop_s
    core_rate = picks.size / core_s
    out: dict[str, Any] = {
        "rule": rule,
        "jobs": j,
        "scenarios": len(sc),
        "blocks": n_blocks,
        "vectorised": {
            "seconds_best": sweep_s,
            "seconds_all": times,
            "scenarios_per_s": rate,
        },
        "loop_screen": {
            "what": "advisor.screen.screen(scenarios.case_at(case, s)), one pass",
            "scenarios": int(picks.size),
            "seconds": loop_s,
            "scenarios_per_s": loop_rate,
            "speedup_of_vectorised": rate / loop_rate,
            "agreement": agree_screen,
        },
        "loop_core": {
            "what": "per scenario: case_at, Study, coefficients, rule per job, fleet_deviation_hz",
            "scenarios": int(picks.size),
            "seconds": core_s,
            "scenarios_per_s": core_rate,
            "speedup_of_vectorised": rate / core_rate,
            "agreement": agree_core,
        },
        "violations": {
            "hours_fleet_unsafe": int((result.fleet["verdict"] == "unsafe").sum()),
            "job_hours_unsafe": int((result.jobs["verdict"] == "unsafe").sum()),
        },
    }
    return out, (case, sc, result)


def bench_cluster_screen(
    out: dict[str, Any], state: tuple, args: argparse.Namespace, cluster: Cluster
) -> None:
    """The same sweep on the cluster, into ``out["cluster"]``; its tables must equal ours."""
    case, sc, result = state
    client = cluster.get()
    log(f"[{out['rule']}] sweep_screen on the cluster ({cluster.workers} workers)")
    times, cres = best_of(lambda: sweep_screen(case, sc, client=client), args.repeats)
    assert_same_sweep(result, cres)
    best = min(times)
    out["cluster"] = {
        "workers": cluster.workers,
        "seconds_best": best,
        "seconds_all": times,
        "scenarios_per_s": len(sc) / best,
        "speedup_over_in_process": out["vectorised"]["seconds_best"] / best,
        "tables_equal_in_process": True,
    }


# ---- part 2: growth ---------------------------------------------------------------------------
def growth(points: Sequence[dict[str, Any]], key: str) -> dict[str, Any]:
    """Exponent a of seconds ~ x^a, x = ``key``: between successive points, and fitted."""
    xs = np.array([p[key] for p in points], dtype=float)
    ts = np.array([p["seconds"] for p in points], dtype=float)
    steps = [
        {
            f"from_{key}": int(xs[i]),
            f"to_{key}": int(xs[i + 1]),
            "time_ratio": float(ts[i + 1] / ts[i]),
            "exponent": float(np.log(ts[i + 1] / ts[i]) / np.log(xs[i + 1] / xs[i])),
        }
        for i in range(xs.size - 1)
        if xs[i + 1] != xs[i]
    ]
    fit = None
    if np.unique(xs).size >= 2:
        fit = float(np.polyfit(np.log(xs), np.log(ts), 1)[0])
    return {"steps": steps, "fitted_exponent": fit}


def bench_growth(
    rule: str, args: argparse.Namespace, known: dict[tuple[int, int], list[float]]
) -> dict[str, Any]:
    """sweep_screen's wall time over jobs and over scenarios, for one rule."""

    def point(n_jobs: int, draws: int) -> dict[str, Any]:
        if (n_jobs, draws) in known:
            times, shared = known[(n_jobs, draws)], True
        else:
            case = screen_case(n_jobs, rule, args.seed)
            sc = scenarios_for(case, draws, args.seed)
            log(f"[{rule}] growth: {draws} scenarios x {n_jobs} jobs")
            times, _ = best_of(
                lambda: sweep_screen(case, sc), args.growth_repeats, args.growth_budget
            )
            shared = False
            known[(n_jobs, draws)] = times
        return {
            "jobs": n_jobs,
            "scenarios": draws,
            "seconds": min(times),
            "seconds_all": times,
            "from_throughput_run": shared,
            "us_per_scenario_job": min(times) / (draws * n_jobs) * 1e6,
        }

    by_jobs = [point(n, args.scenarios) for n in sorted(set(args.growth_jobs))]
    by_scen = [point(JOBS, s) for s in sorted(set(args.growth_scenarios))]
    return {
        "rule": rule,
        "over_jobs": {"scenarios": args.scenarios, "points": by_jobs, **growth(by_jobs, "jobs")},
        "over_scenarios": {"jobs": JOBS, "points": by_scen, **growth(by_scen, "scenarios")},
    }


# ---- part 3: planning over the hours ----------------------------------------------------------
def _same_objective(a: Any, b: Any) -> bool:
    missing_a = a is None or (isinstance(a, float) and math.isnan(a))
    missing_b = b is None or (isinstance(b, float) and math.isnan(b))
    if missing_a or missing_b:
        return missing_a and missing_b
    return math.isclose(float(a), float(b), rel_tol=RTOL, abs_tol=0.0)


def check_plans(one: Any, two: Any) -> None:
    """The in-process and the cluster's plans agree; raise otherwise."""
    ha, hb = one.hours.reset_index(drop=True), two.hours.reset_index(drop=True)
    if len(ha) != len(hb) or not (ha["hour"].to_numpy() == hb["hour"].to_numpy()).all():
        msg = "the two runs' hours tables do not have the same hours"
        raise AssertionError(msg)
    bad = [
        (h, sa, sb, oa, ob)
        for h, sa, sb, oa, ob in zip(
            ha["hour"], ha["status"], hb["status"], ha["objective"], hb["objective"], strict=True
        )
        if sa != sb or not _same_objective(oa, ob)
    ]
    if bad:
        rows = "; ".join(f"hour {h}: {sa} {oa!r} vs {sb} {ob!r}" for h, sa, sb, oa, ob in bad[:10])
        limited = sum(1 for _, sa, sb, _, _ in bad if sa != "optimal" or sb != "optimal")
        msg = (
            f"in-process and cluster plans differ in {len(bad)} hours ({limited} of them not "
            f"proven optimal in one of the runs, so perhaps cut by the time limit): {rows}"
        )
        raise AssertionError(msg)
    pd.testing.assert_frame_equal(
        one.jobs.reset_index(drop=True), two.jobs.reset_index(drop=True), check_exact=True
    )


def plan_facts(plans: Any, wall: float) -> dict[str, Any]:
    """Wall time and what the hours table says about one run."""
    h = plans.hours
    n = len(h)
    solved = h["solved"].astype(bool)
    return {
        "wall_seconds": wall,
        "seconds_per_hour": wall / n,
        "status_counts": {str(k): int(v) for k, v in h["status"].value_counts().items()},
        "hours_solved": int(solved.sum()),
        "hours_request_fits": int((~solved).sum()),
        "solver_seconds_sum": float(h["seconds"].sum()),
        "solver_seconds_per_solved_hour": {
            "mean": float(h.loc[solved, "seconds"].mean()) if solved.any() else None,
            "median": float(h.loc[solved, "seconds"].median()) if solved.any() else None,
            "max": float(h.loc[solved, "seconds"].max()) if solved.any() else None,
        },
        "value_share": {
            "mean": float(h["value_share"].mean()),
            "min": float(h["value_share"].min()),
        },
        "max_gap": float(np.nanmax(h["gap"].to_numpy(dtype=float))) if n else None,
        "job_rows_changed": int(plans.jobs["changed"].astype(bool).sum()),
        "hours_failed": len(getattr(plans, "failed", [])),
    }


def bench_optimize_hours(args: argparse.Namespace) -> tuple[dict[str, Any], tuple | None]:
    """sweep_optimize in this process (one worker); also the case, scenarios and plans."""
    sweep_optimize = getattr(advisor.sweep, "sweep_optimize", None)
    if sweep_optimize is None:
        log("optimisation: advisor.sweep has no sweep_optimize yet; part skipped")
        return {"skipped": "sweep_optimize not available"}, None
    data = fleet_data(JOBS, args.seed, args.overload)
    case = case_from_dict(data)
    sc = scenarios_for(case, args.opt_hours, args.seed)
    log(f"optimisation: sweep_optimize over {len(sc)} hours x {len(case.jobs)} jobs, in process")
    wall, one = timed(lambda: sweep_optimize(case, sc, time_limit_s=args.time_limit))
    out: dict[str, Any] = {
        "case": data["name"],
        "jobs": len(case.jobs),
        "options_per_job": 1 + len(data["jobs"][0]["schedule"]["options"]),
        "overload": args.overload,
        "hours": len(sc),
        "time_limit_s": args.time_limit,
        "timer": "time.perf_counter around one sweep_optimize call, gc off",
        "one_worker": plan_facts(one, wall),
        "extrapolated_to_8760_hours": {
            "note": "EXTRAPOLATED, not measured: seconds per hour x 8760 / workers",
            "one_worker_s": wall / len(sc) * YEAR_HOURS,
        },
    }
    return out, (case, sc, one)


def bench_cluster_optimize(
    out: dict[str, Any], state: tuple, args: argparse.Namespace, cluster: Cluster
) -> None:
    """sweep_optimize on the cluster, into ``out``; its plans must agree with the one worker's."""
    case, sc, one = state
    client = cluster.get()
    log(f"optimisation: sweep_optimize on the cluster ({cluster.workers} workers)")
    wall, two = timed(
        lambda: advisor.sweep.sweep_optimize(case, sc, client=client, time_limit_s=args.time_limit)
    )
    wall1 = out["one_worker"]["wall_seconds"]
    w = cluster.workers
    out["cluster"] = {
        "workers": w,
        **plan_facts(two, wall),
        "speedup_over_one_worker": wall1 / wall,
    }
    e = out["extrapolated_to_8760_hours"]
    e[f"{w}_workers_ideal_s"] = wall1 / len(sc) * YEAR_HOURS / w
    e[f"{w}_workers_at_measured_rate_s"] = wall / len(sc) * YEAR_HOURS
    try:
        check_plans(one, two)
    except AssertionError as err:  # the numbers are kept, marked, and the run fails
        out["cluster"]["plans_agree_with_one_worker"] = False
        out["cluster"]["disagreement"] = str(err)
        raise
    out["cluster"]["plans_agree_with_one_worker"] = True


# ---- part 4: the sweep's parallel scaling, as issue 16 measures it ------------------------------
def scaling_inputs(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """The case file and the scenario table of the scaling runs: ``fleet_data(30)`` as YAML and
    the first ``--scaling-hours`` rows of the 8 760-hour Monte Carlo table, as Parquet (exact)."""
    data = fleet_data(JOBS, args.seed, args.overload)
    case = case_from_dict(data)
    year = scenarios_for(case, YEAR_HOURS, args.seed)
    rows = slice(0, min(args.scaling_hours, YEAR_HOURS))
    sub = Scenarios(
        year.hours[rows],
        year.frequency_hz[rows],
        year.damping_ratio[rows],
        year.kinetic_energy_j[rows],
        year.mode_names,
        year.area_names,
        year.source,
    )
    case_path = folder / "fleet30.yaml"
    case_path.write_text(yaml.safe_dump(data, sort_keys=False, width=100), encoding="utf-8")
    table_path = folder / f"hours{len(sub)}.parquet"
    sub.to_frame().to_parquet(table_path, index=False)
    fits = advisor.sweep.request_fits(case, sub)
    return {
        "case": case,
        "data": data,
        "case_path": case_path,
        "table_path": table_path,
        "hours": len(sub),
        "hours_to_solve": int((~fits).sum()),
    }


def year_fitting(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """The command over all 8 760 hours of the table on a fleet whose request fits in every
    hour (``fleet_data(30)`` scaled to :data:`YEAR_FIT_OVERLOAD` of the limit): no solve, so
    this is the command's serial part at a full year (screen, fits, the plans' tables, JSON)."""
    data = fleet_data(JOBS, args.seed, YEAR_FIT_OVERLOAD)
    case = case_from_dict(data)
    year = scenarios_for(case, YEAR_HOURS, args.seed)
    inputs = {"case_path": folder / "fleet30-fits.yaml", "table_path": folder / "year.parquet"}
    inputs["case_path"].write_text(yaml.safe_dump(data, sort_keys=False, width=100), "utf-8")
    year.to_frame().to_parquet(inputs["table_path"], index=False)
    fits = advisor.sweep.request_fits(case, year)
    run = run_sweep_command(inputs, args, ["--workers", "1"])
    return {
        "what": f"{YEAR_HOURS} hours, the request at {YEAR_FIT_OVERLOAD} x the limit in the case",
        "hours_request_fits": int(fits.sum()),
        "hours_solved": int(run["hours"]["solved"].astype(bool).sum()),
        **{k: v for k, v in run.items() if k not in ("hours", "jobs")},
    }


def _worker_schedstat() -> tuple[int, float, float]:
    """This worker's pid and, over its threads, seconds on a CPU and waiting for one
    (``/proc/<pid>/task/*/schedstat``: run and run-queue wait, ns); NaN off Linux."""
    pid = os.getpid()
    run = wait = 0
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            fields = (task / "schedstat").read_text().split()
            run, wait = run + int(fields[0]), wait + int(fields[1])
    except OSError:
        return pid, math.nan, math.nan
    return pid, run * 1e-9, wait * 1e-9


def run_sweep_command(inputs: dict[str, Any], args: argparse.Namespace,
                      where: list[str]) -> dict[str, Any]:  # fmt: skip
    """Time ``advisor sweep CASE --scenarios TABLE --optimize --format json`` as a process."""
    argv = [*advisor_command(), "sweep", str(inputs["case_path"]), "--scenarios",
            str(inputs["table_path"]), "--optimize", "--format", "json", *where]  # fmt: skip
    if args.time_limit is not None:
        argv += ["--time-limit", f"{args.time_limit:g}"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = list(os.getloadavg())
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=process_env(), check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        msg = f"{' '.join(argv)} exited {done.returncode}:\n{done.stderr[-4000:]}"
        raise RuntimeError(msg)
    out = json.loads(done.stdout)
    return {
        "command": " ".join([Path(argv[0]).name, *argv[1:]]),
        "wall_seconds": wall,
        "command_cpu_seconds": (after.ru_utime - before.ru_utime)
        + (after.ru_stime - before.ru_stime),
        "load_average_before": load,
        "load_average_after": list(os.getloadavg()),
        "hours": pd.DataFrame(out["plans"]["hours"]),
        "jobs": pd.DataFrame(out["plans"]["jobs"]),
        "failed": out["failed"],
    }


def task_stream_facts(client: Any, since: float) -> dict[str, Any]:
    """What the scheduler's task stream says about the solves since ``since`` (epoch seconds):
    per task its compute seconds, per worker its busy seconds."""
    try:
        stream = client.get_task_stream(start=since)
    except Exception as err:  # no task stream on this scheduler
        return {"unavailable": f"{type(err).__name__}: {err}"}
    busy: dict[str, float] = {}
    solves = []
    for t in stream:
        compute = [s for s in t.get("startstops", []) if s.get("action") == "compute"]
        seconds = sum(s["stop"] - s["start"] for s in compute)
        busy[t["worker"]] = busy.get(t["worker"], 0.0) + seconds
        if "_plan_hour" in str(t.get("key")):
            solves.append(seconds)
    solves_arr = np.array(solves, dtype=float)
    return {
        "tasks": len(stream),
        "plan_tasks": len(solves),
        "plan_task_seconds": {
            "sum": float(solves_arr.sum()),
            "median": float(np.median(solves_arr)) if solves else None,
            "max": float(solves_arr.max()) if solves else None,
        },
        "worker_busy_seconds": sorted(busy.values(), reverse=True),
    }


def scaling_on_cluster(inputs: dict[str, Any], args: argparse.Namespace,
                       workers: int) -> dict[str, Any]:  # fmt: skip
    """The command on a fresh LocalCluster of ``workers`` single-threaded processes (``--scheduler``
    its address): the cluster's start-up apart, the command's wall time, and per worker its CPU
    and run-queue seconds during the command (``/proc``) and its busy seconds (task stream)."""
    from dask.distributed import Client, LocalCluster

    start = time.perf_counter()
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,  # fmt: skip
        Client(cluster) as client,
    ):
        client.wait_for_workers(workers)
        started = time.perf_counter() - start
        client.get_task_stream(start=time.time())  # installs the scheduler's task stream
        since = time.time()
        before = client.run(_worker_schedstat)
        run = run_sweep_command(inputs, args, ["--scheduler", cluster.scheduler_address])
        after = client.run(_worker_schedstat)
        stream = task_stream_facts(client, since)
    per_worker = []
    for addr, (pid, cpu1, wait1) in after.items():
        pid0, cpu0, wait0 = before.get(addr, (None, math.nan, math.nan))
        same = pid0 == pid
        per_worker.append(
            {
                "cpu_seconds": cpu1 - cpu0 if same else None,
                "run_queue_wait_seconds": wait1 - wait0 if same else None,
            }
        )
    return {"workers": workers, "cluster_startup_seconds": started, **run,
            "per_worker": per_worker, "task_stream": stream}  # fmt: skip


def plan_tables_agree(a: dict[str, Any], b: dict[str, Any]) -> str | None:
    """None when two runs' plans agree (status and objective per hour to ``RTOL``, every plan
    row equal), else what differs."""
    try:
        check_plans(SimpleNamespace(hours=a["hours"], jobs=a["jobs"]),
                    SimpleNamespace(hours=b["hours"], jobs=b["jobs"]))  # fmt: skip
    except AssertionError as err:
        return str(err)[:2000]
    return None


def bench_scaling(args: argparse.Namespace) -> dict[str, Any]:
    """``advisor sweep --optimize`` over the hours in this process (``--workers 1``) and on
    LocalClusters of 1 and 2 workers; speed-up per worker t1 / (2 t2)."""
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        inputs = scaling_inputs(args, Path(tmp))
        log(f"scaling: advisor sweep --optimize over {inputs['hours']} hours x {JOBS} jobs "
            f"({inputs['hours_to_solve']} to solve)")  # fmt: skip
        runs: dict[str, dict[str, Any]] = {}
        log("scaling: --workers 1 (in the command's process)")
        runs["in_process"] = run_sweep_command(inputs, args, ["--workers", "1"])
        for w in (1, 2):
            log(f"scaling: a LocalCluster of {w} worker(s) through --scheduler")
            runs[f"cluster_{w}"] = scaling_on_cluster(inputs, args, w)
        log(f"scaling: {YEAR_HOURS} hours where the request fits (the serial part), --workers 1")
        year = year_fitting(args, Path(tmp))
    disagreements = {
        name: plan_tables_agree(runs["in_process"], run)
        for name, run in runs.items()
        if name != "in_process"
    }
    t_in, t1, t2 = (runs[k]["wall_seconds"] for k in ("in_process", "cluster_1", "cluster_2"))
    hours = runs["in_process"]["hours"]
    solved = hours["solved"].astype(bool)
    facts = {
        name: {k: v for k, v in run.items() if k not in ("hours", "jobs")}
        | {"solver_seconds_sum": float(run["hours"]["seconds"].sum())}
        for name, run in runs.items()
    }
    return {
        "what": "advisor sweep CASE --scenarios TABLE --optimize --format json, as a process",
        "case": inputs["data"]["name"],
        "jobs": JOBS,
        "options_per_job": 1 + len(inputs["data"]["jobs"][0]["schedule"]["options"]),
        "overload": args.overload,
        "hours": inputs["hours"],
        "hours_of_year_table": YEAR_HOURS,
        "subset": f"the first {inputs['hours']} rows of the {YEAR_HOURS}-hour Monte Carlo table",
        "hours_solved": int(solved.sum()),
        "time_limit_s": args.time_limit,
        "status_counts": {str(k): int(v) for k, v in hours["status"].value_counts().items()},
        "runs": facts,
        "speedup_per_worker": t1 / (2 * t2),
        "speedup_per_worker_over_in_process": t_in / (2 * t2),
        "goal_speedup_per_worker": 0.8,
        "plans_agree": {k: v is None for k, v in disagreements.items()},
        "disagreements": {k: v for k, v in disagreements.items() if v is not None},
        "year_request_fits": year,
        "extrapolated_to_8760_hours": {
            "note": "EXTRAPOLATED, not measured: wall seconds x 8760 / hours",
            "cluster_1_s": t1 * YEAR_HOURS / inputs["hours"],
            "cluster_2_s": t2 * YEAR_HOURS / inputs["hours"],
        },
    }


def scaling_diagnosis(s: dict[str, Any]) -> dict[str, Any]:
    r"""Why the speed-up per worker is what it is, from the measured seconds of the cluster runs.

    With w workers, wall time :math:`t_w`, the workers' CPU seconds :math:`W_w` (the work, from
    ``/proc``) and their busy seconds :math:`B_w` (a task running, from the task stream):
    the *utilisation* :math:`u_w = B_w / (w\, t_w)` (below 1: a worker sat idle, waiting for
    tasks: start-up, imports, the serial screen, the last long task) and the *CPU share*
    :math:`c_w = W_w / B_w` (the share of a CPU a busy worker got: below 1, the machine's other
    processes or the worker's own threads took the rest). Since :math:`t_w = W_w / (w u_w c_w)`
    exactly,

    .. math::

        \frac{t_1}{2 t_2} = \frac{W_1}{W_2} \cdot \frac{u_2}{u_1} \cdot \frac{c_2}{c_1}.

    The first two factors are the sweep's (work per solve, and idle workers); the last is the
    machine's (with other processes busy, two workers share what one would get).
    ``code_speedup_per_worker`` is the product of the first two: the speed-up per worker on a
    machine that gives each busy worker the same share of a CPU at 1 and at 2 workers.
    """
    out: dict[str, Any] = {}
    for name in ("cluster_1", "cluster_2"):
        run = s["runs"][name]
        w, wall = run["workers"], run["wall_seconds"]
        cpu = sum(x["cpu_seconds"] for x in run["per_worker"] if x["cpu_seconds"] is not None)
        busy = sum(run["task_stream"].get("worker_busy_seconds", []))
        out[name] = {
            "workers_cpu_seconds": cpu,
            "workers_busy_seconds": busy,
            "utilisation": busy / (w * wall),
            "cpu_share_when_busy": cpu / busy if busy > 0 else None,
        }
    one, two = out["cluster_1"], out["cluster_2"]
    work = one["workers_cpu_seconds"] / two["workers_cpu_seconds"]
    idle = two["utilisation"] / one["utilisation"]
    machine = None
    if one["cpu_share_when_busy"] and two["cpu_share_when_busy"]:
        machine = two["cpu_share_when_busy"] / one["cpu_share_when_busy"]
    out.update(
        {
            "work_ratio_1_over_2": work,
            "utilisation_ratio_2_over_1": idle,
            "cpu_share_ratio_2_over_1": machine,
            "code_speedup_per_worker": work * idle,
            "product_check": None if machine is None else work * idle * machine,
        }
    )
    return out


def scaling_summary(s: dict[str, Any]) -> str:
    """A few lines for a person about the scaling part."""
    lines = [f"scaling: {s['subset']}, {s['hours_solved']} solved, {s['status_counts']}"]
    for name, run in s["runs"].items():
        extra = ""
        if "per_worker" in run:
            cpu = [w["cpu_seconds"] for w in run["per_worker"]]
            wait = [w["run_queue_wait_seconds"] for w in run["per_worker"]]
            extra = (
                f"; start-up {run['cluster_startup_seconds']:.1f} s apart; workers' CPU "
                f"{', '.join(f'{c:.1f}' for c in cpu if c is not None)} s, its threads "
                "waiting for a CPU (summed) "
                f"{', '.join(f'{c:.1f}' for c in wait if c is not None)} s"
            )
        lines.append(
            f"  {name:<10} {run['wall_seconds']:8.1f} s (solver seconds summed "
            f"{run['solver_seconds_sum']:.1f}){extra}"
        )
    lines.append(
        f"  speed-up per worker t1/(2 t2) = {s['speedup_per_worker']:.3f} (goal >= 0.8); over "
        f"the in-process run {s['speedup_per_worker_over_in_process']:.3f}; plans agree "
        f"{s['plans_agree']}"
    )
    y = s.get("year_request_fits")
    if y:
        lines.append(
            f"  {y['what']}: {y['hours_request_fits']} fit, {y['hours_solved']} solved; the "
            f"command {y['wall_seconds']:.1f} s ({y['command_cpu_seconds']:.1f} CPU s)"
        )
    d = s.get("diagnosis")
    if d:
        one, two = d["cluster_1"], d["cluster_2"]
        lines.append(
            f"  workers' CPU s {one['workers_cpu_seconds']:.1f} at 1 worker, "
            f"{two['workers_cpu_seconds']:.1f} at 2; busy {one['utilisation']:.3f} and "
            f"{two['utilisation']:.3f} of the wall time; a busy worker got "
            f"{one['cpu_share_when_busy']:.3f} and {two['cpu_share_when_busy']:.3f} of a CPU"
        )
        lines.append(
            f"  = work {d['work_ratio_1_over_2']:.3f} x utilisation "
            f"{d['utilisation_ratio_2_over_1']:.3f} x CPU share {d['cpu_share_ratio_2_over_1']:.3f}"
            f"; the sweep's own speed-up per worker {d['code_speedup_per_worker']:.3f}"
        )
    return "\n".join(lines)


# ---- reporting --------------------------------------------------------------------------------
def summary(result: dict[str, Any]) -> str:
    """A few lines for a person."""
    lines = []
    for t in result["throughput"]:
        v, ls, lc = t["vectorised"], t["loop_screen"], t["loop_core"]
        lines.append(
            f"{t['rule']:<8} {t['scenarios']} scenarios x {t['jobs']} jobs: sweep "
            f"{v['seconds_best']:.3f} s = {v['scenarios_per_s']:,.0f} scen/s; "
            f"loop screen {ls['scenarios_per_s']:,.1f} scen/s "
            f"(x{ls['speedup_of_vectorised']:.1f}); "
            f"loop core {lc['scenarios_per_s']:,.1f} scen/s (x{lc['speedup_of_vectorised']:.1f})"
        )
        if "cluster" in t:
            c = t["cluster"]
            lines.append(
                f"{'':<8} cluster of {c['workers']}: {c['seconds_best']:.3f} s = "
                f"{c['scenarios_per_s']:,.0f} scen/s (x{c['speedup_over_in_process']:.2f} "
                "over in-process), tables equal"
            )
    if result.get("cluster"):
        c = result["cluster"]
        lines.append(
            f"cluster start-up {c['startup_s']:.2f} s, worker imports {c['worker_imports_s']:.2f} s"
        )
    for g in result["growth"]:
        for series, key in (("over_jobs", "jobs"), ("over_scenarios", "scenarios")):
            s = g[series]
            pts = ", ".join(f"{p[key]}: {p['seconds']:.3g} s" for p in s["points"])
            fit = s["fitted_exponent"]
            fit_s = "-" if fit is None else f"{fit:.2f}"
            lines.append(f"{g['rule']:<8} growth {key}: {pts}; time ~ {key}^{fit_s}")
    opt = result["optimisation"]
    if "skipped" in opt:
        lines.append(f"optimisation: skipped ({opt['skipped']})")
    elif "one_worker" in opt:
        o = opt["one_worker"]
        lines.append(
            f"optimisation, {opt['hours']} hours x {opt['jobs']} jobs: 1 worker "
            f"{o['wall_seconds']:.1f} s ({o['seconds_per_hour']:.2f} s/hour, "
            f"{o['hours_solved']} solved, {o['status_counts']})"
        )
        if "cluster" in opt:
            c = opt["cluster"]
            lines.append(
                f"              {c['workers']} workers {c['wall_seconds']:.1f} s "
                f"({c['seconds_per_hour']:.2f} s/hour, x{c['speedup_over_one_worker']:.2f}), "
                "plans agree"
            )
        e = opt["extrapolated_to_8760_hours"]
        rest = ", ".join(
            f"{k.removesuffix('_s').replace('_', ' ')} {v / 3600:.1f} h"
            for k, v in e.items()
            if k != "note"
        )
        lines.append(f"              extrapolated (not measured) to 8760 hours: {rest}")
    return "\n".join(lines)


def versions() -> dict[str, str | None]:
    """Versions of the packages the sweep leans on, beyond machine_facts'."""
    out = {}
    for dist in ("pandas", "dask", "distributed", "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def write(path: Path, result: dict[str, Any]) -> None:
    """The JSON file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")


# ---- command line -----------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (see the module docstring); unset ones take the quick or full defaults."""
    p = argparse.ArgumentParser(
        description="Time the sweep over operating points: screening throughput against a "
        "serial loop, its growth with jobs and scenarios, and planning with 1 and 2 workers."
    )
    p.add_argument("--quick", action="store_true", help="shrink everything for a smoke run")
    p.add_argument("--scenarios", type=int, help="scenarios of the throughput run (8760)")
    p.add_argument("--loop-scenarios", type=int, help="scenarios of the serial loops (300)")
    p.add_argument("--repeats", type=int, help="best of this many sweeps (3)")
    p.add_argument(
        "--rules",
        nargs="+",
        choices=["envelope", "line"],
        default=["envelope", "line"],
        help="rules of the screening parts (envelope line)",
    )
    p.add_argument("--growth-jobs", type=int, nargs="+", help="jobs at --scenarios (10 30 100)")
    p.add_argument(
        "--growth-scenarios", type=int, nargs="+", help="scenarios at 30 jobs (876 8760 26280)"
    )
    p.add_argument("--growth-repeats", type=int, help="best of this many per growth point (3)")
    p.add_argument(
        "--growth-budget",
        type=float,
        default=60.0,
        help="no further repeat of a growth point once its runs took this long [s] (60)",
    )
    p.add_argument("--workers", type=int, default=2, help="worker processes of the cluster (2)")
    p.add_argument("--skip-cluster", action="store_true", help="no LocalCluster runs")
    p.add_argument("--skip-optimize", action="store_true", help="no planning part")
    p.add_argument("--opt-hours", type=int, help="hours planned by sweep_optimize (24)")
    p.add_argument(
        "--time-limit", type=float, default=60.0, help="time_limit_s of each hour's solve (60)"
    )
    p.add_argument("--overload", type=float, default=3.0, help="planned request / limit (3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fleets and scenarios (0)")
    p.add_argument(
        "--scaling",
        action="store_true",
        help="only issue 16's part: advisor sweep --optimize as a process, in process and on "
        "LocalClusters of 1 and 2 workers",
    )
    p.add_argument(
        "--scaling-hours",
        type=int,
        default=SCALING_HOURS,
        help=f"with --scaling: the first this many hours of the 8760 ({SCALING_HOURS})",
    )
    p.add_argument("--out", type=Path, default=None, help="JSON results file")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = SCALING_OUT if args.scaling else DEFAULT_OUT
    if args.scaling_hours < 1:
        p.error("--scaling-hours must be at least 1")
    base = QUICK if args.quick else DEFAULTS
    for key, value in base.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    for key in ("scenarios", "loop_scenarios", "repeats", "growth_repeats", "opt_hours"):
        if getattr(args, key) < 1:
            p.error(f"--{key.replace('_', '-')} must be at least 1")
    if min(args.growth_jobs) < 1 or min(args.growth_scenarios) < 1:
        p.error("--growth-jobs and --growth-scenarios must be at least 1")
    if args.workers < 1:
        p.error("--workers must be at least 1")
    if not args.time_limit > 0:
        p.error("--time-limit must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (or only its scaling part), write the JSON, print the summary."""
    args = parse_args(argv)
    if args.scaling:
        return main_scaling(args, argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    facts = machine_facts()
    cluster = None if args.skip_cluster else Cluster(args.workers)
    result: dict[str, Any] = {
        "benchmark": "bench_sweep",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(sys.argv[1:] if argv is None else argv)]),
        "machine": {**facts, **versions()},
        "settings": {
            "quick": args.quick,
            "jobs": JOBS,
            "scenarios": args.scenarios,
            "loop_scenarios": args.loop_scenarios,
            "repeats": args.repeats,
            "rules": args.rules,
            "growth_jobs": args.growth_jobs,
            "growth_scenarios": args.growth_scenarios,
            "growth_repeats": args.growth_repeats,
            "growth_budget_s": args.growth_budget,
            "workers": None if cluster is None else args.workers,
            "opt_hours": None if args.skip_optimize else args.opt_hours,
            "time_limit_s": args.time_limit,
            "overload": args.overload,
            "seed": args.seed,
            "monte_carlo": SIGMAS,
            "block_floats": advisor.sweep.BLOCK_FLOATS,
            "rtol": RTOL,
            "grid": "benchmarks/make_fleet.py: four areas, three modes, 10 harmonics, 50 mHz",
            "timer": "time.perf_counter, gc off; sweeps best of the repeats, loops one pass",
        },
    }
    try:
        # in this process first, with no cluster beside it
        known: dict[str, dict[tuple[int, int], list[float]]] = {}
        states = {}
        result["throughput"] = []
        for rule in args.rules:
            t, states[rule] = bench_throughput(rule, args)
            result["throughput"].append(t)
            known[rule] = {(JOBS, args.scenarios): t["vectorised"]["seconds_all"]}
        result["growth"] = [bench_growth(rule, args, known[rule]) for rule in args.rules]
        if args.skip_optimize:
            result["optimisation"], opt_state = {"skipped": "--skip-optimize"}, None
        else:
            result["optimisation"] = {"pending": "running"}
            write(args.out, result)  # the screening numbers survive a failed planning run
            try:
                result["optimisation"], opt_state = bench_optimize_hours(args)
            except Exception as err:
                result["optimisation"] = {"failed": f"{type(err).__name__}: {err}"}
                write(args.out, result)
                raise
        # then the cluster
        result["cluster"] = None
        if cluster is not None:
            for t in result["throughput"]:
                bench_cluster_screen(t, states[t["rule"]], args, cluster)
            result["cluster"] = cluster.facts
            if opt_state is not None:
                write(args.out, result)
                try:
                    bench_cluster_optimize(result["optimisation"], opt_state, args, cluster)
                except Exception as err:
                    if "cluster" not in result["optimisation"]:  # failed before any number
                        result["optimisation"]["cluster"] = {
                            "failed": f"{type(err).__name__}: {err}"
                        }
                    write(args.out, result)
                    raise
    finally:
        if cluster is not None:
            cluster.close()
    write(args.out, result)
    print(summary(result))
    print(f"results written to {args.out}")
    return 0


def main_scaling(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """``--scaling``: write the JSON; exit 1 when the runs' plans disagree."""
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    commit = git_commit()  # at the start: the code that runs
    result = {
        "benchmark": "bench_sweep --scaling",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(sys.argv[1:] if argv is None else argv)]),
        "commit": commit,
        "machine": {**machine_facts(), **versions()},
        "settings": {
            "jobs": JOBS,
            "scaling_hours": args.scaling_hours,
            "time_limit_s": args.time_limit,
            "overload": args.overload,
            "seed": args.seed,
            "monte_carlo": SIGMAS,
            "timer": "time.perf_counter around each advisor process, start to exit; cluster "
            "start-up timed apart; one run each",
        },
    }
    result["scaling"] = bench_scaling(args)
    result["scaling"]["diagnosis"] = scaling_diagnosis(result["scaling"])
    write(args.out, result)
    print(scaling_summary(result["scaling"]))
    print(f"results written to {args.out}")
    return 0 if all(result["scaling"]["plans_agree"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
