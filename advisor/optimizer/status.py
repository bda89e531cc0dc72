"""One map from every solver's status to the advisor's own.

The advisor reports four statuses:

``optimal``
    the solver proved the plan optimal (for a mixed-integer solve: within the relative MIP gap
    :data:`MIP_REL_GAP`); only then.
``feasible``
    a plan that passes every constraint (re-checked by the screening core) without a proof of
    optimality: a time limit, a rounding, an inaccurate solve whose point still checks out.
``infeasible``
    the solver proved that no plan meets the constraints.
``failed``
    anything else: a solver error, an unbounded or unknown status, an inaccurate infeasibility.

Solvers: HiGHS's own model statuses (highspy, without a modelling layer: the mixed-integer
programme, its vertex and the stores' linear programme), cvxpy's statuses (Clarabel for the
convex relaxations, HiGHS for the other programmes) and IPOPT's return statuses (through casadi).
"""

from __future__ import annotations

import cvxpy.settings as cp

__all__ = [
    "FAILED",
    "FEASIBLE",
    "INFEASIBLE",
    "MIP_REL_GAP",
    "OPTIMAL",
    "STATUSES",
    "WITHIN_GAP",
    "from_cvxpy",
    "from_highs",
    "from_ipopt",
    "has_solution",
]

OPTIMAL = "optimal"
FEASIBLE = "feasible"
INFEASIBLE = "infeasible"
FAILED = "failed"
STATUSES = (OPTIMAL, FEASIBLE, INFEASIBLE, FAILED)

#: Relative MIP gap at which HiGHS may call a mixed-integer solve optimal.
MIP_REL_GAP = 1e-7

#: How the detail of a solve or search stopped at a wider gap than MIP_REL_GAP, as asked, begins
#: (its status is ``feasible``: a point within a proven gap, not the optimum).
WITHIN_GAP = "within the gap asked"

#: cvxpy status -> advisor status, when the point returned is taken at face value.
_CVXPY = {
    cp.OPTIMAL: OPTIMAL,
    cp.OPTIMAL_INACCURATE: FEASIBLE,  # a point, no proof: must pass the re-check to be used
    cp.USER_LIMIT: FEASIBLE,  # a time or iteration limit with an incumbent
    cp.INFEASIBLE: INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: FAILED,  # not proven: never reported as infeasible
    cp.UNBOUNDED: FAILED,  # the plan is bounded by the sizes: unbounded is a modelling error
    cp.UNBOUNDED_INACCURATE: FAILED,
    cp.INFEASIBLE_OR_UNBOUNDED: FAILED,
    cp.SOLVER_ERROR: FAILED,
}

#: HiGHS model status (``Highs.getModelStatus().name``) -> advisor status, for a solve that
#: returned a primal point: a limit with an incumbent is ``feasible``; ``kOptimal`` is
#: ``optimal`` only with the gap proven (:func:`from_highs`).
_HIGHS = {
    "kOptimal": OPTIMAL,
    "kTimeLimit": FEASIBLE,
    "kIterationLimit": FEASIBLE,
    "kSolutionLimit": FEASIBLE,  # also the node limit (mip_max_nodes)
    "kObjectiveBound": FEASIBLE,
    "kObjectiveTarget": FEASIBLE,
    "kInterrupt": FEASIBLE,
    "kHighsInterrupt": FEASIBLE,
    "kMemoryLimit": FEASIBLE,
    "kInfeasible": INFEASIBLE,
    # everything else (kUnbounded, kUnboundedOrInfeasible, kModelEmpty, kNotset, kLoadError,
    # kModelError, kPresolveError, kSolveError, kPostsolveError, kUnknown) is a failure
}

#: IPOPT return status (casadi ``stats()["return_status"]``) -> advisor status.
_IPOPT = {
    "Solve_Succeeded": OPTIMAL,  # a local optimum: callers report at most "feasible"
    "Solved_To_Acceptable_Level": FEASIBLE,
    "Feasible_Point_Found": FEASIBLE,
    "Infeasible_Problem_Detected": INFEASIBLE,
    "Maximum_Iterations_Exceeded": FAILED,
    "Maximum_CpuTime_Exceeded": FAILED,
    "Maximum_WallTime_Exceeded": FAILED,
    "Restoration_Failed": FAILED,
    "Error_In_Step_Computation": FAILED,
    "Not_Enough_Degrees_Of_Freedom": FAILED,
    "Invalid_Number_Detected": FAILED,
    "Search_Direction_Becomes_Too_Small": FAILED,
    "Diverging_Iterates": FAILED,
    "User_Requested_Stop": FAILED,
}


def from_cvxpy(status: str | None, *, proven: bool = True) -> str:
    """Map a cvxpy problem status.

    Parameters
    ----------
    status : str or None
        ``problem.status`` after a solve (None if the solve raised).
    proven : bool
        For a mixed-integer solve, whether the reported gap is within :data:`MIP_REL_GAP`;
        an ``optimal`` status without it is only ``feasible``.
    """
    mapped = _CVXPY.get(status, FAILED) if status is not None else FAILED
    if mapped == OPTIMAL and not proven:
        return FEASIBLE
    return mapped


def from_highs(model_status, has_point: bool, *, proven: bool = True) -> str:
    """Map a HiGHS model status (highspy, a programme solved without a modelling layer).

    Parameters
    ----------
    model_status : highspy.HighsModelStatus or str
        ``Highs.getModelStatus()`` after ``run()``, or its name (``"kOptimal"``).
    has_point : bool
        Whether HiGHS calls its primal point feasible (``info.primal_solution_status == 2``).
    proven : bool
        For a mixed-integer solve, whether the reported relative gap is within
        :data:`MIP_REL_GAP` (HiGHS also stops, and says optimal, at its absolute gap).

    ``optimal`` only when HiGHS says so, its point is feasible and the gap is proven; an optimal
    status without either is ``feasible`` (a point, no proof: it must pass the re-check); a limit
    with a feasible point is ``feasible``, without one ``failed``; everything else but a proof of
    infeasibility is ``failed``.
    """
    name = getattr(model_status, "name", model_status)
    mapped = _HIGHS.get(str(name), FAILED)
    if mapped == INFEASIBLE:
        return INFEASIBLE
    if mapped == OPTIMAL:
        return OPTIMAL if has_point and proven else FEASIBLE
    if not has_point:
        return FAILED
    return mapped


def from_ipopt(return_status: str) -> str:
    """Map an IPOPT return status; anything unknown is ``failed``."""
    return _IPOPT.get(return_status, FAILED)


def has_solution(status: str) -> bool:
    """Whether a solve with this advisor status returned a point worth re-checking."""
    return status in (OPTIMAL, FEASIBLE)
