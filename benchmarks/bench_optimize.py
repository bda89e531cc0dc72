r"""Benchmark of the fleet optimiser: the whole command against a plain MILP, and the plan's value.

What is measured: the process (the default; issue 16's goals)
--------------------------------------------------------------
For each fleet size N (default 100 and 300 jobs; 1000 with ``--sizes 100 300 1000``) the fleet
below is written as a YAML case with a ``costs:`` block (:data:`COSTS`, so the hardware remedies
are priced) to a temporary folder, and ``advisor optimize CASE --format json`` is timed as a
process from start to exit (``time.perf_counter`` around ``subprocess.run``: the console script
beside this interpreter, with this checkout first on ``PYTHONPATH``; ``--time-limit`` passed on
when given, none by default, so the plan is proven optimal at HiGHS's relative gap
``MIP_REL_GAP`` = 1e-7). Its JSON is parsed and the plan verified as below; recorded are status,
objective, bound, gap, the solver's seconds, and whether every power floor and store among the
instructions carries a cost and the request's remedies are there. Then, in the same run, the
*plain MILP* below is timed from the coefficients (``option_tensors``) through the sparse
matrices to the end of its solve, at the same gap and time limit; the ratio advisor / baseline
and the *objective agreement* (relative difference of the two objectives, which must be within
the larger of 1e-7 and the two reported gaps for ``agree``) are recorded, with issue 16's goal
for the size (:data:`GOALS`) and whether it is met. A process that only imports the command's
modules is timed once (``import_seconds``): the fixed start-up every size pays.

``--profile N`` also runs N jobs in this process under :mod:`cProfile`, doing what the command
does (load the YAML file, :func:`advisor.optimize` with the remedies priced, the JSON to a
string), and writes the :data:`PROFILE_TOP` entries of largest cumulative time to the results.

What is measured: ``--in-process`` (the earlier benchmark)
-----------------------------------------------------------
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

    python benchmarks/bench_optimize.py                        # 100 and 300 jobs, as a process
    python benchmarks/bench_optimize.py --sizes 100 300 1000 --profile 100
    python benchmarks/bench_optimize.py --sizes --profile 300  # the profile alone
    python benchmarks/bench_optimize.py --in-process           # the earlier benchmark

Options: ``--sizes`` (default 100 300; with ``--in-process`` 10 30 100), ``--time-limit``
(seconds for the mixed-integer solve; default none, with ``--in-process`` 60), ``--seed``
(default 0), ``--overload`` (default 3), ``--profile N``, ``--process-timeout`` (seconds after
which an advisor process is killed and its size recorded as ``timed out``; default none),
``--in-process``, ``--out`` (default
``benchmarks/results/optimize-process.json``; with ``--in-process``
``benchmarks/results/optimize.json``). The JSON holds the machine facts, the commit, the
settings and the per-size records; a table is printed (with ``--in-process``, with the growth of
wall time with N as the exponent a of ``seconds ~ N^a``). The command exits 1 when a size ends
without a plan, after writing the results; a plan that does not check out raises.
"""

from __future__ import annotations

import argparse
import cProfile
import datetime as dt
import json
import math
import os
import pstats
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
import yaml
from machine import machine_facts
from make_fleet import fleet_case
from numpy.typing import NDArray
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

import advisor
from advisor.case import Case, case_from_dict
from advisor.coefficients import Study
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.optimizer.status import MIP_REL_GAP  # the advisor's gap, given the baseline too

DEFAULT_SIZES = (10, 30, 100)
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "optimize.json"
#: Sizes and results file of the process benchmark (issue 16); 1000 jobs with ``--sizes``.
DEFAULT_PROCESS_SIZES = (100, 300)
DEFAULT_PROCESS_OUT = Path(__file__).resolve().parent / "results" / "optimize-process.json"
#: The checkout whose code the process runs (first on its PYTHONPATH).
REPO = Path(__file__).resolve().parent.parent
#: The case's prices (docs/case-format.md's example), so the hardware remedies are priced.
COSTS = {
    "currency": "USD",
    "lost_throughput_per_gpu_hour": 2.0,
    "energy_per_mwh": 60.0,
    "storage_power_per_kw_day": 0.12,
    "storage_energy_per_kwh_day": 0.10,
    "storage_round_trip_efficiency": 0.9,
}
#: The instructions' hardware remedies.
HARDWARE_ACTIONS = ("power floor", "storage")
#: Issue 16's goals per size: wall seconds of the process, its ratio to the baseline, and the
#: proven gap a plan that is not proven optimal must reach.
GOALS: dict[int, dict[str, float | None]] = {
    100: {"wall_seconds": 2.0, "ratio_to_baseline": 2.0, "gap_if_not_optimal": None},
    300: {"wall_seconds": 10.0, "ratio_to_baseline": None, "gap_if_not_optimal": None},
    1000: {"wall_seconds": 60.0, "ratio_to_baseline": None, "gap_if_not_optimal": 1e-3},
}
#: Profile entries kept (largest cumulative time first).
PROFILE_TOP = 40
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
    data: dict[str, Any], tensors: dict[str, NDArray], time_limit_s: float | None
) -> dict[str, Any]:
    r"""The plain MILP of the same problem, written directly for scipy's ``milp`` (HiGHS).

    Variables z_x (binary: job j(x) takes option x) and m_x (whole GPUs at it);
    :math:`\max \sum_x v_x m_x` s.t. :math:`\sum_{x \in j} z_x = 1`,
    :math:`\underline N_j z_x \le m_x \le \overline N_j z_x`, and every row
    :math:`\sum_x C_{rx} m_x / \Delta f_\max \le 1`; relative gap 1e-7, no time limit when
    ``time_limit_s`` is None. ``seconds`` is the solve, ``assemble_seconds`` the sparse matrices
    before it.
    """
    start_assembly = time.perf_counter()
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
    options: dict[str, Any] = {"mip_rel_gap": MIP_REL_GAP, "disp": False}
    if time_limit_s is not None:
        options["time_limit"] = time_limit_s
    assembled = time.perf_counter()
    res = milp(
        np.concatenate([np.zeros(x), -value]),
        constraints=LinearConstraint(a, lb, ub),
        integrality=np.ones(2 * x),
        bounds=Bounds(np.zeros(2 * x), np.concatenate([np.ones(x), hi])),
        options=options,
    )
    seconds = time.perf_counter() - assembled
    out: dict[str, Any] = {
        "seconds": seconds,
        "assemble_seconds": assembled - start_assembly,
        "status": int(res.status),
        "message": res.message,
    }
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


# ---- the whole process, as issue 16 measures it ----------------------------------------------
def case_file(data: dict[str, Any], folder: Path) -> Path:
    """Write the case, with :data:`COSTS` so that the hardware remedies are priced, as YAML."""
    path = folder / f"fleet{len(data['jobs'])}.yaml"
    text = yaml.safe_dump({**data, "costs": dict(COSTS)}, sort_keys=False, width=100)
    path.write_text(text, encoding="utf-8")
    return path


def advisor_command() -> list[str]:
    """How the ``advisor`` command is started: the console script beside this interpreter (what a
    user types), else the same entry point through this interpreter."""
    script = Path(sys.executable).with_name("advisor")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-c", "from advisor.cli import main; main()"]


def process_env() -> dict[str, str]:
    """This environment with the checkout that holds this file first on ``PYTHONPATH``, so the
    process runs the code under test, not an installed copy."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    return env


#: The JSON of a process stopped at ``--process-timeout``: no plan.
TIMED_OUT = {
    "status": "timed out",
    "objective": None,
    "upper_bound": None,
    "gap": None,
    "solve_seconds": None,
    "plan": [],
    "instructions": [],
    "remedies": None,
    "notes": [],
}


def run_advisor(
    path: Path,
    time_limit_s: float | None,
    timeout_s: float | None = None,
    gap: float | None = None,
) -> dict[str, Any]:
    """Time ``advisor optimize PATH --format json`` as a process; its exit code and JSON.

    A process still running after ``timeout_s`` is killed and recorded as ``timed out``;
    ``gap`` is passed as ``--gap``.
    """
    argv = [*advisor_command(), "optimize", str(path), "--format", "json"]
    if time_limit_s is not None:
        argv += ["--time-limit", f"{time_limit_s:g}"]
    if gap is not None:
        argv += ["--gap", f"{gap:g}"]
    start = time.perf_counter()
    try:
        done = subprocess.run(argv, capture_output=True, text=True, env=process_env(),
                              check=False, timeout=timeout_s)  # fmt: skip
    except subprocess.TimeoutExpired:  # subprocess.run has killed it
        wall = time.perf_counter() - start
        return {"argv": argv, "wall_seconds": wall, "exit_code": None, "output": TIMED_OUT}
    wall = time.perf_counter() - start
    if done.returncode not in (0, 1):  # 1: infeasible, a result; 2: bad input; 3: solver failed
        msg = f"{' '.join(argv)} exited {done.returncode}:\n{done.stderr[-4000:]}"
        raise RuntimeError(msg)
    return {
        "argv": argv,
        "wall_seconds": wall,
        "exit_code": done.returncode,
        "output": json.loads(done.stdout),
    }


def import_seconds() -> float:
    """Wall time of a process that only imports what ``advisor optimize`` imports (the command's
    fixed start-up cost, part of every size's wall time) [s]."""
    code = "import advisor.cli, advisor.optimizer.plan, advisor.remedies"
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=process_env(), check=True)
    return time.perf_counter() - start


def hardware_pricing(output: dict[str, Any]) -> dict[str, Any]:
    """Whether the hardware remedies are priced in the command's JSON: every power floor and
    store among the instructions has a ``cost_per_day``, and the whole request's ``remedies``
    are there."""
    hardware = [i for i in output["instructions"] if i["action"] in HARDWARE_ACTIONS]
    priced = [i for i in hardware if i.get("cost_per_day") is not None]
    return {
        "hardware_instructions": len(hardware),
        "hardware_instructions_priced": len(priced),
        "request_remedies": output.get("remedies") is not None,
        "priced": bool(hardware) and len(priced) == len(hardware) and bool(output.get("remedies")),
    }


def objective_agreement(advisor_out: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    r"""The advisor's and the baseline's objectives side by side.

    Both are proven within their gaps of their own bounds, so on the same programme
    :math:`|a - b| / \max(a, b) \le \max(g_a, g_b)`, up to HiGHS's feasibility tolerance (1e-6
    of a row, within which the baseline's plan may sit over the limit: the advisor fits its sizes
    to the exact rows). ``agree`` applies :data:`MIP_REL_GAP` or the larger reported gap.
    """
    a, b = advisor_out.get("objective"), base.get("value")
    if a is None or b is None:
        return {"relative_difference": None, "tolerance": None, "agree": None}
    rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
    tol = max(MIP_REL_GAP, advisor_out.get("gap") or 0.0, base.get("gap") or 0.0)
    return {
        "advisor": a,
        "baseline": b,
        "advisor_minus_baseline": a - b,
        "relative_difference": rel,
        "tolerance": tol,
        "agree": rel <= tol,
        "baseline_screen_safe": base.get("screen_safe"),
        "note": None
        if base.get("screen_safe", True)
        else "the baseline's plan is over the limit within HiGHS's feasibility tolerance (worst "
        f"row {base.get('worst_row_fraction_of_limit'):.7f} of it; the screen finds it unsafe): "
        "its value is not attainable, and its bound is the bound of that looser programme",
        "bounds": {"advisor": advisor_out.get("upper_bound"), "baseline": base.get("dual_bound")},
    }


def goal_met(
    goal: dict[str, Any] | None, wall: float, ratio: float | None, status: str, gap: float | None
) -> bool | None:
    """Whether a size meets its goal of :data:`GOALS` (None: no goal at this size)."""
    if goal is None:
        return None
    ok = wall <= goal["wall_seconds"]
    if goal.get("ratio_to_baseline") is not None:
        ok = ok and ratio is not None and ratio <= goal["ratio_to_baseline"]
    if status == "optimal":
        return ok
    limit = goal.get("gap_if_not_optimal")
    return ok and status == "feasible" and limit is not None and gap is not None and gap <= limit


def bench_process(n_jobs: int, args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """One size as issue 16 measures it: the whole ``advisor optimize`` process, its plan
    verified, then the plain MILP baseline (coefficients built, matrices assembled, solved) in
    the same run."""
    data = fleet_data(n_jobs, args.seed, args.overload)
    path = case_file(data, folder)
    run = run_advisor(path, args.time_limit, args.process_timeout)
    out = run["output"]
    verified = None
    if out["objective"] is not None and out["plan"]:
        plan = SimpleNamespace(plan=pd.DataFrame(out["plan"]), objective=out["objective"])
        verified = verify_plan(data, plan)
    start = time.perf_counter()
    tensors = option_tensors(data)
    tensor_seconds = time.perf_counter() - start
    base = milp_baseline(data, tensors, args.time_limit)
    base_seconds = tensor_seconds + base["assemble_seconds"] + base["seconds"]
    ratio = run["wall_seconds"] / base_seconds
    goal = GOALS.get(n_jobs)
    return {
        "jobs": n_jobs,
        "options_per_job": 1 + EXTRA_OPTIONS,
        "columns": n_jobs * (1 + EXTRA_OPTIONS),
        "case_bytes": path.stat().st_size,
        "advisor": {
            "command": " ".join([Path(run["argv"][0]).name, *run["argv"][1:]]),
            "wall_seconds": run["wall_seconds"],
            "exit_code": run["exit_code"],
            "status": out["status"],
            "objective": out["objective"],
            "upper_bound": out["upper_bound"],
            "gap": out["gap"],
            "solve_seconds": out["solve_seconds"],
            "notes": out["notes"],
            "remedies": hardware_pricing(out),
            "verification": verified,
        },
        "baseline": {**base, "tensor_seconds": tensor_seconds, "total_seconds": base_seconds},
        "ratio_advisor_to_baseline": ratio,
        "objective_agreement": objective_agreement(out, base),
        "goal": goal,
        "goal_met": goal_met(goal, run["wall_seconds"], ratio, out["status"], out["gap"]),
    }


def profile_size(n_jobs: int, args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """One size in this process under cProfile, doing what the command does (load the YAML
    file, :func:`advisor.optimize` with the remedies priced, the JSON written to a string):
    the :data:`PROFILE_TOP` entries of largest cumulative time."""
    from advisor.case import load_case
    from advisor.optimizer import optimize

    path = case_file(fleet_data(n_jobs, args.seed, args.overload), folder)

    def command() -> str:
        result = optimize(load_case(str(path)), time_limit_s=args.time_limit)
        return json.dumps(result.to_dict(), indent=2, allow_nan=False)

    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.runcall(command)
    wall = time.perf_counter() - start
    entries = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    rows = [
        {
            "function": f"{_short(file)}:{line}({name})",
            "ncalls": ncalls,
            "tottime_s": tottime,
            "cumtime_s": cumtime,
        }
        for (file, line, name), (_, ncalls, tottime, cumtime, _) in entries.items()
    ]
    rows.sort(key=lambda r: -r["cumtime_s"])
    return {
        "jobs": n_jobs,
        "what": "load_case(file); optimize(case, time_limit_s); json.dumps(result.to_dict())",
        "wall_seconds_under_profile": wall,
        "top_cumulative": rows[:PROFILE_TOP],
    }


def _short(file: str) -> str:
    """A profiled file's path from the checkout or site-packages down (shorter JSON)."""
    for root in (str(REPO) + os.sep, "site-packages" + os.sep):
        if root in file:
            return file.split(root, 1)[1]
    return file


def process_summary(result: dict[str, Any]) -> str:
    """The process table: the advisor against the baseline, per size; the profile's top."""
    head = (
        f"{'jobs':>5} {'status':<10} {'gap':>8} {'advisor s':>9} {'baseline s':>10} "
        f"{'ratio':>6} {'objective':>14} {'rel diff':>8} {'agree':>5} {'priced':>6} "
        f"{'goal':>18} {'met':>5}"
    )
    lines = [head, "-" * len(head)]
    lines_end = [
        f"a process that only imports the command's modules: {result['import_seconds']:.2f} s"
    ]
    for s in result["sizes"]:
        a, agree, goal = s["advisor"], s["objective_agreement"], s["goal"]
        goal_text = "-"
        if goal is not None:
            goal_text = f"<= {goal['wall_seconds']:g} s"
            if goal.get("ratio_to_baseline") is not None:
                goal_text += f", <= {goal['ratio_to_baseline']:g}x"
        lines.append(
            f"{s['jobs']:>5} {a['status']:<10} {_num(a['gap'], '8.1e')} "
            f"{a['wall_seconds']:>9.2f} {s['baseline']['total_seconds']:>10.2f} "
            f"{s['ratio_advisor_to_baseline']:>6.2f} {_num(a['objective'], '14,.1f')} "
            f"{_num(agree['relative_difference'], '8.1e')} {agree['agree']!s:>5} "
            f"{a['remedies']['priced']!s:>6} {goal_text:>18} {s['goal_met']!s:>5}"
        )
    lines += lines_end
    prof = result.get("profile")
    if prof:
        lines.append(
            f"profile of {prof['jobs']} jobs in this process "
            f"({prof['wall_seconds_under_profile']:.1f} s under cProfile); cumulative, own, where:"
        )
        for r in prof["top_cumulative"][:15]:
            lines.append(f"  {r['cumtime_s']:8.2f} s {r['tottime_s']:8.2f} s  {r['function']}")
    return "\n".join(lines)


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
        description="Time the whole `advisor optimize CASE --format json` process against a plain "
        "scipy MILP of the same fleet (issue 16); with --in-process, the optimiser's plan against "
        "the naive remedy and the LP baselines."
    )
    p.add_argument(
        "--sizes",
        type=int,
        nargs="*",
        default=None,
        help=f"fleet sizes (jobs); default {' '.join(map(str, DEFAULT_PROCESS_SIZES))}, "
        f"with --in-process {' '.join(map(str, DEFAULT_SIZES))}",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="mixed-integer time limit per solve [s]; default none (proven optimal), "
        "with --in-process 60",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the fleets")
    p.add_argument(
        "--overload",
        type=float,
        default=3.0,
        help="requested fleet's worst row as a multiple of the limit",
    )
    p.add_argument(
        "--profile",
        type=int,
        default=None,
        metavar="JOBS",
        help="also run this size in this process under cProfile (top cumulative entries)",
    )
    p.add_argument(
        "--process-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="kill an advisor process still running after this long; recorded as timed out",
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="the earlier benchmark: advisor.optimize in this process, the naive remedy, the LPs",
    )
    p.add_argument("--out", type=Path, default=None, help="JSON results file")
    args = p.parse_args(argv)
    if args.sizes is None:
        args.sizes = list(DEFAULT_SIZES if args.in_process else DEFAULT_PROCESS_SIZES)
    if args.in_process and args.time_limit is None:
        args.time_limit = 60.0
    if args.out is None:
        args.out = DEFAULT_OUT if args.in_process else DEFAULT_PROCESS_OUT
    if not args.sizes and args.profile is None:
        p.error("nothing to run: give --sizes or --profile")
    if args.sizes and min(args.sizes) < 1:
        p.error("--sizes must be at least 1")
    if args.profile is not None and (args.profile < 1 or args.in_process):
        p.error("--profile takes a size of at least 1, and not with --in-process")
    if args.time_limit is not None and not args.time_limit > 0:
        p.error("--time-limit must be positive")
    if not args.overload > 0:
        p.error("--overload must be positive")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (the process one, or ``--in-process``), write the JSON, print it."""
    args = parse_args(argv)
    return main_in_process(args, argv) if args.in_process else main_process(args, argv)


def main_process(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """Issue 16's measurement: each size's whole ``advisor optimize`` process and baseline."""
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    load_before = list(os.getloadavg())
    commit = git_commit()  # at the start: the code that runs
    facts = machine_facts()
    imports = import_seconds()
    sizes = []
    profile = None
    with tempfile.TemporaryDirectory(prefix="bench-optimize-") as tmp:
        for n in args.sizes:
            sizes.append(bench_process(n, args, Path(tmp)))
            s = sizes[-1]
            print(
                f"{n} jobs: {s['advisor']['status']}, advisor {s['advisor']['wall_seconds']:.2f} s,"
                f" baseline {s['baseline']['total_seconds']:.2f} s "
                f"(x{s['ratio_advisor_to_baseline']:.2f}), objectives agree "
                f"{s['objective_agreement']['agree']}",
                file=sys.stderr,
                flush=True,
            )
        if args.profile is not None:
            profile = profile_size(args.profile, args, Path(tmp))
    result = {
        "benchmark": "bench_optimize (process)",
        "timestamp_utc": started,
        "command": " ".join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])]),
        "commit": commit,
        "machine": facts,
        "settings": {
            "sizes": args.sizes,
            "time_limit_s": args.time_limit,
            "seed": args.seed,
            "overload": args.overload,
            "options_per_job": 1 + EXTRA_OPTIONS,
            "mip_rel_gap": MIP_REL_GAP,
            "costs": dict(COSTS),
            "grid": "benchmarks/make_fleet.py: four areas, three modes, envelope rule, 50 mHz",
            "timer": "time.perf_counter around the advisor process (start to exit) and around "
            "the baseline's tensors, assembly and solve in this process; one run per size",
            "load_average_before": load_before,
        },
        "import_seconds": imports,
        "sizes": sizes,
        "profile": profile,
        "load_average_after": list(os.getloadavg()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(process_summary(result))
    print(f"results written to {args.out}")
    no_plan = [s["jobs"] for s in sizes if s["advisor"]["verification"] is None]
    if no_plan:
        print(f"bench_optimize: no plan for {no_plan} jobs (see status and notes)", file=sys.stderr)
        return 1
    return 0


def git_commit() -> str | None:
    """The checkout's commit (with ``+dirty`` for uncommitted changes), or None outside git."""
    try:
        git = ["git", "-C", str(REPO)]
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run([*git, "status", "--porcelain"], capture_output=True, text=True,
                               check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")


def main_in_process(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """The earlier benchmark (``--in-process``): write the JSON, print the summary."""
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
