"""Helpers that make the placement programme easier: a rounding that respects every row.

The plan's rounding (``plan._round``) takes each job's heaviest option at a vertex of the
relaxation and solves the sizes' LP at those options. Without sites this lands within about
1e-5 of the optimum; with a site axis the jobs that the vertex splits are often split between
sites whose capacities bind, and a job of fixed size (``min_gpus`` = ``gpus``) sent whole to
its heavier site pushes the others off a capacity or a mode's row: on the placement
benchmark's 30 jobs x 4 sites x 12 options the rounding kept 92.8 % of the relaxation's value
(7.2 % gap, where 0.04 % separates the relaxation from the optimum), which left the exact
restriction almost the whole programme.

:func:`dive` rounds by diving on the relaxation instead: while some job's choice is split at
the vertex, the largest such job is fixed to the one of its options (among those the vertex
uses) whose LP, re-solved with the job fixed, is worth most; the LP is re-solved warm by
HiGHS's dual simplex after each change of bounds. At the end every job has one option, so the
plan's rounding (``plan._round``) needs only to floor at most as many sizes as there are rows.
Every point the dive visits is a point of the relaxation restricted by fixings, so its value
is at most the relaxation's and its final point is a plan of whole options: nothing here is a
bound, only an incumbent, and the proofs (:meth:`Programme.restrict`, HiGHS's bound) are
unchanged.
"""

from __future__ import annotations

import time

import highspy
import numpy as np

from . import status as st
from .discrete import Programme, Solution, quiet_stdout

__all__ = ["DIVE_STEPS", "DIVE_TOL", "DIVE_TRIES", "dive", "rounding_start"]

#: A choice ``z_x`` above this (and below 1 - it) counts as split.
DIVE_TOL = 1e-7
#: Options of a split job tried at each step (the vertex's heaviest first).
DIVE_TRIES = 1
BATCH = 1
#: Fixings the plan's dive may make (:func:`rounding_start`).
DIVE_STEPS = 400


def _split_jobs(prog: Programme, z: np.ndarray) -> np.ndarray:
    """The jobs whose choice is spread over more than one option at ``z``."""
    used = (z > DIVE_TOL).astype(int)
    return np.flatnonzero(np.bincount(prog.job, weights=used, minlength=prog.n_jobs) > 1)


def dive(prog: Programme, start: Solution, max_steps: int | None = None) -> Solution:
    """A point of the relaxation with one option per job, found by diving (module doc).

    Parameters
    ----------
    prog : Programme
        The programme.
    start : Solution
        A point of its relaxation (the vertex, :meth:`Programme.vertex`), whose split jobs are
        dived on first, heaviest option first.
    max_steps : int, optional
        Stop diving after this many fixings (a budget of work, the same on every machine, so
        that plans do not depend on the machine's load); the point reached is returned (jobs
        still split are left to ``plan._round``'s heaviest option).

    Returns
    -------
    Solution
        ``z`` one-hot on the jobs fixed (and the LP's values on the others), ``m`` the LP's
        sizes [GPUs], ``objective`` the LP's value at the last point, no bound; ``start``
        itself when HiGHS fails or ``start`` has no point.
    """
    if start.z is None or start.m is None:
        return start
    begin = time.perf_counter()
    x = prog.job.size
    lp = prog._highs_lp(np.concatenate([np.zeros(x), -prog.value / prog.value_scale]), None, 0)
    lp.integrality_ = []
    _, hi_m = prog.sizes()
    with quiet_stdout():
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("log_to_console", False)
        h.setOptionValue("presolve", "off")
        if h.passModel(lp) != highspy.HighsStatus.kOk:
            return start
        if start.basis is not None:
            h.setBasis(start.basis)
        if not _run(h):
            return start
        z, m = _point(h, x)
        done = np.zeros(prog.n_jobs, dtype=bool)
        steps = 0
        while max_steps is None or steps < max_steps:
            steps += 1
            split = [j for j in _split_jobs(prog, z) if not done[j]]
            if not split:
                break
            split.sort(key=lambda k: -prog.largest[k])
            if BATCH > 1 or DIVE_TRIES == 1:
                pick = split[:BATCH]
                heaviest = [
                    xs[np.argmax(z[xs])] for xs in (np.flatnonzero(prog.job == j) for j in pick)
                ]
                _fix_many(h, x, prog, np.array(heaviest), hi_m)
                if not _run(h):
                    return start
                done[pick] = True
                z, m = _point(h, x)
                continue
            j = split[0]
            xs = np.flatnonzero(prog.job == j)
            tried = xs[np.argsort(-z[xs], kind="stable")][:DIVE_TRIES]
            tried = tried[z[tried] > DIVE_TOL]
            best, best_value = None, -np.inf
            for cand in tried:
                _fix(h, x, xs, cand, hi_m)
                if _run(h) and -h.getInfo().objective_function_value > best_value:
                    best, best_value = cand, -h.getInfo().objective_function_value
            if best is None:
                return start
            if best != tried[-1]:
                _fix(h, x, xs, best, hi_m)
                if not _run(h):
                    return start
            done[j] = True
            z, m = _point(h, x)
    value = float(prog.value @ m)
    return Solution(st.FEASIBLE, value, None, z, m, time.perf_counter() - begin, "dive")


def _fix_many(h: highspy.Highs, x: int, prog: Programme, chosen: np.ndarray, hi_m) -> None:
    """Each job of an option in ``chosen`` at that option only (:func:`_fix`), in one change."""
    xs = np.flatnonzero(np.isin(prog.job, prog.job[chosen]))
    if not xs.size:
        return
    on = np.isin(xs, chosen)
    cols = np.concatenate([xs, x + xs]).astype(np.int32)
    lower = np.concatenate([on.astype(float), np.zeros(xs.size)])
    upper = np.concatenate([on.astype(float), np.where(on, hi_m[xs], 0.0)])
    h.changeColsBounds(cols.size, cols, lower, upper)


def _run(h: highspy.Highs) -> bool:
    """Solve the LP in ``h`` (warm); whether it ended optimal."""
    return h.run() == highspy.HighsStatus.kOk and h.getModelStatus().name == "kOptimal"


def _point(h: highspy.Highs, x: int) -> tuple[np.ndarray, np.ndarray]:
    """The LP's (z, m)."""
    col = np.asarray(h.getSolution().col_value, float)
    return col[:x], col[x:]


def _fix(h: highspy.Highs, x: int, xs: np.ndarray, chosen: int, hi_m: np.ndarray) -> None:
    """Job of options ``xs`` at option ``chosen`` only (``z`` = 1 there, 0 and no GPU elsewhere;
    its size keeps its bounds, through the rows ``lo z <= m <= hi z``)."""
    cols = np.concatenate([xs, x + xs]).astype(np.int32)
    lower = np.concatenate([(xs == chosen).astype(float), np.zeros(xs.size)])
    upper = np.concatenate([(xs == chosen).astype(float), np.where(xs == chosen, hi_m[xs], 0.0)])
    h.changeColsBounds(cols.size, cols, lower, upper)


def rounding_start(prog: Programme, start: Solution, placing: bool) -> Solution:
    """The point the plan's rounding (``plan._round``) starts from.

    With a placement (``placing``) the :func:`dive` from ``start``; without one, ``start``
    itself (the vertex's rounding is already within about 1e-5 of the optimum there, and the
    dive's LPs would cost the issue-16 fleets seconds).
    """
    return dive(prog, start, max_steps=DIVE_STEPS) if placing else start
