"""Helpers that make the placement programme easier: a rounding that respects every row.

The plan's rounding (``plan._round``) takes each job's heaviest option at a vertex of the
relaxation and solves the sizes' LP at those options. Without sites this lands within about
1e-5 of the optimum. With a site axis the jobs that the vertex splits are often split between
sites whose capacities bind, and a job sent whole to its heavier site (one of fixed size,
``min_gpus`` = ``gpus``, above all) pushes the others off a capacity or a mode's row. On the
placement benchmark (``benchmarks/bench_placement.py``) the vertex's rounding was 2.3 % below
the relaxation's optimum on 30 jobs x 3-5 sites, 8.0 % on the same jobs at 4 sites each and
0.69 % on 100 jobs x 4 sites, where the best plan found in 300 s is 0.011 % below it; the
exact restriction (:meth:`Programme.restrict`) then keeps most of the programme, and HiGHS
spends its time finding the incumbent the rounding should have given.

:func:`dive` rounds by diving on the relaxation instead. While some job's choice is split
(``z`` spread over more than one option), the split job of largest request is fixed to its
heaviest option at the current point (its other options' weights fixed to 0 in the hull LP,
:meth:`Programme.hull_lp`, so that its own row puts it whole there), and the LP is solved again,
warm, by HiGHS's dual simplex from the last basis (the vertex's own to begin with,
:attr:`Solution.basis`). Sizes stay continuous and every job not fixed stays
free, so the others re-balance around each fixing. When no job is split every job has one
option, and the plan's rounding needs only to floor at most as many sizes as there are rows.

Nothing here is a bound or a restriction: every point of the dive is a point of the
relaxation with some choices fixed, its last point is handed to ``plan._round`` as an
incumbent, and the proofs (the Lagrangian bound and :meth:`Programme.restrict`, HiGHS's MIP
bound) are those of the programme, unchanged.

Measured (2 shared vCPUs, load 4-5; the plan's rounding of the dive's point, below the
relaxation's optimum; fixings made, seconds):

=====================  ========  ==========  ==========  ===========  ===========
fleet                  vertex    10 fixings  25          50           all (~100+)
=====================  ========  ==========  ==========  ===========  ===========
100 jobs x 4 sites     0.69 %    0.28 %      0.22 %      0.080 %      0.070 %
                                 0.3 s       0.6 s       1.1 s        2.4 s
300 jobs x 3-5 sites   0.13 %                0.054 %     0.048 %      0.006 %
                                             2.0 s       3.6 s        18.7 s
=====================  ========  ==========  ==========  ===========  ===========

(Measured on the one-hot LP, lo z <= m <= hi z, before the dive moved to the hull LP of the
same relaxation in J + R rows for J + 2X + R; on 100 jobs x 4 sites the vertex
takes 0.24 s for 0.69 s and the 50 fixings about 0.5 s for 0.7 s.)

The plan's dive (:func:`rounding_start`) makes at most :data:`DIVE_STEPS` fixings: a budget
of work rather than of time, so that the plan does not depend on the machine's load.
"""

from __future__ import annotations

import time

import highspy
import numpy as np

from . import status as st
from .discrete import Programme, Solution, quiet_stdout

__all__ = ["DIVE_STEPS", "DIVE_TOL", "dive", "rounding_start"]

#: A choice ``z_x`` above this counts as used (a job with two used options is split).
DIVE_TOL = 1e-7
#: Fixings the plan's dive makes at most (module doc).
DIVE_STEPS = 50


def split_jobs(prog: Programme, z: np.ndarray) -> np.ndarray:
    """The jobs whose choice is spread over more than one option at ``z``."""
    used = (np.asarray(z) > DIVE_TOL).astype(float)
    return np.flatnonzero(np.bincount(prog.job, weights=used, minlength=prog.n_jobs) > 1)


def dive(prog: Programme, start: Solution, max_steps: int | None = None) -> Solution:
    """A point of the relaxation with one option per job, found by diving (module doc).

    Parameters
    ----------
    prog : Programme
        The programme.
    start : Solution
        A point of its relaxation: the vertex (:meth:`Programme.vertex`, whose basis the first
        solve starts from) or any other (the first solve then starts cold).
    max_steps : int, optional
        Fixings made at most; the point reached is returned, its jobs still split left to
        ``plan._round``'s heaviest option. None: until no job is split.

    Returns
    -------
    Solution
        ``z`` (one option per job once the dive has ended, the LP's values otherwise), ``m``
        the LP's sizes [GPUs], ``objective`` their value; no bound. ``start`` itself when the
        LP cannot be solved (HiGHS's error, or a fixing that leaves no point).
    """
    if start.z is None or start.m is None:
        return start
    begin = time.perf_counter()
    x = prog.job.size
    lp = prog.hull_lp()
    with quiet_stdout():
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("log_to_console", False)
        if h.passModel(lp) != highspy.HighsStatus.kOk:
            return start
        if start.basis is not None:
            h.setBasis(start.basis)
        if not _run(h):
            return start
        z, m = prog.hull_point(h.getSolution().col_value)
        steps = 0
        # a fixed job cannot split again, so at most one fixing per job
        budget = prog.n_jobs if max_steps is None else min(max_steps, prog.n_jobs)
        while steps < budget:
            split = split_jobs(prog, z)
            if not split.size:
                break
            j = int(split[np.argmax(prog.largest[split])])
            options = np.flatnonzero(prog.job == j)
            _fix(h, x, options, int(options[np.argmax(z[options])]))
            if not _run(h):
                return start
            z, m = prog.hull_point(h.getSolution().col_value)
            steps += 1
    return Solution(st.FEASIBLE, float(prog.value @ m), None, z, m,
                    time.perf_counter() - begin, f"dive, {steps} fixings")  # fmt: skip


def rounding_start(prog: Programme, start: Solution, placing: bool) -> Solution:
    """The point the plan's rounding (``plan._round``) starts from.

    With a placement (``placing``), the :func:`dive` from ``start`` within
    :data:`DIVE_STEPS` fixings; without one, ``start`` itself (the vertex's rounding is within
    about 1e-5 of the optimum there, and the issue-16 fleets would pay the dive's LPs).
    """
    return dive(prog, start, max_steps=DIVE_STEPS) if placing else start


def _run(h: highspy.Highs) -> bool:
    """Solve the LP held by ``h`` (warm from its last basis); whether it ended optimal."""
    return h.run() == highspy.HighsStatus.kOk and h.getModelStatus().name == "kOptimal"


def _fix(h: highspy.Highs, x: int, options: np.ndarray, chosen: int) -> None:
    """The job of ``options`` at ``chosen`` only: the weights ``a, b`` of its other options
    fixed to 0 (:meth:`Programme.hull_lp`); its own row then puts all its weight on
    ``chosen``, whose size keeps its bounds."""
    other = options[options != chosen]
    cols = np.concatenate([other, x + other]).astype(np.int32)
    h.changeColsBounds(cols.size, cols, np.zeros(cols.size), np.zeros(cols.size))
