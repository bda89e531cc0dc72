r"""Benchmark of the fleet optimiser: solve time and gap against fleet size, and the plan's value.

What is measured
----------------
For each fleet size N (default 10, 30 and 100 jobs; 300 with ``--sizes``) a synthetic fleet is
built on the fixed grid of ``benchmarks/make_fleet.py`` (four areas, three modes, every area
observed, envelope rule, 10 harmonics, 50 mHz):

- the requests (site, GPU model, size, period, duty) are those of ``make_fleet.fleet_case(N,
  seed)``; its grid is used as it is and its jobs are extended. Draws go job by job, so up to
  the scaling of sizes below a smaller fleet is the first jobs of a larger one;
- each job gets, from a second generator seeded ``(seed, 1)``, a ``schedule: {kind: options}``
  of 11 benchmarked schedules besides its request (12 options in all): one period drawn in each
  of 11 log-spaced bins over 1-10 s, duties uniform in 0.3-0.9, throughput uniform in
  0.85-1.0; a priority uniform in 0.5-2; and ``min_gpus`` a fraction 0, 0.5 or 1 of its size;
- every size is then scaled by one common factor (and rounded to whole 8-GPU nodes) so that the
  requested fleet's worst (mode, observed area) row is ``--overload`` times the limit (default
  3): the request is clearly unsafe and the optimiser has work to do at every N.

Each case is built through :func:`advisor.case.case_from_dict` and planned once by
``advisor.optimize(case, time_limit_s=--time-limit, remedies=False)``, then again with the
hardware remedies priced (``remedies=True``: a power floor and a store per changed job, floors
and stores for the whole request), whose wall time is recorded as a ratio to the first. Recorded:
status, objective
:math:`\sum_j p_j N_j \min(1, \theta_j)`, proven upper bound, gap, the optimiser's own
``solve_seconds`` and the wall time around the call (``time.perf_counter``; one run per size,
as one solve takes seconds to minutes).

The *naive remedy* scales every job by one common factor :math:`s \in [0, 1]` at its requested
schedule (``min_gpus`` ignored) until the fleet is safe. Under the envelope rule the fleet's
deviation on each row is linear in the sizes, so the largest such factor is exactly
:math:`s = \min(1, \min_r \Delta f_\max / D_r)` with :math:`D_r` the requested fleet's deviation
on row r, computed from :class:`advisor.coefficients.Study` and
:func:`advisor.criterion.rule_deviation_per_gpu_hz`. It is cross-checked by the screening core:
``advisor.screen`` must find the fleet safe at sizes :math:`\lfloor sN_j \rfloor` and unsafe at
:math:`\lceil 1.001\, sN_j \rceil`. Its value is :math:`s \sum_j p_j N_j`, and the benchmark
reports the ratio of the optimiser's objective to it.

The *planner's baselines* are written directly against scipy, on coefficient tensors taken
from the package's public functions (``Study.coefficients`` at each option's period and duty,
then ``rule_deviation_per_gpu_hz``: the point is the solver formulation, not the physics):

- *LP at the requested schedules* (``scipy.optimize.linprog``, HiGHS): maximise
  :math:`\sum_j p_j N_j` subject to the same (mode, area) rows at the requested schedules, the
  sizes continuous in [min_gpus, gpus], then floored. When the fleet at its ``min_gpus`` alone
  is over the limit this LP is infeasible, so it is solved a second time with the sizes in
  [0, gpus] (min_gpus ignored, as the naive remedy does);
- *plain MILP* (``scipy.optimize.milp``, HiGHS, relative gap 1e-7, the same time limit): the
  optimiser's programme written out by hand, a binary per (job, option), whole GPUs per
  (job, option) between min_gpus and gpus times the binary, one option per job, the same rows.
  Its plan's value, HiGHS's bound and gap, the worst row as a fraction of the limit and
  whether ``advisor.screen`` finds the plan safe are recorded.

Each is timed around the solver call; building the tensors is timed on its own.

Every plan is verified independently of the optimiser before anything is written: each job's
size lies within [min_gpus, gpus] and its schedule is one of its own options; the objective is
recomputed from the plan table; and ``advisor.screen`` of the plan (jobs at their planned sizes
and schedules, deferred jobs removed) must find every fleet row safe. A plan that fails any of
these raises ``AssertionError``. A size whose solve ends without a plan (``failed`` or
``infeasible``) is recorded as such, and the command exits with status 1 after writing the
results.

How to run
----------
From the repository root, with the package installed::

    python benchmarks/bench_optimize.py
    python benchmarks/bench_optimize.py --sizes 10 30 --time-limit 20 --out /tmp/optimize.json

Options: ``--sizes`` (default 10 30 100), ``--time-limit`` (seconds for the mixed-integer
solve, default 60), ``--seed`` (default 0), ``--overload`` (default 3), ``--out`` (default
``benchmarks/results/optimize.json``). The JSON holds the machine facts, the settings and, per
size, the fleet's shape, the optimiser's result, the naive remedy and the verification. A table
is printed, with the growth of wall time with N as the exponent a of ``seconds ~ N^a``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from machine import machine_facts
from make_fleet import fleet_case
from numpy.typing import NDArray
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

import advisor
from advisor.case import Case, case_from_dict
from advisor.coefficients import Study
from advisor.criterion import rule_deviation_per_gpu_hz

DEFAULT_SIZES = (10, 30, 100)
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "optimize.json"
#: Benchmarked schedules per job besides the request.
EXTRA_OPTIONS = 11
PERIOD_RANGE_S = (1.0, 10.0)
DUTY_RANGE = (0.3, 0.9)
THROUGHPUT_RANGE = (0.85, 1.0)
PRIORITY_RANGE = (0.5, 2.0)
MIN_GPU_FRACTIONS = (0.0, 0.5, 1.0)
#: Sizes are rounded to whole nodes of this many GPUs.
NODE_GPUS = 8
#: The naive factor is checked unsafe at this multiple of itself.
NAIVE_STEP = 1.001
#: Relative tolerance of the recomputed objective against the optimiser's.
OBJECTIVE_RTOL = 1e-9


# ---- the fleets -------------------------------------------------------------------------------
def fleet_deviation_hz(case: Case) -> NDArray:
    """The fleet's deviation at its requested schedules and sizes, per (mode, observed area) [Hz].

    Under the envelope rule (the case's) this is linear in the sizes: ``per_gpu @ n_gpu``.
    """
    if case.rule != "envelope":
        msg = f"the naive remedy is exact only under the envelope rule, not {case.rule!r}"
        raise ValueError(msg)
    study = Study.from_case(case)
    _, c = study.coefficients()  # (K, O, J, N)
    per_gpu = rule_deviation_per_gpu_hz(c, study.rule)  # (K, O, J)
    return (per_gpu @ study.fleet.n_gpu).ravel()


def fleet_data(n_jobs: int, seed: int, overload: float) -> dict[str, Any]:
    """A fleet case as plain data: make_fleet's grid and requests, knobs, sizes scaled.

    Parameters
    ----------
    n_jobs : int
        Number of jobs.
    seed : int
        Seed of make_fleet's requests; the knobs are drawn from a generator seeded
        ``(seed, 1)``, job by job, so (sizes aside) a smaller fleet is a prefix of a larger one.
    overload : float
        The requested fleet's worst row, as a multiple of the limit, after scaling.
    """
    data = fleet_case(n_jobs, seed)
    data["name"] = f"optimiser benchmark: {n_jobs} jobs x {1 + EXTRA_OPTIONS} options (seed {seed})"
    rng = np.random.default_rng([seed, 1])
    edges = np.geomspace(*PERIOD_RANGE_S, EXTRA_OPTIONS + 1)
    fractions = []
    for job in data["jobs"]:
        periods = rng.uniform(edges[:-1], edges[1:])
        duties = rng.uniform(*DUTY_RANGE, EXTRA_OPTIONS)
        thetas = rng.uniform(*THROUGHPUT_RANGE, EXTRA_OPTIONS)
        job["priority"] = round(float(rng.uniform(*PRIORITY_RANGE)), 2)
        fractions.append(float(rng.choice(MIN_GPU_FRACTIONS)))
        job["schedule"] = {
            "kind": "options",
            "options": [
                {
                    "iteration_period_s": round(float(t), 3),
                    "duty": round(float(d), 2),
                    "throughput": round(float(h), 3),
                }
                for t, d, h in zip(periods, duties, thetas, strict=True)
            ],
        }
    # one common factor puts the requested fleet's worst row at `overload` times the limit
    worst = fleet_deviation_hz(case_from_dict(data)).max()
    factor = overload * data["max_deviation_mhz"] * 1e-3 / worst
    for job, frac in zip(data["jobs"], fractions, strict=True):
        job["gpus"] = NODE_GPUS * max(1, round(job["gpus"] * factor / NODE_GPUS))
        job["min_gpus"] = int(frac * job["gpus"])
    return data


def fixed_jobs(
    data: dict[str, Any],
    sizes: Sequence[int],
    periods_s: Sequence[float] | None = None,
    duties: Sequence[float] | None = None,
) -> dict[str, Any]:
    """The case with every job fixed at a size and schedule (no knob, no min_gpus).

    Schedules default to the requests; jobs of size 0 are left out.
    """
    jobs = data["jobs"]
    periods_s = [j["iteration_period_s"] for j in jobs] if periods_s is None else periods_s
    duties = [j["duty"] for j in jobs] if duties is None else duties
    fixed = [
        {
            "name": j["name"],
            "site": j["site"],
            "gpu_model": j["gpu_model"],
            "gpus": int(n),
            "iteration_period_s": float(t),
            "duty": float(d),
            "priority": j["priority"],
        }
        for j, n, t, d in zip(jobs, sizes, periods_s, duties, strict=True)
        if n > 0
    ]
    return {**data, "jobs": fixed}


# ---- the naive remedy -------------------------------------------------------------------------
def naive_remedy(data: dict[str, Any]) -> dict[str, Any]:
    """The largest common scale factor s of every size that makes the fleet safe, and its value.

    Exact from the linear deviation, then cross-checked with two calls of ``advisor.screen``.
    """
    case = case_from_dict(data)
    limit = case.max_deviation_mhz * 1e-3
    dev = fleet_deviation_hz(case)
    reached = dev > 0
    s = float(min(1.0, np.min(limit / dev[reached]))) if reached.any() else 1.0
    gpus = np.array([j["gpus"] for j in data["jobs"]], dtype=float)
    priority = np.array([j["priority"] for j in data["jobs"]])

    down = np.maximum(1, np.floor(s * gpus)).astype(int)
    safe = advisor.screen(case_from_dict(fixed_jobs(data, down)))
    if not (safe.fleet["verdict"] == "safe").all():
        msg = f"naive factor s = {s:.6g}: the screen finds the fleet unsafe at floor(s N)"
        raise AssertionError(msg)
    unsafe_rows = None
    if s < 1.0:
        up = np.ceil(NAIVE_STEP * s * gpus).astype(int)
        over = advisor.screen(case_from_dict(fixed_jobs(data, up)))
        unsafe_rows = int((over.fleet["verdict"] == "unsafe").sum())
        if unsafe_rows == 0:
            msg = f"naive factor s = {s:.6g} is not the largest: safe at {NAIVE_STEP} s"
            raise AssertionError(msg)
    binding = int(np.argmax(dev))  # one limit for every row: the largest deviation binds
    return {
        "factor": s,
        "value": s * float(priority @ gpus),
        "value_whole_gpus": float(priority @ down),
        "binding_row": "/".join(safe.fleet.loc[binding, ["mode", "area"]]),
        "screen_safe_at_floor_s": True,
        "screen_unsafe_rows_at_step": unsafe_rows,
        "step": NAIVE_STEP,
    }


# ---- the planner's own baselines: an LP and a plain MILP with scipy -------------------------
def option_tensors(data: dict[str, Any]) -> dict[str, NDArray]:
    r"""Per-GPU deviation and value of every (job, option) column, from the package's functions.

    Column x = i * J + j is job j at option i (i = 0 its request, throughput 1). The deviation
    of each (mode, observed area) row is ``rule_deviation_per_gpu_hz`` of
    ``Study.coefficients`` at that option's period and duty (envelope rule: linear in sizes);
    the value is :math:`p_j \min(1, \theta)`.
    """
    study = Study.from_case(case_from_dict(data))
    jobs = data["jobs"]
    opts = [
        [(j["iteration_period_s"], j["duty"], 1.0)]
        + [(o["iteration_period_s"], o["duty"], o["throughput"]) for o in j["schedule"]["options"]]
        for j in jobs
    ]
    n_opt = len(opts[0])
    cols, values = [], []
    priority = np.array([j["priority"] for j in jobs], dtype=float)
    for i in range(n_opt):
        t = np.array([o[i][0] for o in opts], dtype=float)
        d = np.array([o[i][1] for o in opts], dtype=float)
        theta = np.array([o[i][2] for o in opts], dtype=float)
        _, c = study.coefficients(iteration_period_s=t, duty=d)
        per_gpu = rule_deviation_per_gpu_hz(c, study.rule)  # (K, O, J)
        cols.append(per_gpu.reshape(-1, len(jobs)))
        values.append(priority * np.minimum(1.0, theta))
    return {
        "deviation": np.hstack(cols),  # (R, X) [Hz per GPU]
        "value": np.concatenate(values),  # (X,)
        "job": np.tile(np.arange(len(jobs)), n_opt),
        "smallest": np.array([j["min_gpus"] for j in jobs], dtype=float),
        "largest": np.array([j["gpus"] for j in jobs], dtype=float),
    }


def lp_baseline(data: dict[str, Any], tensors: dict[str, NDArray], lower: str) -> dict[str, Any]:
    r"""The LP over sizes at the requested schedules (HiGHS by ``linprog``), then floored.

    Maximise :math:`\sum_j p_j N_j` subject to the same rows at the requested schedules, with
    :math:`N_j` continuous in [min_gpus, gpus] (``lower = "min_gpus"``) or [0, gpus]
    (``lower = "zero"``: min_gpus ignored, as the naive remedy does); then every size floored.
    """
    limit = data["max_deviation_mhz"] * 1e-3
    n_jobs = len(data["jobs"])
    c_req = tensors["deviation"][:, :n_jobs] / limit  # rows as fractions of the limit
    value = tensors["value"][:n_jobs]
    lo = tensors["smallest"] if lower == "min_gpus" else np.zeros(n_jobs)
    start = time.perf_counter()
    res = linprog(
        -value,
        A_ub=c_req,
        b_ub=np.ones(c_req.shape[0]),
        bounds=list(zip(lo, tensors["largest"], strict=True)),
        method="highs",
    )
    seconds = time.perf_counter() - start
    out: dict[str, Any] = {"lower_bound": lower, "seconds": seconds, "status": res.message}
    if not res.success:
        return {**out, "feasible": False, "value_continuous": None, "value": None}
    sizes = np.floor(res.x + 1e-9)
    sizes = np.maximum(sizes, lo)
    worst = float((c_req @ sizes).max())
    return {
        **out,
        "feasible": True,
        "value_continuous": float(-res.fun),
        "value": float(value @ sizes),
        "worst_row_fraction_of_limit": worst,
        "screen_safe": screen_safe(data, sizes.astype(int)),
    }


def milp_baseline(
    data: dict[str, Any], tensors: dict[str, NDArray], time_limit_s: float
) -> dict[str, Any]:
    r"""The plain MILP of the same problem, written directly for scipy's ``milp`` (HiGHS).

    Variables z_x (binary: job j(x) takes option x) and m_x (whole GPUs at it);
    :math:`\max \sum_x v_x m_x` s.t. :math:`\sum_{x \in j} z_x = 1`,
    :math:`\underline N_j z_x \le m_x \le \overline N_j z_x`, and every row
    :math:`\sum_x C_{rx} m_x / \Delta f_\max \le 1`; relative gap 1e-7.
    """
    limit = data["max_deviation_mhz"] * 1e-3
    dev, value, job = tensors["deviation"] / limit, tensors["value"], tensors["job"]
    n_jobs, x = tensors["smallest"].size, job.size
    lo, hi = tensors["smallest"][job], tensors["largest"][job]
    eye = sp.identity(x, format="csr")
    assign = sp.csr_matrix((np.ones(x), (job, np.arange(x))), shape=(n_jobs, x))
    zero_rows = sp.csr_matrix((dev.shape[0], x))
    a = sp.vstack(
        [
            sp.hstack([assign, sp.csr_matrix((n_jobs, x))]),
            sp.hstack([-sp.diags(lo), eye]),  # m - lo z >= 0
            sp.hstack([-sp.diags(hi), eye]),  # m - hi z <= 0
            sp.hstack([zero_rows, sp.csr_matrix(dev)]),
        ],
        format="csr",
    )
    n_rows = dev.shape[0]
    lb = np.concatenate(
        [np.ones(n_jobs), np.zeros(x), np.full(x, -np.inf), np.full(n_rows, -np.inf)]
    )
    ub = np.concatenate([np.ones(n_jobs), np.full(x, np.inf), np.zeros(x), np.ones(dev.shape[0])])
    start = time.perf_counter()
    res = milp(
        np.concatenate([np.zeros(x), -value]),
        constraints=LinearConstraint(a, lb, ub),
        integrality=np.ones(2 * x),
        bounds=Bounds(np.zeros(2 * x), np.concatenate([np.ones(x), hi])),
        options={"mip_rel_gap": 1e-7, "time_limit": time_limit_s, "disp": False},
    )
    seconds = time.perf_counter() - start
    out: dict[str, Any] = {"seconds": seconds, "status": int(res.status), "message": res.message}
    if res.x is None:
        return {**out, "value": None}
    m = np.round(res.x[x:])
    chosen = np.round(res.x[:x]).astype(bool)
    sizes = np.zeros(n_jobs)
    for col in np.flatnonzero(chosen):
        sizes[job[col]] = m[col]
    worst = float((dev @ m).max())
    # the screen of the MILP's plan, jobs at their chosen options' schedules
    opts = [
        [(j["iteration_period_s"], j["duty"])]
        + [(o["iteration_period_s"], o["duty"]) for o in j["schedule"]["options"]]
        for j in data["jobs"]
    ]
    pick = [int(np.flatnonzero(chosen & (job == j))[0]) // n_jobs for j in range(n_jobs)]
    periods = [opts[j][i][0] for j, i in enumerate(pick)]
    duties = [opts[j][i][1] for j, i in enumerate(pick)]
    return {
        **out,
        "value": float(value @ m),
        "dual_bound": float(-res.mip_dual_bound) if res.mip_dual_bound is not None else None,
        "gap": float(res.mip_gap) if res.mip_gap is not None else None,
        "worst_row_fraction_of_limit": worst,
        "screen_safe": screen_safe(data, sizes.astype(int), periods, duties),
    }


def screen_safe(
    data: dict[str, Any],
    sizes: Sequence[int],
    periods_s: Sequence[float] | None = None,
    duties: Sequence[float] | None = None,
) -> bool:
    """Whether ``advisor.screen`` finds every fleet row safe at these sizes and schedules."""
    if not any(sizes):
        return True
    fleet = advisor.screen(case_from_dict(fixed_jobs(data, sizes, periods_s, duties))).fleet
    return bool((fleet["verdict"] == "safe").all())


# ---- verification of a plan -------------------------------------------------------------------
def verify_plan(data: dict[str, Any], result: Any) -> dict[str, Any]:
    """Check a plan independently of the optimiser; raise ``AssertionError`` if it is wrong."""
    plan = result.plan.set_index("job")
    problems = []
    objective = 0.0
    sizes, periods, duties = [], [], []
    for j in data["jobs"]:
        row = plan.loc[j["name"]]
        n, t, d = int(row["n_gpu"]), float(row["iteration_period_s"]), float(row["duty"])
        sizes.append(n)
        periods.append(t)
        duties.append(d)
        if not j["min_gpus"] <= n <= j["gpus"]:
            problems.append(f"{j['name']}: {n} GPUs outside [{j['min_gpus']}, {j['gpus']}]")
        choices = [(j["iteration_period_s"], j["duty"], 1.0)] + [
            (o["iteration_period_s"], o["duty"], o["throughput"]) for o in j["schedule"]["options"]
        ]
        match = [c for c in choices if math.isclose(c[0], t) and math.isclose(c[1], d)]
        if not match:
            problems.append(f"{j['name']}: schedule T={t:g} s, d={d:g} is not one of its options")
            continue
        theta = match[0][2]
        if not math.isclose(float(row["throughput"]), theta):
            problems.append(f"{j['name']}: throughput {row['throughput']} != option's {theta}")
        objective += j["priority"] * n * min(1.0, theta)
    if not math.isclose(objective, result.objective, rel_tol=OBJECTIVE_RTOL):
        problems.append(f"objective {result.objective!r} != recomputed {objective!r}")
    worst = 0.0
    if any(sizes):  # every job deferred: nothing to screen, trivially safe
        fleet = advisor.screen(case_from_dict(fixed_jobs(data, sizes, periods, duties))).fleet
        for _, r in fleet[fleet["verdict"] != "safe"].iterrows():
            problems.append(
                f"fleet row {r['mode']}/{r['area']}: {r['deviation_mhz']:.6f} mHz over the limit"
            )
        worst = float(fleet["deviation_mhz"].max()) / data["max_deviation_mhz"]
    if problems:
        msg = "the plan does not check out:\n  " + "\n  ".join(problems)
        raise AssertionError(msg)
    return {
        "screen_fleet_rows_safe": True,
        "objective_recomputed": objective,
        "worst_row_fraction_of_limit": worst,
    }


def plan_counts(data: dict[str, Any], result: Any) -> dict[str, int]:
    """How many jobs the plan keeps as requested, moves, resizes or defers."""
    plan = result.plan.set_index("job")
    out = {"kept_as_requested": 0, "schedule_moved": 0, "resized": 0, "deferred": 0}
    for j in data["jobs"]:
        row = plan.loc[j["name"]]
        n = int(row["n_gpu"])
        moved = not (
            math.isclose(float(row["iteration_period_s"]), j["iteration_period_s"])
            and math.isclose(float(row["duty"]), j["duty"])
        )
        out["deferred"] += n == 0
        out["resized"] += 0 < n < j["gpus"]
        out["schedule_moved"] += moved and n > 0
        out["kept_as_requested"] += n == j["gpus"] and not moved
    return out


# ---- one size ---------------------------------------------------------------------------------
def bench_size(n_jobs: int, args: argparse.Namespace) -> dict[str, Any]:
    """Build, plan, compare with the naive remedy and verify one fleet."""
    data = fleet_data(n_jobs, args.seed, args.overload)
    case = case_from_dict(data)
    limit = case.max_deviation_mhz * 1e-3
    dev = fleet_deviation_hz(case)
    requested = float(sum(j.priority * j.gpus for j in case.jobs))
    study = Study.from_case(case)
    k, o, _, n_harm = study.shape
    options = 1 + EXTRA_OPTIONS

    start = time.perf_counter()
    result = advisor.optimize(case, time_limit_s=args.time_limit, remedies=False)
    wall = time.perf_counter() - start
    # the same plan with the hardware remedies priced (floors and stores per changed job, and
    # for the whole request): their cost as a ratio to the plan alone, same process
    start = time.perf_counter()
    priced = advisor.optimize(case, time_limit_s=args.time_limit, remedies=True)
    wall_priced = time.perf_counter() - start
    hardware = priced.instructions["action"].isin(["power floor", "storage"])

    naive = naive_remedy(data)
    start = time.perf_counter()
    tensors = option_tensors(data)
    tensor_seconds = time.perf_counter() - start
    lp = lp_baseline(data, tensors, "min_gpus")
    lp_zero = lp_baseline(data, tensors, "zero")
    plain = milp_baseline(data, tensors, args.time_limit)
    has_plan = result.objective is not None and not result.plan.empty
    verified = verify_plan(data, result) if has_plan else None
    ratio = result.objective / naive["value"] if has_plan and naive["value"] > 0 else None
    return {
        "jobs": n_jobs,
        "options_per_job": options,
        "columns": n_jobs * options,
        "modes": k,
        "observed_areas": o,
        "rows": k * o,
        "harmonics": n_harm,
        "gpus_requested": int(sum(j.gpus for j in case.jobs)),
        "requested_worst_row_fraction_of_limit": float(dev.max() / limit),
        "requested_unsafe_rows": int((dev > limit).sum()),
        "requested_value": requested,
        "status": result.status,
        "objective": result.objective,
        "upper_bound": result.upper_bound,
        "gap": result.gap,
        "solve_seconds": result.solve_seconds,
        "wall_seconds": wall,
        "wall_seconds_with_remedies": wall_priced,
        "remedies_time_ratio": wall_priced / wall,
        "hardware_instructions": int(hardware.sum()),
        "request_floors_mwh_per_day": (
            priced.remedies["floors"]["extra_mwh_per_day"]
            if priced.remedies and not priced.remedies["request_safe"]
            else None
        ),
        "request_storage_mw": (
            priced.remedies["storage"]["storage_mw"]
            if priced.remedies and not priced.remedies["request_safe"]
            else None
        ),
        "notes": list(result.notes),
        "plan": plan_counts(data, result) if has_plan else None,
        "objective_over_requested": result.objective / requested if has_plan else None,
        "naive": naive,
        "ratio_to_naive": ratio,
        "upper_bound_over_naive": (
            result.upper_bound / naive["value"]
            if result.upper_bound is not None and naive["value"] > 0
            else None
        ),
        "verification": verified,
        "baseline_tensor_seconds": tensor_seconds,
        "lp_requested": lp,
        "lp_requested_no_min": lp_zero,
        "milp_scipy": plain,
        "milp_scipy_seconds_with_tensors": plain["seconds"] + tensor_seconds,
    }


# ---- reporting --------------------------------------------------------------------------------
def growth(sizes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Exponent a of wall seconds ~ N^a: between successive sizes, and fitted over all."""
    ns = np.array([s["jobs"] for s in sizes], dtype=float)
    ts = np.array([s["wall_seconds"] for s in sizes], dtype=float)
    steps = [
        {
            "from_jobs": int(ns[i]),
            "to_jobs": int(ns[i + 1]),
            "time_ratio": float(ts[i + 1] / ts[i]),
            "exponent": float(np.log(ts[i + 1] / ts[i]) / np.log(ns[i + 1] / ns[i])),
        }
        for i in range(ns.size - 1)
        if ns[i + 1] != ns[i]
    ]
    fit = None
    if np.unique(ns).size >= 2:
        fit = float(np.polyfit(np.log(ns), np.log(ts), 1)[0])
    return {"steps": steps, "fitted_exponent": fit}


def _num(x: float | None, fmt: str) -> str:
    """``x`` formatted, or a dash as wide as the format's width for None."""
    width = int("".join(c for c in fmt.split(",")[0].split(".")[0] if c.isdigit()) or 0)
    return "-".rjust(width) if x is None else format(x, fmt)


def summary(result: dict[str, Any]) -> str:
    """The table, and how time grows with N."""
    head = (
        f"{'jobs':>5} {'opts':>4} {'cols X':>6}  {'status':<10} {'objective':>12} "
        f"{'upper bound':>12} {'gap':>8} {'wall s':>7} {'solve s':>7}  {'naive s':>7} "
        f"{'naive value':>12} {'ratio':>6} {'+rem. x':>7}"
    )
    lines = [head, "-" * len(head)]
    for s in result["sizes"]:
        lines.append(
            f"{s['jobs']:>5} {s['options_per_job']:>4} {s['columns']:>6}  {s['status']:<10} "
            f"{_num(s['objective'], '12,.0f')} {_num(s['upper_bound'], '12,.0f')} "
            f"{_num(s['gap'], '8.1e')} {s['wall_seconds']:>7.1f} {s['solve_seconds']:>7.1f}  "
            f"{s['naive']['factor']:>7.4f} {s['naive']['value']:>12,.0f} "
            f"{_num(s['ratio_to_naive'], '6.3f')} {s['remedies_time_ratio']:>7.2f}"
        )
    for s in result["sizes"]:
        lp, lz, mp = s["lp_requested"], s["lp_requested_no_min"], s["milp_scipy"]
        lines.append(
            f"{s['jobs']} jobs baselines: LP at requests {_num(lp['value'], ',.0f')} "
            f"({lp['seconds']:.3f} s); LP, min_gpus 0 {_num(lz['value'], ',.0f')} "
            f"({lz['seconds']:.3f} s); scipy milp {_num(mp['value'], ',.0f')} "
            f"({mp['seconds']:.1f} s, gap {_num(mp.get('gap'), '.1e')}, safe "
            f"{mp.get('screen_safe')}); tensors {s['baseline_tensor_seconds']:.2f} s"
        )
    for s in result["sizes"]:
        if s["notes"]:
            lines.append(f"{s['jobs']} jobs: {'; '.join(s['notes'])}")
    g = result["time_growth"]
    for step in g["steps"]:
        lines.append(
            f"time {step['from_jobs']} -> {step['to_jobs']} jobs: x{step['time_ratio']:.2f} "
            f"(~N^{step['exponent']:.2f})"
        )
    if g["fitted_exponent"] is not None:
        lines.append(f"fitted over all sizes: wall seconds ~ N^{g['fitted_exponent']:.2f}")
    return "\n".join(lines)


# ---- command line -----------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options (see the module docstring)."""
    p = argparse.ArgumentParser(
        description="Time the fleet optimiser against fleet size and compare its plan with "
        "scaling every job down by one factor."
    )
    p.add_argument(
        "--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES), help="fleet sizes (jobs)"
    )
    p.add_argument(
        "--time-limit", type=float, default=60.0, help="mixed-integer time limit per solve [s]"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the fleets")
    p.add_argument(
        "--overload",
        type=float,
        default=3.0,
        help="requested fleet's worst row as a multiple of the limit",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON results file")
    args = p.parse_args(argv)
    if min(args.sizes) < 1:
        p.error("--sizes must be at least 1")
    if not args.time_limit > 0:
        p.error("--time-limit must be positive")
    if not args.overload > 0:
        p.error("--overload must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, write the JSON, print the summary."""
    args = parse_args(argv)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    load_before = list(os.getloadavg())
    facts = machine_facts()
    sizes = []
    for n in args.sizes:
        sizes.append(bench_size(n, args))
        s = sizes[-1]
        print(
            f"{n} jobs: {s['status']}, gap {_num(s['gap'], '.1e')}, {s['wall_seconds']:.1f} s, "
            f"{_num(s['ratio_to_naive'], '.3f')} x naive",
            file=sys.stderr,
            flush=True,
        )
    result = {
        "benchmark": "bench_optimize",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "machine": facts,
        "settings": {
            "sizes": args.sizes,
            "time_limit_s": args.time_limit,
            "seed": args.seed,
            "overload": args.overload,
            "options_per_job": 1 + EXTRA_OPTIONS,
            "period_range_s": list(PERIOD_RANGE_S),
            "duty_range": list(DUTY_RANGE),
            "throughput_range": list(THROUGHPUT_RANGE),
            "priority_range": list(PRIORITY_RANGE),
            "min_gpu_fractions": list(MIN_GPU_FRACTIONS),
            "node_gpus": NODE_GPUS,
            "grid": "benchmarks/make_fleet.py: four areas, three modes, envelope rule, 50 mHz",
            "timer": "time.perf_counter around advisor.optimize, one run per size",
            "load_average_before": load_before,
        },
        "sizes": sizes,
        "time_growth": growth(sizes),
        "load_average_after": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(summary(result))
    print(f"results written to {args.out}")
    no_plan = [s["jobs"] for s in sizes if s["verification"] is None]
    if no_plan:
        print(f"bench_optimize: no plan for {no_plan} jobs (see status and notes)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
