"""The discrete plan as a mixed-integer linear programme, and its convex relaxation.

Columns are schedule options x (each of one job j(x)); rows r are (mode, observed area) pairs.

.. math::

    \\max \\sum_x v_x m_x \\quad \\text{s.t.} \\quad
    \\sum_{x \\in j} z_x = 1,\\;
    \\underline N_j z_x \\le m_x \\le \\overline N_j z_x,\\;
    \\sum_x C_{r x} m_x \\le \\Delta f_\\max \\;\\forall r,

with :math:`z_x \\in \\{0, 1\\}` the choice of option, :math:`m_x` the GPUs at it (whole
numbers), :math:`v_x = p_j \\min(1, \\theta_x)` and :math:`C_{rx}` the per-GPU deviation of the
option under the case's rule. The mixed-integer programme is built once as sparse matrices and
handed to HiGHS directly (highspy: cvxpy's canonicalisation of 2 400 columns cost more than small
solves); the relaxation (:math:`z \\in [0, 1]`, :math:`m` real), whose optimum is an upper bound of
the integer one, is solved through cvxpy with Clarabel. :meth:`Programme.restrict` drops the
columns and sizes that no plan worth a given value can use (a Lagrangian argument, exact), which
leaves HiGHS a programme a fifth of the size. Statuses go through :mod:`advisor.optimizer.status`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace

import cvxpy as cp
import highspy
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from . import status as st

__all__ = [
    "FIT_RTOL",
    "ROW_MARGIN",
    "ROW_UNITS",
    "Programme",
    "Solution",
    "fit_sizes",
    "quiet_stdout",
]

#: A plan is kept this share of the limit inside it on every row (in the optimiser's sums), so
#: that the screening core's own sums of the same numbers, in another order, find it within the
#: limit too (the screen's verdict has no tolerance: a plan on the limit to the last bit was once
#: called unsafe by it).
FIT_RTOL = 1e-12

#: The mixed-integer programme's rows hold each deviation this share of the limit inside it:
#: beyond HiGHS's feasibility tolerance (1e-10 of the limit, :data:`ROW_UNITS`), so that every
#: point HiGHS returns meets :data:`FIT_RTOL` without shedding a GPU (which would cost the
#: proof of optimality). "Optimal" is then proven among the plans that keep every row 1e-9 of
#: the limit inside it; a plan between would exceed the limit by less than a part in 1e9 of it.
ROW_MARGIN = 1e-9

#: The deviation rows are handed to HiGHS in units of 1/ROW_UNITS of the limit (right-hand side
#: ROW_UNITS): its absolute feasibility tolerances (1e-6 primal and MIP) are then 1e-10 of the
#: limit, so that whole sizes rarely need fitting afterwards (:func:`fit_sizes`), without the
#: tolerances themselves tightened (1e-9 on rows of unit right-hand side made the root's cut loop
#: of the tie-break five times slower on 100 jobs).
ROW_UNITS = 1e4


def fit_sizes(
    deviation: NDArray, sizes: NDArray, smallest: NDArray, limit_hz: float
) -> NDArray | None:
    """Whole sizes that meet every row exactly, shedding as few GPUs as needed.

    Solvers meet constraints to their tolerances; a plan is only reported once it meets every
    row :data:`FIT_RTOL` of the limit inside it in the screening core's numbers. While a row is
    over, the job loading it most among those above their smallest size sheds just enough.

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
        excess = deviation @ sizes - limit_hz * (1.0 - FIT_RTOL)
        if np.all(excess <= 0.0):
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
    duals : numpy.ndarray or None
        For a relaxation: multipliers of the rows with a deviation, in the objective's units per
        limit (the ``y`` of :meth:`Programme.lagrangian_bound`).
    nodes : int or None
        Branch-and-bound nodes HiGHS explored (the solve's work, whatever the machine's load).
    basis : highspy.HighsBasis or None
        For :meth:`Programme.vertex`: the simplex basis at the vertex, so that a solve of the
        same LP with other bounds starts from it (:func:`advisor.optimizer.tighten.dive`).
    """

    status: str
    objective: float | None
    bound: float | None
    z: NDArray | None
    m: NDArray | None
    seconds: float
    detail: str
    duals: NDArray | None = None
    nodes: int | None = None
    basis: object | None = None


def _highs_model(a, cost: NDArray, col_upper: NDArray, row_lo: list, row_hi: list):
    """HiGHS's own LP of a sparse matrix ``a`` (CSC), columns in [0, ``col_upper``], rows
    between the concatenated ``row_lo`` and ``row_hi``."""
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = a.shape[1], a.shape[0]
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_ = np.zeros(a.shape[1])
    lp.col_upper_ = np.asarray(col_upper, float)
    lp.row_lower_ = np.concatenate(row_lo)
    lp.row_upper_ = np.concatenate(row_hi)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = a.indptr
    lp.a_matrix_.index_ = a.indices
    lp.a_matrix_.value_ = a.data
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = a.shape[1], a.shape[0]
    return lp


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
    lowest, highest : numpy.ndarray, optional
        Tighter size bounds of each option, shape (X,) [GPUs] (:meth:`restrict`); by default
        the job's.
    """

    deviation: NDArray
    limit_hz: float
    value: NDArray
    job: NDArray
    smallest: NDArray
    largest: NDArray
    lowest: NDArray | None = None
    highest: NDArray | None = None

    @property
    def n_jobs(self) -> int:
        return int(self.smallest.size)

    def sizes(self) -> tuple[NDArray, NDArray]:
        """Size bounds of each option, shape (X,) each [GPUs]."""
        lo = self.smallest[self.job] if self.lowest is None else self.lowest
        hi = self.largest[self.job] if self.highest is None else self.highest
        return np.asarray(lo, float), np.asarray(hi, float)

    def _rows(self) -> NDArray:
        """Rows some option loads (the others cannot bind)."""
        return np.flatnonzero(np.any(self.deviation > 0, axis=1))

    def _hull(self):
        r"""The LP relaxation over each job's convex hull: the model, its two weight vectors.

        Each job's plans are the union over its options of the segments
        :math:`\{(x, N): lo_x \le N \le hi_x\}`; the relaxation of the one-hot model
        (:math:`\sum_x z_x = 1`, :math:`lo_x z_x \le m_x \le hi_x z_x`, :math:`0 \le z`) is
        exactly their convex hull (the perspective formulation of a union of polytopes is
        ideal, Balas 1979), whose vertices are each option at its smallest and at its largest
        size. Written in the weights of those vertices, :math:`a_x` at :math:`lo_x` and
        :math:`b_x` at :math:`hi_x` (:math:`a, b \ge 0`, :math:`\sum_{x \in j} a_x + b_x =
        1`, :math:`m_x = lo_x a_x + hi_x b_x`, :math:`z_x = a_x + b_x`), the relaxation has the
        same optimum and the same multipliers of the deviation rows, with no linking rows: an
        interior-point solve of a third of the iterations here (the 100-job placement
        benchmark: 32 iterations, 0.6 s, against 106 and 2.2 s).
        """
        x = self.job.size
        a = cp.Variable(x, name="a", nonneg=True)
        b = cp.Variable(x, name="b", nonneg=True)
        assign = sp.csr_matrix((np.ones(x), (self.job, np.arange(x))), shape=(self.n_jobs, x))
        lo, hi = self.sizes()
        m = cp.multiply(lo, a) + cp.multiply(hi, b)
        # rows scaled by the limit: deviations become fractions of the limit, near 1
        rows = self._rows()
        cons = [assign @ (a + b) == 1]
        if rows.size:
            cons.append((self.deviation[rows] / self.limit_hz) @ m <= 1.0)
        return (a, b), m, cons

    def hull_lp(self):
        """The relaxation over each job's hull (:meth:`_hull`) as HiGHS's own sparse LP.

        Columns ``[a, b]`` (each option's weight at its smallest and at its largest size, in
        [0, 1]); rows: one per job (``sum a + b = 1``), then the deviation rows in units of
        1/ROW_UNITS limit (``<= ROW_UNITS (1 - ROW_MARGIN)``), as in :meth:`_highs_lp`; HiGHS
        minimises the negative value in units of :attr:`value_scale`. J + R rows where the
        one-hot model has J + 2X + R: the vertex and the dive's warm solves are that much
        smaller. :meth:`hull_point` reads ``(z, m)`` back.
        """
        x = self.job.size
        lo, hi = self.sizes()
        rows = self._rows()
        assign = sp.csr_matrix((np.ones(x), (self.job, np.arange(x))), shape=(self.n_jobs, x))
        blocks = [[assign, assign]]
        row_lo, row_hi = [np.ones(self.n_jobs)], [np.ones(self.n_jobs)]
        if rows.size:
            dev = self.deviation[rows] * (ROW_UNITS / self.limit_hz)
            blocks.append([sp.csr_matrix(dev * lo), sp.csr_matrix(dev * hi)])
            row_lo.append(np.full(rows.size, -highspy.kHighsInf))
            row_hi.append(np.full(rows.size, ROW_UNITS * (1.0 - ROW_MARGIN)))
        cost = -np.concatenate([self.value * lo, self.value * hi]) / self.value_scale
        return _highs_model(sp.bmat(blocks, format="csc"), cost, np.ones(2 * x), row_lo, row_hi)

    def hull_point(self, col: NDArray) -> tuple[NDArray, NDArray]:
        """``(z, m)`` of a point ``[a, b]`` of :meth:`hull_lp`: ``z = a + b``,
        ``m = lo a + hi b`` [GPUs], shape (X,) each."""
        x = self.job.size
        col = np.clip(np.asarray(col, float), 0.0, 1.0)
        lo, hi = self.sizes()
        return np.clip(col[:x] + col[x:], 0.0, 1.0), lo * col[:x] + hi * col[x:]

    def _highs_lp(self, cost: NDArray, value_row: NDArray | None, value_at_least: float):
        """The mixed-integer programme as HiGHS's own sparse model.

        Columns ``[z, m]``; rows: one option per job (``= 1``), ``lo_x z_x - m_x <= 0``,
        ``m_x - hi_x z_x <= 0``, the deviation rows in units of 1/ROW_UNITS limit (``<=
        ROW_UNITS (1 - ROW_MARGIN)``), and for the tie-break the value row (``>=
        value_at_least``). Every column is integer.
        """
        x = self.job.size
        inf = highspy.kHighsInf
        lo, hi = self.sizes()
        rows = self._rows()
        eye = sp.identity(x, format="csr")
        blocks = [
            [sp.csr_matrix((np.ones(x), (self.job, np.arange(x))), shape=(self.n_jobs, x)), None],
            [sp.diags(lo, format="csr"), -eye],
            [-sp.diags(hi, format="csr"), eye],
        ]
        row_lo = [np.ones(self.n_jobs), np.full(2 * x, -inf)]
        row_hi = [np.ones(self.n_jobs), np.zeros(2 * x)]
        if rows.size:
            units = ROW_UNITS
            blocks.append([None, sp.csr_matrix(self.deviation[rows] * (units / self.limit_hz))])
            row_lo.append(np.full(rows.size, -inf))
            row_hi.append(np.full(rows.size, units * (1.0 - ROW_MARGIN)))
        if value_row is not None:
            blocks.append([None, sp.csr_matrix(value_row[None, :])])
            row_lo.append(np.array([value_at_least]))
            row_hi.append(np.array([inf]))
        a = sp.bmat(blocks, format="csc")
        lp = _highs_model(a, cost, np.concatenate([np.ones(x), hi]), row_lo, row_hi)
        lp.integrality_ = [highspy.HighsVarType.kInteger] * (2 * x)
        return lp

    def solve(
        self,
        time_limit_s: float | None = None,
        move_cost: NDArray | None = None,
        value_at_least: float | None = None,
        node_limit: int | None = None,
        start: Solution | None = None,
        rel_gap: float = st.MIP_REL_GAP,
        size_cost: NDArray | None = None,
    ) -> Solution:
        """Solve the mixed-integer programme with HiGHS.

        Parameters
        ----------
        time_limit_s : float, optional
            Wall-time limit of the solver [s].
        move_cost, value_at_least : optional
            The tie-break stage: minimise ``move_cost @ z`` (plus ``size_cost @ m``) among the
            plans whose value is at least ``value_at_least``.
        node_limit : int, optional
            Branch-and-bound nodes HiGHS may explore (``mip_max_nodes``): unlike a wall-time
            limit, the same on every machine and under any load.
        start : Solution, optional
            A plan of this programme (``z``, ``m``) HiGHS starts from as its incumbent.
        rel_gap : float
            The relative gap at which HiGHS stops; the status is ``optimal`` only within
            :data:`~advisor.optimizer.status.MIP_REL_GAP` whatever it is.
        size_cost : numpy.ndarray, optional
            With ``move_cost``: a cost per GPU of each option, shape (X,).
        """
        x = self.job.size
        scale = self.value_scale
        if move_cost is not None:
            per_gpu = np.zeros(x) if size_cost is None else np.asarray(size_cost, float)
            cost = np.concatenate([np.asarray(move_cost, float), per_gpu])
            lp = self._highs_lp(cost, self.value / scale, value_at_least / scale)
        else:  # HiGHS minimises: the negative value, in units of the largest weight
            lp = self._highs_lp(np.concatenate([np.zeros(x), -self.value / scale]), None, 0.0)
        begin = time.perf_counter()
        with quiet_stdout():
            h = highspy.Highs()
            for key, val in {
                "output_flag": False,
                "log_to_console": False,
                "mip_rel_gap": float(rel_gap),
                **({} if time_limit_s is None else {"time_limit": float(max(time_limit_s, 0.01))}),
                # a budget that does not depend on the machine's load
                **({} if node_limit is None else {"mip_max_nodes": int(node_limit)}),
            }.items():
                h.setOptionValue(key, val)
            ok = h.passModel(lp) == highspy.HighsStatus.kOk
            if ok and start is not None and start.z is not None and start.m is not None:
                given = highspy.HighsSolution()
                given.col_value = np.concatenate([start.z, start.m]).astype(float).tolist()
                given.value_valid = True
                h.setSolution(given)
            run = h.run() if ok else highspy.HighsStatus.kError
        seconds = time.perf_counter() - begin
        if run == highspy.HighsStatus.kError:
            return Solution(st.FAILED, None, None, None, None, seconds, "HiGHS error")
        model = h.getModelStatus()
        info = h.getInfo()
        gap = info.mip_gap
        proven = np.isfinite(gap) and gap <= st.MIP_REL_GAP * 1.0001
        has_point = info.primal_solution_status == 2  # kSolutionStatusFeasible
        status = st.from_highs(model.name, has_point=has_point, proven=proven)
        detail = h.modelStatusToString(model).lower()
        if model.name == "kOptimal" and not proven and rel_gap > st.MIP_REL_GAP and gap <= rel_gap:
            detail = f"{st.WITHIN_GAP} ({rel_gap:g}): HiGHS, proven gap {gap:.2e}"
        bound = self._dual_bound(info.mip_dual_bound, move_cost)
        if not st.has_solution(status):
            detail += "" if has_point or status == st.INFEASIBLE else ", no incumbent"
            return Solution(status, None, bound if has_point else None, None, None, seconds,
                            detail)  # fmt: skip
        col = np.asarray(h.getSolution().col_value, float)
        reported = float(info.objective_function_value)
        if abs(float(lp.col_cost_ @ col) - reported) > 1e-9 * max(1.0, abs(reported)):
            # HiGHS 1.16 returns the start it was given, not its optimum, when presolve solves
            # the whole programme (seen on two jobs; cf. ERGO-Code/HiGHS#907): solve again
            # without it; a point that still does not have HiGHS's objective is no point
            if start is not None:
                return self.solve(time_limit_s=time_limit_s, move_cost=move_cost,
                                  value_at_least=value_at_least, node_limit=node_limit,
                                  rel_gap=rel_gap, size_cost=size_cost)  # fmt: skip
            return Solution(st.FAILED, None, None, None, None, seconds, "point off its objective")
        zv, mv = np.round(col[:x]), np.round(col[x:])
        if not np.allclose(np.bincount(self.job, weights=zv, minlength=self.n_jobs), 1.0):
            return Solution(st.FAILED, None, None, None, None, seconds, "malformed point")
        return Solution(status, float(self.value @ mv), bound, zv, mv, seconds, detail,
                        nodes=int(info.mip_node_count))  # fmt: skip

    def vertex(self) -> Solution:
        """The relaxation solved to a vertex by HiGHS's simplex: a point for rounding, no bound.

        At a vertex at most as many jobs as rows split their choice or sit between their size
        bounds, where an interior point (:meth:`relax`) spreads ties over many; the bound and
        the multipliers come from :meth:`relax`.
        """
        lp = self.hull_lp()
        begin = time.perf_counter()
        with quiet_stdout():
            h = highspy.Highs()
            h.setOptionValue("output_flag", False)
            h.setOptionValue("log_to_console", False)
            ok = h.passModel(lp) == highspy.HighsStatus.kOk and h.run() == highspy.HighsStatus.kOk
        seconds = time.perf_counter() - begin
        if not ok or h.getModelStatus().name != "kOptimal":
            detail = h.modelStatusToString(h.getModelStatus()).lower() if ok else "HiGHS error"
            return Solution(st.FAILED, None, None, None, None, seconds, detail)
        sol = h.getSolution()
        z, m = self.hull_point(sol.col_value)
        rows = self._rows()
        # the deviation rows follow the J others; HiGHS minimises -v/scale with the rows in
        # units of 1/ROW_UNITS limit: a row's multiplier in the objective's units per limit
        first = self.n_jobs
        dual = np.asarray(sol.row_dual, float)[first : first + rows.size]
        y = np.clip(-dual * ROW_UNITS * self.value_scale, 0.0, None)
        return Solution(st.FEASIBLE, float(self.value @ m), self.lagrangian_bound(y),
                        z, m, seconds, "vertex", y, basis=h.getBasis())  # fmt: skip

    @property
    def value_scale(self) -> float:
        """Objective weights are divided by this (their largest) inside the solvers."""
        top = float(np.max(np.abs(self.value))) if self.value.size else 1.0
        return top if top > 0 else 1.0

    def _dual_bound(self, dual: float | None, move_cost) -> float | None:
        """HiGHS's proven MIP bound of the objective (it minimises the negative value)."""
        if move_cost is not None or dual is None or not np.isfinite(dual):
            return None
        return float(-dual) * self.value_scale

    def _linked(self):
        """The one-hot model's LP relaxation as written (``z`` in [0, 1], ``sum z = 1`` per
        job, ``lo z <= m <= hi z``): the same optimum as :meth:`_hull` in more rows, the
        fallback when an interior-point solve of the hull does not end optimal."""
        x = self.job.size
        z = cp.Variable(x, name="z", nonneg=True)
        m = cp.Variable(x, name="m", nonneg=True)
        assign = sp.csr_matrix((np.ones(x), (self.job, np.arange(x))), shape=(self.n_jobs, x))
        lo, hi = self.sizes()
        rows = self._rows()
        cons = [assign @ z == 1, m >= cp.multiply(lo, z), m <= cp.multiply(hi, z), z <= 1]
        if rows.size:
            cons.append((self.deviation[rows] / self.limit_hz) @ m <= 1.0)
        return z, m, cons

    def relax(self) -> Solution:
        """Solve the convex (LP) relaxation with Clarabel: an upper bound of :meth:`solve`.

        The hull form (:meth:`_hull`) first; where Clarabel does not end it optimal (seen on a
        network case's padding cells: 1 615 near-identical columns, "solver failed"), the
        one-hot form (:meth:`_linked`), whose optimum is the same. Either way the bound is the
        Lagrangian one at the solve's multipliers (:meth:`lagrangian_bound`).
        """
        first = self._relax_with(hull=True)
        if first.status == st.OPTIMAL or first.status == st.INFEASIBLE:
            return first
        second = self._relax_with(hull=False)
        if second.status == st.OPTIMAL:
            return replace(second, seconds=first.seconds + second.seconds)
        return first

    def _relax_with(self, hull: bool) -> Solution:
        start = time.perf_counter()
        try:
            if hull:
                (a, b), m, cons = self._hull()
            else:
                z_var, m, cons = self._linked()
            problem = cp.Problem(cp.Maximize((self.value / self.value_scale) @ m), cons)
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
        rows = self._rows()
        dual = cons[-1].dual_value if rows.size else np.zeros(0)
        y = np.zeros(0) if dual is None else np.asarray(dual) * self.value_scale
        bound = self.lagrangian_bound(y)
        z = np.clip(a.value + b.value, 0.0, 1.0) if hull else np.clip(z_var.value, 0.0, 1.0)
        return Solution(
            status, value, bound, z, np.asarray(m.value), seconds, str(problem.status), y
        )

    def _priced(self, y: NDArray) -> tuple[float, NDArray, NDArray, NDArray, NDArray]:
        """The Lagrangian at ``y``: (its bound L, priced weights p_x = v_x - w_x, each option's
        best b_x = max(p_x lo_x, p_x hi_x), each job's best B_j, per option), see
        :meth:`lagrangian_bound`."""
        rows = self._rows()
        y = np.clip(np.asarray(y, float), 0.0, None)
        w = (self.deviation[rows] / self.limit_hz).T @ y if rows.size else 0.0
        priced = self.value - w
        lo, hi = self.sizes()
        best_per_option = np.maximum(priced * hi, priced * lo)
        best = np.full(self.n_jobs, -np.inf)
        np.maximum.at(best, self.job, best_per_option)
        total = float(np.sum(y) + np.sum(best))
        return total + 1e-12 * abs(total), priced, best_per_option, best[self.job], y

    def lagrangian_bound(self, y: NDArray) -> float:
        r"""An upper bound from any multipliers ``y >= 0`` of the (scaled) deviation rows.

        Weak duality, evaluated exactly in floating point: with the rows priced at ``y``, each
        job takes its best option alone, at its largest size if the priced value is positive
        and at its smallest otherwise, so
        :math:`\sum_r y_r + \sum_j \max_x (v_x - w_x) N_x` bounds every plan, integer or not,
        whatever the accuracy of the solver that produced ``y`` (the interior-point optimum
        itself is only accurate to its tolerances, and is not used as the bound).
        """
        return self._priced(y)[0]

    def restrict(
        self, y: NDArray, worth: float, keep: NDArray | None = None
    ) -> tuple[Programme, NDArray]:
        r"""The options and sizes a plan worth at least ``worth`` can use; nothing else.

        Derivation. For multipliers :math:`y \ge 0` of the scaled rows
        :math:`\sum_x \tilde C_{rx} m_x \le 1` and :math:`w = \tilde C^\mathsf{T} y`, every
        plan (job j at option :math:`x_j`, size :math:`m_j \in [\underline m_x, \overline
        m_x]`) satisfies

        .. math::

            V = \sum_j v_{x_j} m_j \le \sum_j v_{x_j} m_j
            + \sum_r y_r \Big(1 - \sum_j \tilde C_{r x_j} m_j\Big)
            = L(y) - \sum_j \big(B_j - p_{x_j} m_j\big),

        with :math:`p_x = v_x - w_x`, :math:`b_x = \max(p_x \underline m_x, p_x \overline m_x)`,
        :math:`B_j = \max_{x \in j} b_x` and :math:`L(y) = \sum_r y_r + \sum_j B_j`
        (:meth:`lagrangian_bound`). Every term :math:`B_j - p_{x_j} m_j` is non-negative, so a
        plan with :math:`V \ge` ``worth`` has each term at most :math:`s = L(y) -` ``worth``:
        option x is usable only if :math:`B_j - b_x \le s`, and then only at sizes with
        :math:`p_x m \ge B_j - s` (a lower size bound where :math:`p_x > 0`, an upper one where
        :math:`p_x < 0`). This holds for any :math:`y \ge 0` and any plan, integer or not, so
        it drops no plan worth ``worth``: the programme restricted is exact above ``worth``,
        and a plan of it is a plan of this programme. It is reduced-cost fixing done before
        the solve, with the interior-point duals of the relaxation: the closer ``worth`` is to
        the optimum, the less is left (on 100 jobs x 12 options at a plan within 1e-4 of the
        optimum, about a fifth of the options). The slack is widened by 1e-9 of the values
        and size bounds are rounded outwards, so floating point can only keep more.

        Parameters
        ----------
        y : numpy.ndarray
            Multipliers of the rows with a deviation (``Solution.duals`` of :meth:`relax`).
        worth : float
            The least value of the plans to keep (an incumbent's value, for the optimum).
        keep : numpy.ndarray of int, optional
            Options kept whatever their value, at their full size bounds: an incumbent's, so
            that it stays a point of the programme when ``worth`` is above its value (the
            restriction is then a heuristic's, no longer exact).

        Returns
        -------
        (Programme, numpy.ndarray)
            The programme over the options kept, with their tightened sizes, and the indices
            of those options in this programme.
        """
        total, priced, option_best, job_best, _ = self._priced(y)
        slack = total - worth + 1e-9 * (abs(total) + abs(worth))
        need = job_best - slack  # p_x m >= need for a plan worth `worth`
        kept = option_best >= need
        lo, hi = self.sizes()
        with np.errstate(divide="ignore", invalid="ignore"):
            edge = need / priced
            margin = 1e-6 * np.maximum(1.0, np.abs(edge))
            lo = np.where(priced > 0, np.maximum(lo, np.ceil(edge - margin)), lo)
            hi = np.where(priced < 0, np.minimum(hi, np.floor(edge + margin)), hi)
        kept &= lo <= hi
        if keep is not None:
            full_lo, full_hi = self.sizes()
            forced = np.asarray(keep, int)
            kept[forced] = True
            lo[forced], hi[forced] = full_lo[forced], full_hi[forced]
        cols = np.flatnonzero(kept)
        sub = Programme(
            deviation=self.deviation[:, cols],
            limit_hz=self.limit_hz,
            value=self.value[cols],
            job=self.job[cols],
            smallest=self.smallest,
            largest=self.largest,
            lowest=lo[cols],
            highest=hi[cols],
        )
        return sub, cols

    def expand(self, sol: Solution, cols: NDArray, size: int) -> Solution:
        """A solution of the programme restricted to ``cols`` as one of ``size`` options."""
        if sol.z is None or sol.m is None:
            return sol
        z, m = np.zeros(size), np.zeros(size)
        z[cols], m[cols] = sol.z, sol.m
        return replace(sol, z=z, m=m)

    def take(self, sol: Solution, cols: NDArray) -> Solution:
        """A solution of this programme on the options ``cols`` only (they hold its plan)."""
        if sol.z is None or sol.m is None:
            return sol
        return replace(sol, z=np.asarray(sol.z)[cols], m=np.asarray(sol.m)[cols])
