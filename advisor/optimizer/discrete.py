"""The discrete plan as a mixed-integer linear programme, and its convex relaxation.

Columns are schedule options x (each of one job j(x)); rows r are (mode, observed area) pairs.

.. math::

    \\max \\sum_x v_x m_x \\quad \\text{s.t.} \\quad
    \\sum_{x \\in j} z_x = 1,\\;
    \\underline N_j z_x \\le m_x \\le \\overline N_j z_x,\\;
    \\sum_x C_{r x} m_x \\le \\Delta f_\\max \\;\\forall r,

with :math:`z_x \\in \\{0, 1\\}` the choice of option, :math:`m_x` the GPUs at it (whole
numbers), :math:`v_x = p_j \\min(1, \\theta_x)` and :math:`C_{rx}` the per-GPU deviation of the
option under the case's rule. Solved through cvxpy: HiGHS for the mixed-integer programme,
Clarabel for the relaxation (:math:`z \\in [0, 1]`, :math:`m` real), whose optimum is an upper
bound of the integer one. Statuses go through :mod:`advisor.optimizer.status`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from . import status as st

__all__ = ["FIT_RTOL", "Programme", "Solution", "fit_sizes", "quiet_stdout"]

#: A plan meets a row when its deviation is within this relative round-off of the limit: the
#: floating-point error of summing the screening core's numbers, nothing more.
FIT_RTOL = 1e-12


def fit_sizes(
    deviation: NDArray, sizes: NDArray, smallest: NDArray, limit_hz: float
) -> NDArray | None:
    """Whole sizes that meet every row exactly, shedding as few GPUs as needed.

    Solvers meet constraints to their tolerances (HiGHS: 1e-7 of the limit); a plan is only
    reported once it meets them in exact arithmetic of the screening core's numbers. While a row
    is over, the job loading it most among those above their smallest size sheds just enough.

    Parameters
    ----------
    deviation : numpy.ndarray
        Per-GPU deviation of each job at its planned schedule, shape (R, J) [Hz].
    sizes, smallest : numpy.ndarray
        Planned and smallest admissible sizes, shape (J,) [GPUs].
    limit_hz : float
        The limit [Hz].

    Returns
    -------
    numpy.ndarray or None
        The fitted whole sizes, or None if shedding down to the smallest sizes cannot fit.
    """
    sizes = np.floor(np.asarray(sizes, float) + 1e-6)
    sizes = np.maximum(sizes, smallest)
    for _ in range(10 * sizes.size + 10):
        excess = deviation @ sizes - limit_hz
        if np.all(excess <= FIT_RTOL * limit_hz):
            return sizes.astype(int)
        worst = int(np.argmax(excess))
        room = (sizes > smallest) & (deviation[worst] > 0)
        if not room.any():
            return None
        j = int(np.argmax(np.where(room, deviation[worst] * sizes, -np.inf)))
        need = max(1.0, np.ceil(excess[worst] / deviation[worst, j]))
        sizes[j] = max(smallest[j], sizes[j] - need)
    return None


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence the process's standard output at the file-descriptor level.

    HiGHS and IPOPT print banners from C++ straight to descriptor 1, past ``sys.stdout``;
    the command's JSON must not be mixed with them. cvxpy's warnings about inaccurate solutions
    are silenced too: the status says so, and :mod:`advisor.optimizer.status` maps it.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file (a test runner's buffer)
        fd = 1
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull, warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)


@dataclass(frozen=True)
class Solution:
    """The outcome of one solve.

    Attributes
    ----------
    status : str
        An advisor status (:mod:`advisor.optimizer.status`).
    objective : float or None
        Objective value at the returned point.
    bound : float or None
        A proven upper bound of the programme solved (the relaxation's optimum, or HiGHS's MIP
        dual bound), None when there is none.
    z, m : numpy.ndarray or None
        Option choice (0/1, or fractional for a relaxation) and GPUs per option.
    seconds : float
        Wall time of the solve [s].
    detail : str
        The solver's own status, for the record.
    """

    status: str
    objective: float | None
    bound: float | None
    z: NDArray | None
    m: NDArray | None
    seconds: float
    detail: str


@dataclass(frozen=True)
class Programme:
    """The data of the plan's programme.

    Attributes
    ----------
    deviation : numpy.ndarray
        :math:`C`, per-GPU deviation of each option on each row, shape (R, X) [Hz].
    limit_hz : float
        :math:`\\Delta f_\\max` [Hz].
    value : numpy.ndarray
        :math:`v_x`, objective weight of one GPU at each option, shape (X,).
    job : numpy.ndarray of int
        Job of each option, shape (X,).
    smallest, largest : numpy.ndarray
        Size bounds of each job, shape (J,) [GPUs].
    """

    deviation: NDArray
    limit_hz: float
    value: NDArray
    job: NDArray
    smallest: NDArray
    largest: NDArray

    @property
    def n_jobs(self) -> int:
        return int(self.smallest.size)

    def _model(self, relaxed: bool):
        x = self.job.size
        z = cp.Variable(x, name="z", nonneg=True) if relaxed else cp.Variable(x, boolean=True)
        m = cp.Variable(x, name="m", nonneg=True) if relaxed else cp.Variable(x, integer=True)
        assign = sp.csr_matrix((np.ones(x), (self.job, np.arange(x))), shape=(self.n_jobs, x))
        lo, hi = self.smallest[self.job], self.largest[self.job]
        # rows scaled by the limit: deviations become fractions of the limit, near 1
        rows = np.flatnonzero(np.any(self.deviation > 0, axis=1))
        scaled = self.deviation[rows] / self.limit_hz
        cons = [assign @ z == 1, m >= cp.multiply(lo, z), m <= cp.multiply(hi, z)]
        if relaxed:
            cons.append(z <= 1)
        if rows.size:
            cons.append(scaled @ m <= 1.0)
        return z, m, cons

    def solve(
        self,
        time_limit_s: float | None = None,
        move_cost: NDArray | None = None,
        value_at_least: float | None = None,
        node_limit: int | None = None,
    ) -> Solution:
        """Solve the mixed-integer programme with HiGHS.

        Parameters
        ----------
        time_limit_s : float, optional
            Wall-time limit of the solver [s].
        move_cost, value_at_least : optional
            The tie-break stage: minimise ``move_cost @ z`` among the plans whose value is at
            least ``value_at_least``.
        node_limit : int, optional
            Branch-and-bound nodes HiGHS may explore (``mip_max_nodes``): unlike a wall-time
            limit, the same on every machine and under any load.
        """
        z, m, cons = self._model(relaxed=False)
        if move_cost is not None:
            cons.append((self.value / self.value_scale) @ m >= value_at_least / self.value_scale)
            problem = cp.Problem(cp.Minimize(move_cost @ z), cons)
        else:
            problem = cp.Problem(cp.Maximize((self.value / self.value_scale) @ m), cons)
        opts = {
            "mip_rel_gap": st.MIP_REL_GAP,
            # rows are fractions of the limit: meet them to 1e-9, so that whole sizes rarely
            # need fitting afterwards (fit_sizes)
            "mip_feasibility_tolerance": 1e-9,
            "primal_feasibility_tolerance": 1e-9,
            "output_flag": False,
            "log_to_console": False,
        }
        if time_limit_s is not None:
            opts["time_limit"] = float(max(time_limit_s, 0.01))
        if node_limit is not None:  # a budget that does not depend on the machine's load
            opts["mip_max_nodes"] = int(node_limit)
        start = time.perf_counter()
        try:
            with quiet_stdout():
                problem.solve(solver=cp.HIGHS, **opts)
        except cp.SolverError as err:
            return Solution(
                st.FAILED, None, None, None, None, time.perf_counter() - start, str(err)
            )
        seconds = time.perf_counter() - start
        info = problem.solver_stats.extra_stats if problem.solver_stats else None
        gap = getattr(info, "mip_gap", None)
        proven = gap is not None and np.isfinite(gap) and gap <= st.MIP_REL_GAP * 1.0001
        status = st.from_cvxpy(problem.status, proven=proven)
        # a time limit before any incumbent still returns a (meaningless) point: HiGHS says so in
        # its primal solution status (2 = feasible)
        has_point = getattr(info, "primal_solution_status", 2) == 2
        if not st.has_solution(status) or not has_point or z.value is None or m.value is None:
            detail = str(problem.status) + ("" if has_point else ", no incumbent")
            status = status if status == st.INFEASIBLE else st.FAILED
            return Solution(
                status, None, self._dual_bound(info, move_cost), None, None, seconds, detail
            )
        zv = np.round(z.value)
        mv = np.round(m.value)
        if not np.allclose(np.bincount(self.job, weights=zv, minlength=self.n_jobs), 1.0):
            return Solution(st.FAILED, None, None, None, None, seconds, "malformed point")
        objective = float(self.value @ mv)
        bound = self._dual_bound(info, move_cost)
        return Solution(status, objective, bound, zv, mv, seconds, str(problem.status))

    @property
    def value_scale(self) -> float:
        """Objective weights are divided by this (their largest) inside the solvers."""
        top = float(np.max(np.abs(self.value))) if self.value.size else 1.0
        return top if top > 0 else 1.0

    def _dual_bound(self, info, move_cost) -> float | None:
        """HiGHS's proven MIP bound of the objective (it minimises the negative value)."""
        scale = self.value_scale
        if move_cost is not None or info is None:
            return None
        dual = getattr(info, "mip_dual_bound", None)
        if dual is None or not np.isfinite(dual):
            return None
        return float(-dual) * scale

    def relax(self) -> Solution:
        """Solve the convex (LP) relaxation with Clarabel: an upper bound of :meth:`solve`."""
        z, m, cons = self._model(relaxed=True)
        problem = cp.Problem(cp.Maximize((self.value / self.value_scale) @ m), cons)
        start = time.perf_counter()
        try:
            with quiet_stdout():
                problem.solve(solver=cp.CLARABEL)
        except (cp.SolverError, ValueError, ArithmeticError) as err:
            return Solution(
                st.FAILED, None, None, None, None, time.perf_counter() - start, str(err)
            )
        seconds = time.perf_counter() - start
        status = st.from_cvxpy(problem.status)
        if status != st.OPTIMAL:
            # an inaccurate relaxation is no bound; an infeasible one proves the MILP infeasible
            return Solution(status, None, None, None, None, seconds, str(problem.status))
        value = float(problem.value) * self.value_scale
        rows = np.flatnonzero(np.any(self.deviation > 0, axis=1))
        dual = cons[-1].dual_value if rows.size else np.zeros(0)
        y = np.zeros(0) if dual is None else np.asarray(dual) * self.value_scale
        bound = self.lagrangian_bound(y)
        return Solution(status, value, bound, z.value, m.value, seconds, str(problem.status))

    def lagrangian_bound(self, y: NDArray) -> float:
        r"""An upper bound from any multipliers ``y >= 0`` of the (scaled) deviation rows.

        Weak duality, evaluated exactly in floating point: with the rows priced at ``y``, each
        job takes its best option alone, at its largest size if the priced value is positive
        and at its smallest otherwise, so
        :math:`\sum_r y_r + \sum_j \max_x (v_x - w_x) N_x` bounds every plan, integer or not,
        whatever the accuracy of the solver that produced ``y`` (the interior-point optimum
        itself is only accurate to its tolerances, and is not used as the bound).
        """
        rows = np.flatnonzero(np.any(self.deviation > 0, axis=1))
        y = np.clip(np.asarray(y, float), 0.0, None)
        w = (self.deviation[rows] / self.limit_hz).T @ y if rows.size else 0.0
        priced = self.value - w
        lo, hi = self.smallest[self.job], self.largest[self.job]
        best_per_option = np.where(priced > 0, priced * hi, priced * lo)
        best = np.full(self.n_jobs, -np.inf)
        np.maximum.at(best, self.job, best_per_option)
        total = float(np.sum(y) + np.sum(best))
        return total + 1e-12 * abs(total)
