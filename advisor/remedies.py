r"""Hardware remedies: a GPU power floor and energy storage at the site, and what they cost.

Both leave the job's schedule and size as requested and shrink its lines instead.

Power floor
    GPU power smoothing with a minimum power floor holds the communication-phase draw at
    :math:`P_\mathrm{floor} \ge P_\mathrm{idle}`; every line scales by
    :math:`s = (P_\mathrm{TDP} - P_\mathrm{floor}) / (P_\mathrm{TDP} - P_\mathrm{idle})`. Under
    either rule a job's deviation is linear in its lines, so the lowest safe floor is the closed
    form :math:`s^* = \min_r b_r / D_r` over the rows (mode, observed area) the job reaches, with
    :math:`D_r` its deviation at the request and :math:`b_r` what the rest of the fleet leaves
    of the limit; the binding row then sits exactly at the limit. The price is energy: the GPUs
    draw :math:`P_\mathrm{floor} - P_\mathrm{idle}` more for the share :math:`1 - d` of the time,
    :math:`N (P_\mathrm{floor} - P_\mathrm{idle})(1 - d) / \eta` at the grid side.
    For a whole fleet the least-energy floors are a linear programme (:func:`fleet_floors`).

Energy storage
    A store at the site discharging during the compute phase and charging during communication
    removes a share :math:`y_n \in [0, 1]` of each line n of the job's grid-side wave; its output
    :math:`w(t) = \sum_n y_n u_n(t)` (:math:`u_n` line n of the ideal square wave) needs the power
    rating :math:`\max_t |w|` and the energy :math:`\max_t W - \min_t W` per cycle,
    :math:`W = \int w\,dt`. Both are convex in :math:`y`, so the cheapest store that brings every
    row within the limit is a linear programme over a grid of one period, weighted by the
    case's storage prices (by the rating alone without them). It is built as sparse matrices
    and handed to HiGHS directly (highspy), with the rating in swings and the energy in
    swing-periods, and only the points of the period that bind are added to it (constraint
    generation, :func:`_storage_lp`). Through cvxpy, unscaled, HiGHS stopped short of the
    optimum on large fleets while calling it optimal (the 100-job benchmark fleet's stores
    2.4 % dearer than the optimum) and took 6.9 s for the fleet's stores and 15.1 s for one
    store per changed job there; now 0.40 s and 0.26 s, measured on the same inputs on a loaded
    2-core machine (``tests/test_storage_lp.py``, ``docs/architecture.md``).

Both programmes are linear and go to HiGHS, whose simplex vertices leave the lines and jobs
that need nothing at exactly zero (Clarabel's interior points, measured on a 60-job fleet,
left the total rating 0.3 % higher after they were fitted onto the rows).

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", Sec. II and III-D: the lines :math:`a_n` (``../shared/paper``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import highspy
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .case import Case, Costs, load_case
from .coefficients import Study
from .criterion import fleet_rows_hz, rule_deviation_per_gpu_hz
from .forcing import harmonic_amplitude_w
from .optimizer import status as st
from .optimizer.discrete import quiet_stdout
from .smoothing import floor_remedy

__all__ = [
    "FleetFloors",
    "FloorSetting",
    "StorageDesign",
    "energy_cost_per_day",
    "fleet_floors",
    "fleet_storage",
    "floor_energy_mwh_per_day",
    "floor_scale",
    "floor_setting_w",
    "lowest_safe_floor_w",
    "power_floor_w",
    "priced",
    "request_remedies",
    "storage_cost_per_day",
    "storage_each",
    "storage_for_lines",
    "throughput_cost_per_day",
]

HOURS_PER_DAY = 24.0
SECONDS_PER_DAY = 86_400.0
J_PER_KWH = 3.6e6
J_PER_MWH = 3.6e9
#: Points of one period on which the storage's output and state of charge are constrained.
STORAGE_GRID_POINTS = 128


def _solve(prob: cp.Problem) -> str:
    """Solve a linear programme with HiGHS; the advisor's status (one map, optimizer.status)."""
    try:
        with quiet_stdout():
            prob.solve(solver=cp.HIGHS)
    except cp.error.SolverError:
        return st.FAILED
    return st.from_cvxpy(prob.status)


# ---- the power floor ------------------------------------------------------------------------
def floor_scale(deviation_hz: NDArray, budget_hz: NDArray) -> float | None:
    """Largest factor :math:`s \\in [0, 1]` on a job's lines with :math:`s D_r \\le b_r` on
    every row.

    Parameters
    ----------
    deviation_hz : numpy.ndarray
        The job's deviation at its request on each row, shape (R,) [Hz].
    budget_hz : numpy.ndarray
        What the rest of the fleet leaves of the limit on each row, shape (R,) [Hz].

    Returns
    -------
    float or None
        ``1.0`` when the request already fits; None when a row is over the limit without the
        job (no floor of this job can help).
    """
    d = np.asarray(deviation_hz, float)
    b = np.asarray(budget_hz, float)
    if np.any(b < 0):
        return None
    reach = d > 0
    if not reach.any():
        return 1.0
    return float(min(1.0, np.min(b[reach] / d[reach])))


def power_floor_w(tdp_w: float, idle_w: float, scale: float) -> float:
    """The floor that scales the lines by ``scale``: :math:`P_\\mathrm{TDP} - s(P_\\mathrm{TDP} -
    P_\\mathrm{idle})` [W per GPU]."""
    return float(tdp_w - scale * (tdp_w - idle_w))


def floor_energy_mwh_per_day(
    n_gpu: float, floor_w: float, idle_w: float, duty: float, efficiency: float
) -> float:
    """Extra grid-side energy of a power floor, :math:`N (P_f - P_i)(1 - d) / \\eta` over a
    day [MWh/day]."""
    return float(n_gpu * (floor_w - idle_w) * (1.0 - duty) / efficiency * HOURS_PER_DAY / 1e6)


def _screen_rows(study: Study) -> tuple[NDArray, list[str]]:
    """The screen's fleet rows at the request, linear in a factor on each job's lines
    (:func:`advisor.criterion.fleet_rows_hz`), and the (mode at area) each row is on."""
    grid = study.grid
    f_hz, c = study.coefficients()
    window = grid.coincidence_hz(f_hz[0, 0])  # (K, J, N)
    rows, row_of = fleet_rows_hz(f_hz, c, study.fleet.n_gpu, study.rule, window)
    names = [f"{m} at {grid.area_names[a]}" for m in grid.mode_names for a in study.observed]
    return rows, [names[r] for r in row_of]


@dataclass(frozen=True)
class FloorSetting:
    """The lowest safe power floor of a job.

    Attributes
    ----------
    exact_w : float
        The closed form: the binding row exactly at the limit [W per GPU].
    setting_w : float
        The floor to set, rounded up to a whole watt (a little margin) [W per GPU].
    extra_mwh_per_day : float
        Extra energy at the setting [MWh/day].
    binding : str
        The row at the limit.
    """

    exact_w: float
    setting_w: float
    extra_mwh_per_day: float
    binding: str


def floor_setting_w(exact_w: float, tdp_w: float) -> float:
    """A floor rounded up to a whole watt (GPU power limits are set in watts), at most TDP."""
    return float(min(tdp_w, math.ceil(exact_w - 1e-9)))


def lowest_safe_floor_w(
    case: str | Case, job: str, study: Study | None = None
) -> FloorSetting | None:
    """The lowest power floor that makes a job's request safe beside the rest of the case.

    The other jobs stay at their requests; the rows are the screen's own (under ``line``, lines
    of different jobs add where they coincide), so at ``exact_w`` the screen puts the binding
    row exactly at the limit. None when the rest of the case is over the limit by itself on a
    row. The floor is the job's idle power when its request already fits.
    ``study`` may pass the case's :class:`~advisor.coefficients.Study` (on a network grid,
    :func:`advisor.network.lines.network_study`); by default the case's two-area one.
    """
    case = load_case(case)
    study = study or Study.from_case(case)
    j = [x.name for x in case.jobs].index(job)
    rows, names = _screen_rows(study)
    budget = study.limit_hz - (rows.sum(axis=1) - rows[:, j])
    s = floor_scale(rows[:, j], budget)
    if s is None:
        return None
    fl = study.fleet
    exact = power_floor_w(fl.tdp_w[j], fl.idle_w[j], s)
    setting = max(float(fl.idle_w[j]), floor_setting_w(exact, fl.tdp_w[j])) if s < 1 else exact
    energy = floor_energy_mwh_per_day(
        fl.n_gpu[j], setting, fl.idle_w[j], fl.duty[j], fl.efficiency[j]
    )
    with np.errstate(divide="ignore"):
        left = np.where(rows[:, j] > 0, budget - s * rows[:, j], np.inf)
    return FloorSetting(exact, setting, energy, names[int(np.argmin(left))])


@dataclass(frozen=True)
class FleetFloors:
    """The least-energy power floors that make a whole request safe.

    Attributes
    ----------
    status : str
        An advisor status (:mod:`advisor.optimizer.status`).
    floor_w, scale : numpy.ndarray
        Per job: the exact floor [W per GPU] and the factor on its lines [-].
    setting_w, extra_mwh_per_day : numpy.ndarray
        The floor to set, rounded up to a whole watt [W per GPU], and its extra energy
        [MWh/day].
    binding : str
        The row at the limit.
    """

    status: str
    jobs: tuple[str, ...]
    floor_w: NDArray
    scale: NDArray
    extra_mwh_per_day: NDArray
    binding: str
    setting_w: NDArray | None = None

    @property
    def total_mwh_per_day(self) -> float:
        return float(self.extra_mwh_per_day.sum())


def fleet_floors(case: str | Case, study: Study | None = None) -> FleetFloors:
    r"""Floors on every job, least extra energy in all, that bring the request within the limit.

    .. math::

        \min \sum_j w_j (1 - s_j) \quad \text{s.t.} \quad \sum_j s_j A_{rj} \le
        \Delta f_\max \;\forall r, \qquad 0 \le s_j \le 1,

    with :math:`w_j` the job's extra energy at the highest floor (:math:`P_\mathrm{TDP}`) and
    :math:`A_{rj}` the screen's own fleet rows at the request
    (:func:`advisor.criterion.fleet_rows_hz`), so that with the exact floors the screen puts the
    binding row exactly at the limit. The solver's point is scaled onto the rows exactly; the
    floors to set are rounded up to whole watts.
    ``study`` may pass the case's :class:`~advisor.coefficients.Study` (on a network grid,
    :func:`advisor.network.lines.network_study`); by default the case's two-area one.
    """
    case = load_case(case)
    study = study or Study.from_case(case)
    fl = study.fleet
    j = len(fl.names)
    rows, names = _screen_rows(study)
    full = fl.n_gpu * (fl.tdp_w - fl.idle_w) * (1 - fl.duty) / fl.efficiency * HOURS_PER_DAY / 1e6
    lim = study.limit_hz
    if np.all(rows.sum(axis=1) <= lim):
        s = np.ones(j)
        status = st.OPTIMAL
    else:
        x = cp.Variable(j)
        prob = cp.Problem(cp.Minimize(full @ (1 - x)), [rows @ x <= lim, x >= 0, x <= 1])
        status = _solve(prob)
        if not st.has_solution(status) or x.value is None:
            empty = np.full(j, np.nan)
            return FleetFloors(status, fl.names, empty, empty, empty, "", empty)
        s = np.clip(np.asarray(x.value, float), 0.0, 1.0)
        s[s > 1.0 - 1e-7] = 1.0  # no floor, to the solver's accuracy
        s = _onto_rows(rows, s, lim)
    exact = fl.tdp_w - s * (fl.tdp_w - fl.idle_w)
    setting = np.array(
        [
            max(float(fl.idle_w[i]), floor_setting_w(exact[i], fl.tdp_w[i]))
            if s[i] < 1
            else exact[i]
            for i in range(j)
        ]
    )
    energy = fl.n_gpu * (setting - fl.idle_w) * (1 - fl.duty) / fl.efficiency * HOURS_PER_DAY / 1e6
    r = int(np.argmax(rows @ s))
    return FleetFloors(status, fl.names, exact, s, energy, names[r], setting)


def _onto_rows(dev: NDArray, s: NDArray, limit_hz: float) -> NDArray:
    """Scale the floored jobs' factors down just enough that every row meets the limit
    exactly (an interior-point solver meets it to its tolerance); jobs without a floor stay."""
    free = s < 1.0
    fixed = dev[:, ~free] @ s[~free]
    moving = dev[:, free] @ s[free]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(moving > 0, (limit_hz - fixed) / moving, np.inf)
    s = s.copy()
    s[free] *= float(np.clip(np.min(f), 0.0, 1.0))
    return s


# ---- energy storage -------------------------------------------------------------------------
@dataclass(frozen=True)
class StorageDesign:
    """A store at the site that removes part of a job's lines.

    Attributes
    ----------
    status : str
        An advisor status.
    removed : numpy.ndarray
        Share of each line the store removes, shape (N,) [-].
    power_w : float
        Power rating, the largest output over a cycle [W].
    energy_j : float
        Energy it must hold: the swing of its state of charge over a cycle [J].
    loss_mwh_per_day : float
        Energy lost to its round trips [MWh/day].
    """

    status: str
    removed: NDArray
    power_w: float
    energy_j: float
    loss_mwh_per_day: float

    @property
    def energy_kwh(self) -> float:
        return self.energy_j / J_PER_KWH

    @property
    def lines(self) -> list[int]:
        """Harmonics the store removes more than 0.1 % of (orders)."""
        return [int(i + 1) for i in np.flatnonzero(self.removed > 1e-3)]


def _phasors(harmonics, periods_s, duties, swings_w) -> tuple[NDArray, NDArray, NDArray]:
    r"""Each job's lines as phasors on the period's own clock, shapes (J, N).

    From the start of the compute phase, line n of the square wave is :math:`a_n \cos(2\pi n
    (t/T - d/2)) = p_n \cos(2\pi n t/T) + q_n \sin(2\pi n t/T)` with :math:`p_n = a_n
    \cos(\pi n d)`, :math:`q_n = a_n \sin(\pi n d)` [W] and :math:`a_n` the signed amplitude
    (exactly 0 for a vanished harmonic, the reduced sine of forcing.py); its integral is
    :math:`k_n (p_n \sin(2\pi n t/T) - q_n \cos(2\pi n t/T))` with :math:`k_n = T/(2\pi n)`
    [s]. Returns ``p``, ``q`` and ``k``.
    """
    n = np.asarray(harmonics, float)[None, :]
    period = np.asarray(periods_s, float)[:, None]
    duty = np.asarray(duties, float)[:, None]
    swing = np.asarray(swings_w, float)[:, None]
    amp = harmonic_amplitude_w(n, duty, swing) * np.sign(np.sin(n * math.pi * duty))
    return (
        amp * np.cos(n * math.pi * duty),
        amp * np.sin(n * math.pi * duty),
        period / (2 * math.pi * n),
    )


def _clock(harmonics, points: int) -> tuple[NDArray, NDArray]:
    r""":math:`\cos` and :math:`\sin` of :math:`2\pi n t/T` at the ``points`` points
    :math:`t/T = k/M` of one period, shape (N, M); the angle reduced exactly
    (:math:`nk \bmod M`)."""
    n = np.asarray(harmonics, int)[:, None]
    angle = 2 * math.pi * ((n * np.arange(points)[None, :]) % points) / points
    return np.cos(angle), np.sin(angle)


def _line_waves_jobs(harmonics, periods_s, duties, swings_w, points):
    """Line n of each job's square wave over one period and its integral, on ``points`` points
    from the start of its compute phase: (J, N, M) [W], (J, N, M) [J] (:func:`_phasors`)."""
    p, q, k = (x[:, :, None] for x in _phasors(harmonics, periods_s, duties, swings_w))
    cos, sin = _clock(harmonics, points)
    return p * cos + q * sin, k * (p * sin - q * cos)


def storage_for_lines(
    line_deviation_hz: NDArray,
    budget_hz: NDArray,
    rule: str,
    harmonics: NDArray,
    period_s: float,
    duty: float,
    swing_w: float,
    costs: Costs | None = None,
) -> StorageDesign | None:
    r"""The cheapest store that brings one job's lines within every row's budget.

    Parameters
    ----------
    line_deviation_hz : numpy.ndarray
        The job's deviation through each line at its request, shape (R, N) [Hz].
    budget_hz : numpy.ndarray
        What the rest of the fleet leaves of the limit, shape (R,) [Hz].
    rule : str
        ``envelope``: the lines of a row add; ``line``: each line on its own.
    harmonics : numpy.ndarray
        Orders of the lines, shape (N,).
    period_s, duty, swing_w : float
        The job's period [s], duty [-] and grid-side swing :math:`N(P_\mathrm{TDP} -
        P_\mathrm{idle})/\eta` [W].
    costs : Costs, optional
        Storage prices: the objective is their cost per day (the rating alone without them).

    Returns
    -------
    StorageDesign or None
        None when a row is over its budget without the job.
    """
    out = _storage(
        np.asarray(line_deviation_hz, float)[:, None, :],
        np.asarray(budget_hz, float),
        rule,
        harmonics,
        [period_s],
        [duty],
        [swing_w],
        costs,
    )
    return None if out is None else out[0]


def fleet_storage(case: str | Case, study: Study | None = None) -> list[StorageDesign] | None:
    """One store per job, cheapest in all, that brings the whole request within the limit.

    Under ``line`` each job's largest line counts on a row (the optimiser's rows). Returns one
    :class:`StorageDesign` per job (a job whose lines need no store gets a zero one).
    ``study`` may pass the case's :class:`~advisor.coefficients.Study` (on a network grid,
    :func:`advisor.network.lines.network_study`); by default the case's two-area one.
    """
    case = load_case(case)
    study = study or Study.from_case(case)
    fl = study.fleet
    k, o, j, _ = study.shape
    _, c = study.coefficients()
    lines = (c * fl.n_gpu[:, None]).reshape(k * o, j, -1)
    return _storage(
        lines,
        np.full(k * o, study.limit_hz),
        study.rule,
        study.harmonics,
        fl.iteration_period_s,
        fl.duty,
        fl.swing_w * fl.n_gpu,
        case.costs,
    )


def _fit_shares(dev: NDArray, ys: NDArray, budget: NDArray, rule: str) -> NDArray:
    """Shares of the lines removed, onto the rows exactly.

    A solver's point meets the rows to its tolerance and may leave round-off shares on lines
    it does not need. Shares below 1e-3 (else below 1e-6) are dropped, and what is left of the
    others is shrunk by the one factor f in [0, 1] (largest, found by bisection: the rows grow
    with f) that meets every row; if dropping them leaves no such factor, every share is kept
    and shrunk alike.

    ``dev`` (R, J, N) [Hz] and ``ys`` (J, N); ``budget`` (R,) [Hz] shared by the jobs: one
    factor for them all; or (R, J): each job against its own column, with its own factor (the
    jobs' bisections run side by side).
    """
    shared = budget.ndim == 1
    n_jobs = ys.shape[0]
    groups = 1 if shared else n_jobs

    def excess(shares, active, f):
        f_job = np.broadcast_to(f, (n_jobs,)) if shared else f
        left = np.where(active, f_job[:, None] * (1 - shares), 1 - shares)
        per_job = rule_deviation_per_gpu_hz(dev * left[None], rule)  # (R, J)
        if shared:
            return np.max(per_job.sum(axis=1) - budget, keepdims=True)
        return np.max(per_job - budget, axis=0, initial=-np.inf)

    def of_jobs(per_group):
        return np.broadcast_to(per_group, (n_jobs,)) if shared else per_group

    shares, active = ys.copy(), np.zeros(ys.shape, bool)
    chosen = np.zeros(groups, bool)  # groups whose rows a factor can meet
    for drop in (1e-3, 1e-6, 0.0):
        kept = np.where(ys < drop, 0.0, ys)
        ok = ~chosen & (excess(kept, kept > 0, np.zeros(groups)) <= 0)
        take = of_jobs(ok)
        shares[take], active[take] = kept[take], kept[take] > 0
        chosen |= ok
    lo, hi = np.zeros(groups), np.ones(groups)
    whole = excess(shares, active, hi) <= 0  # the shares meet the rows as they are
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        ok = excess(shares, active, mid) <= 0
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    f = of_jobs(np.where(whole, 1.0, lo))[:, None]
    fitted = np.where(active, 1 - f * (1 - shares), 0.0)
    return np.where(of_jobs(chosen)[:, None], fitted, ys)


def storage_each(
    line_deviation_hz: NDArray,
    budget_hz: NDArray,
    rule: str,
    harmonics: NDArray,
    periods_s: NDArray,
    duties: NDArray,
    swings_w: NDArray,
    costs: Costs | None = None,
) -> list[StorageDesign | None]:
    """:func:`storage_for_lines` for several jobs at once, each against its own budgets.

    ``line_deviation_hz`` has shape (R, J, N) and ``budget_hz`` (R, J): job j's rows are
    ``budget_hz[:, j]``. The programmes are independent, so one solve of them stacked, as
    independent blocks of one programme, is each job's own optimum (the objective is a sum over
    jobs); it spares the per-solve overhead. One status for all: if the solve fails, every
    job's design carries it (NaN shares and figures).
    """
    return _storage(
        np.asarray(line_deviation_hz, float),
        np.asarray(budget_hz, float),
        rule,
        harmonics,
        periods_s,
        duties,
        swings_w,
        costs,
    )


def _storage(dev, budget, rule, harmonics, periods, duties, swings, costs):
    """The storage programme over jobs: dev (R, J, N) [Hz]; budget (R,) [Hz] shared by the jobs,
    or (R, J) for independent jobs (then a job over its budget without a store gets None)."""
    _, n_jobs, n_lines = dev.shape
    independent = budget.ndim == 2
    zero = StorageDesign(st.OPTIMAL, np.zeros(n_lines), 0.0, 0.0, 0.0)
    per_job = rule_deviation_per_gpu_hz(dev, rule)  # (R, J)
    if independent:
        hopeless = np.any(budget < 0, axis=0)  # a row over without the job
        fits = np.all(per_job <= budget, axis=0) & ~hopeless
        if np.all(fits | hopeless):
            return [None if h else zero for h in hopeless]
        live = ~(fits | hopeless)
    else:
        if np.any(budget < 0):
            return None
        if np.all(per_job.sum(axis=1) <= budget):
            return [zero] * n_jobs
        hopeless = np.zeros(n_jobs, bool)
        live = np.ones(n_jobs, bool)
    periods, duties = np.asarray(periods, float), np.asarray(duties, float)
    swings = np.asarray(swings, float)
    u, big_u = _line_waves_jobs(harmonics, periods, duties, swings, STORAGE_GRID_POINTS)
    present = np.abs(u).max(axis=2) > 0  # (J, N): a vanished harmonic has no line to remove
    reaches = dev.max(axis=0) > 0  # (J, N)
    upper = (present & reaches & live[:, None]).astype(float)
    status, shares = _storage_lp(dev, budget, rule, u, big_u, upper, periods, swings, costs)
    if not st.has_solution(status):
        bad = StorageDesign(status, np.full(n_lines, np.nan), math.nan, math.nan, math.nan)
        return [bad] * n_jobs
    if independent:
        ys = shares.copy()
        ys[live] = _fit_shares(dev[:, live], shares[live], budget[:, live], rule)
    else:
        ys = _fit_shares(dev, shares, budget, rule)
    return _designs(ys, hopeless, status, harmonics, periods, duties, swings, costs or Costs())


def _objective(jobs, periods, swings, costs):
    """Cost of each job's rating and energy in the programme's units, (2, J') [per unit].

    The rating is taken in swings and the energy in swing-periods, so that every term is near
    one. With prices: their cost per day (scaled by the larger price and the swing) and 1e-6 of
    the rating to choose among equal costs; without: the rating, and 1e-3 of the energy.
    """
    costs = costs or Costs()
    c_p = costs.storage_power_per_kw_day or 0.0
    c_e = costs.storage_energy_per_kwh_day or 0.0
    p_unit = np.maximum(swings[jobs], 1.0)
    e_unit = p_unit * periods[jobs]
    if max(c_p, c_e) > 0:
        price_scale = max(c_p, c_e) * p_unit / 1e3
        on_p = c_p * p_unit / 1e3 / price_scale + 1e-6
        on_e = c_e * e_unit / J_PER_KWH / price_scale
    else:
        on_p, on_e = np.ones(jobs.size), np.full(jobs.size, 1e-3)
    return np.stack([on_p, on_e]), p_unit, e_unit


#: Points of the period the storage programme starts from, per job (evenly spaced); the other
#: points of the grid are added where the solution exceeds them (constraint generation).
STORAGE_START_POINTS = 4
#: A point of the grid whose rating or state-of-charge bound the solution exceeds by more than
#: this is added to the programme [swings, swing-periods].
STORAGE_CUT_TOL = 1e-9
#: HiGHS options of the storage programme (a test may set an iteration limit).
HIGHS_OPTIONS: dict[str, object] = {}


def _storage_lp(dev, budget, rule, u, big_u, upper, periods, swings, costs):
    r"""The least-cost shares of each job's lines that a store removes: a linear programme.

    Per job i in the programme, the shares :math:`y_{in} \in [0, \bar y_{in}]`, the rating
    :math:`P_i \ge |\sum_n y_{in} u_{in}(t)|` and the state-of-charge bounds
    :math:`E^-_i \le \sum_n y_{in} U_{in}(t) \le E^+_i` on the M points of one period, and the
    rows (:func:`_budget_rows`); the cost (:func:`_objective`) is linear in the rating and
    :math:`E^+_i - E^-_i`. The rating is taken in swings and the energy in swing-periods.

    Built as sparse matrices and solved by HiGHS (:func:`_highs_model`) without a modelling layer,
    all jobs in one programme (independent jobs as independent blocks of it). Of the 4 M
    constraints of a job's period only a few bind at the optimum: the programme starts from
    :data:`STORAGE_START_POINTS` of them, and every round adds each point where the solution
    exceeds a bound by more than :data:`STORAGE_CUT_TOL` and more than at its neighbours, until
    none does; the optimum of the last round then meets every point of the grid, so it is the
    optimum of the whole programme (it is that of a relaxation of it).

    Returns
    -------
    tuple of (str, numpy.ndarray)
        The advisor status and the shares, shape (J, N), clipped to [0, 1] (zero for the jobs
        left out: those with no line to remove).
    """
    n_all, n_lines = upper.shape
    shares = np.zeros((n_all, n_lines))
    jobs = np.flatnonzero(upper.any(axis=1))
    n_jobs, m = jobs.size, u.shape[2]
    if n_jobs == 0:
        return st.OPTIMAL, shares
    n_y = n_jobs * n_lines
    weights, p_unit, e_unit = _objective(jobs, periods, swings, costs)
    waves = np.stack([u[jobs] / p_unit[:, None, None], big_u[jobs] / e_unit[:, None, None]])
    y_lo, rows, rows_lo, rows_hi, n_top = _budget_rows(dev, budget, rule, jobs)
    y_hi = upper[jobs].ravel()
    if np.any(y_lo > y_hi):
        return st.INFEASIBLE, shares  # a line would have to go that the store cannot remove
    n_cols = n_y + 3 * n_jobs + n_top
    # columns: y (job-major, N a job), rating, energy high, energy low, then the tops (if any)
    col_lo = np.concatenate([y_lo, np.zeros(n_jobs), np.full(2 * n_jobs, -np.inf), np.zeros(n_top)])
    col_hi = np.concatenate([y_hi, np.full(3 * n_jobs + n_top, np.inf)])
    cost = np.concatenate([np.zeros(n_y), weights[0], weights[1], -weights[1], np.zeros(n_top)])
    rows = sp.hstack([rows[:, :n_y], sp.csr_array((rows.shape[0], 3 * n_jobs)), rows[:, n_y:]])
    # the rating's points for every job; the state of charge's only where it has a price
    priced_e = weights[1] > 0
    present = np.zeros((4, n_jobs, m), bool)
    start = np.zeros(m, bool)
    start[:: max(1, m // STORAGE_START_POINTS)] = True
    present[:2] = start
    present[2:] = start & priced_e[:, None]
    first = sp.vstack([rows, _wave_rows(waves, present, n_cols)], format="csr")
    lo = np.concatenate([rows_lo, _wave_bounds(present)[0]])
    hi = np.concatenate([rows_hi, _wave_bounds(present)[1]])
    h = _highs_model(cost, first, lo, hi, col_lo, col_hi)
    for _ in range(4 * m * n_jobs + 1):  # a round adds at least one of the 4 M J' points
        with quiet_stdout():
            h.run()
        status = st.from_highs(h.getModelStatus(), h.getInfo().primal_solution_status == 2)
        if not st.has_solution(status):
            return status, shares
        x = np.asarray(h.getSolution().col_value, float)
        y = x[:n_y].reshape(n_jobs, n_lines)
        bound = x[n_y : n_y + 3 * n_jobs].reshape(3, n_jobs)[:, :, None]
        w = np.einsum("jn,jnm->jm", y, waves[0])
        soc = np.einsum("jn,jnm->jm", y, waves[1])
        excess = np.stack([w - bound[0], -w - bound[0], soc - bound[1], bound[2] - soc])
        excess[2:, ~priced_e] = -np.inf
        excess[present] = -np.inf
        cut = (
            (excess > STORAGE_CUT_TOL)
            & (excess >= np.roll(excess, 1, axis=2))
            & (excess >= np.roll(excess, -1, axis=2))
        )
        if not cut.any():
            shares[jobs] = np.clip(y, 0.0, 1.0)
            return status, shares
        present |= cut
        new = _wave_rows(waves, cut, n_cols)
        new_lo, new_hi = _wave_bounds(cut)
        h.addRows(new.shape[0], new_lo, new_hi, new.nnz, new.indptr, new.indices, new.data)
    return st.FAILED, shares  # not reached: every point would be in the programme by now


def _budget_rows(dev, budget, rule, jobs):
    """The rows' constraints of the storage programme on the shares of the jobs ``jobs``.

    ``budget`` (R,) is shared by all the jobs (the others' lines stay as they are); (R, J)
    holds one column of budgets per job. ``envelope``: the lines left on a row,
    :math:`\\sum_n d_{rn}(1 - y_n)`, within its budget (a row per job and row when
    independent), each row scaled to one. ``line`` for one job or independent jobs: each line
    left within the budget, a lower bound on its share. ``line`` for several jobs sharing the
    rows: each job's largest line left on a row, a column :math:`t_{ri} \\ge d_{rin}(1 -
    y_{in})` in units of the largest budget, the row's sum of them within its budget.

    Returns
    -------
    tuple
        Lower bounds on the shares (J' N,) (``-inf`` where none), the rows over the columns
        ``[y, t]`` (CSR), their lower and upper bounds, and the number of columns t.
    """
    r_rows, n_all, n_lines = dev.shape
    n_jobs = jobs.size
    n_y = n_jobs * n_lines
    sub = dev[:, jobs, :]  # (R, J', N)
    if budget.ndim == 2:
        left = budget[:, jobs]  # (R, J')
    else:
        rest = np.setdiff1d(np.arange(n_all), jobs)
        if rule == "envelope":
            left = budget - dev[:, rest, :].sum(axis=(1, 2))
        else:
            left = budget - np.clip(dev[:, rest, :], 0, None).max(axis=2, initial=0).sum(axis=1)
        left = np.broadcast_to(left[:, None], (r_rows, n_jobs))
    if rule == "envelope":
        # sum_n d (1 - y) <= b, i.e. d @ y >= sum_n d - b
        if budget.ndim == 2:
            rr, ii = np.meshgrid(np.arange(r_rows), np.arange(n_jobs), indexing="ij")
            rr, ii = rr.ravel(), ii.ravel()
            scale = np.maximum(np.abs(sub).max(axis=2), 1e-300).ravel()  # (R J',)
            coef = sub.reshape(-1, n_lines) / scale[:, None]
            cols = ii[:, None] * n_lines + np.arange(n_lines)
            a = sp.csr_array(
                (coef.ravel(), (np.repeat(np.arange(rr.size), n_lines), cols.ravel())),
                shape=(rr.size, n_y),
            )
            need = (sub.sum(axis=2) - left).ravel() / scale
        else:
            scale = np.maximum(np.abs(sub).max(axis=(1, 2)), 1e-300)
            a = sp.csr_array(sub.reshape(r_rows, n_y) / scale[:, None])
            need = (sub.sum(axis=(1, 2)) - left[:, 0]) / scale
        return np.zeros(n_y), a, need, np.full(need.size, np.inf), 0
    if budget.ndim == 2 or n_jobs == 1:
        # each line on its own: d (1 - y) <= b, i.e. y >= 1 - b / d
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(sub > 0, 1 - left[:, :, None] / sub, -np.inf).max(axis=0)
        return np.clip(need, 0.0, None).ravel(), sp.csr_array((0, n_y)), np.zeros(0), np.zeros(0), 0
    unit = max(float(np.abs(budget).max()), 1e-300)
    rr, ii, nn = np.nonzero(sub > 0)
    k = rr.size
    n_top = r_rows * n_jobs
    # d y + t >= d (the line left within its row's top), in units of the largest budget
    line = sp.csr_array(
        (
            np.concatenate([sub[rr, ii, nn] / unit, np.ones(k)]),
            (np.tile(np.arange(k), 2), np.concatenate([ii * n_lines + nn, n_y + rr * n_jobs + ii])),
        ),
        shape=(k, n_y + n_top),
    )
    per_row = sp.hstack(
        [sp.csr_array((r_rows, n_y)), sp.kron(sp.eye(r_rows), np.ones((1, n_jobs)))],
        format="csr",
    )
    a = sp.vstack([line, per_row], format="csr")
    lo = np.concatenate([sub[rr, ii, nn] / unit, np.full(r_rows, -np.inf)])
    hi = np.concatenate([np.full(k, np.inf), left[:, 0] / unit])
    return np.zeros(n_y), a, lo, hi, n_top


def _wave_rows(waves: NDArray, pick: NDArray, n_cols: int) -> sp.csr_array:
    """Rows of the rating and state-of-charge bounds at the points ``pick`` (4, J', M): kind 0
    :math:`w - P`, 1 :math:`w + P`, 2 :math:`U - E^+`, 3 :math:`U - E^-`, over the columns
    of :func:`_storage_lp`; ``waves`` (2, J', N, M) the lines and their integrals per share."""
    _, n_jobs, n_lines, _ = waves.shape
    kk, ii, tt = np.nonzero(pick)
    k = kk.size
    coef = waves[kk // 2, ii, :, tt]  # (K, N)
    y_cols = ii[:, None] * n_lines + np.arange(n_lines)
    aux = n_jobs * n_lines + np.where(kk < 2, 0, np.where(kk == 2, 1, 2)) * n_jobs + ii
    rows = np.concatenate([np.repeat(np.arange(k), n_lines), np.arange(k)])
    cols = np.concatenate([y_cols.ravel(), aux])
    vals = np.concatenate([coef.ravel(), np.where(kk == 1, 1.0, -1.0)])
    keep = vals != 0  # a vanished line has no coefficient
    return sp.csr_array((vals[keep], (rows[keep], cols[keep])), shape=(k, n_cols))


def _wave_bounds(pick: NDArray) -> tuple[NDArray, NDArray]:
    """Bounds of the rows of :func:`_wave_rows`: kinds 0 and 2 at most 0, 1 and 3 at least 0."""
    kk = np.nonzero(pick)[0]
    upper_only = (kk == 0) | (kk == 2)
    return np.where(upper_only, -np.inf, 0.0), np.where(upper_only, 0.0, np.inf)


def _highs_model(cost, a, row_lo, row_hi, col_lo, col_hi) -> highspy.Highs:
    """HiGHS (highspy, no modelling layer) loaded with: minimise ``cost @ x`` over ``row_lo <=
    a x <= row_hi``, ``col_lo <= x <= col_hi``; silent, with :data:`HIGHS_OPTIONS`."""
    a = sp.csc_array(a)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = a.shape[1], a.shape[0]
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_, lp.col_upper_ = np.asarray(col_lo, float), np.asarray(col_hi, float)
    lp.row_lower_, lp.row_upper_ = np.asarray(row_lo, float), np.asarray(row_hi, float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = a.indptr
    lp.a_matrix_.index_ = a.indices
    lp.a_matrix_.value_ = a.data
    with quiet_stdout():
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        for key, value in HIGHS_OPTIONS.items():
            h.setOptionValue(key, value)
        h.passModel(lp)
    return h


def _designs(ys, hopeless, status, harmonics, periods, duties, swings, costs):
    """Each job's store from its final shares: rating and state of charge on a grid eight
    times finer than the programme's, round-trip losses at the case's efficiency."""
    n_lines = ys.shape[1]
    zero = StorageDesign(st.OPTIMAL, np.zeros(n_lines), 0.0, 0.0, 0.0)
    out: list[StorageDesign | None] = [None if h else zero for h in hopeless]
    used = np.flatnonzero(ys.any(axis=1) & ~hopeless)
    if used.size == 0:
        return out
    p, q, k = _phasors(harmonics, periods[used], duties[used], swings[used])
    cos, sin = _clock(harmonics, 8 * STORAGE_GRID_POINTS)
    y = ys[used]
    # einsum, not BLAS: a small product through a threaded BLAS can cost 30 ms on busy cores
    w = np.einsum("jn,nm->jm", y * p, cos) + np.einsum("jn,nm->jm", y * q, sin)  # output [W]
    soc = np.einsum("jn,nm->jm", y * k * p, sin) - np.einsum("jn,nm->jm", y * k * q, cos)  # [J]
    discharged = np.clip(w, 0, None).mean(axis=1) * periods[used]  # J per cycle
    rte = costs.storage_round_trip_efficiency
    loss = discharged * (1 / rte - 1) * SECONDS_PER_DAY / periods[used] / J_PER_MWH
    rating, energy = np.abs(w).max(axis=1), np.ptp(soc, axis=1)
    for j, i in enumerate(used):
        out[i] = StorageDesign(status, ys[i], float(rating[j]), float(energy[j]), float(loss[j]))
    return out


def request_remedies(case: str | Case, study: Study | None = None) -> dict:
    """The hardware alternatives to changing any schedule: floors and stores for the request.

    ``study`` may pass the case's :class:`~advisor.coefficients.Study` (on a network grid,
    :func:`advisor.network.lines.network_study`); by default the case's two-area one.

    Returns
    -------
    dict
        ``request_safe`` (the screen's own fleet verdict), ``currency`` (None without any
        price), and, when it is not safe,
        ``floors`` (:func:`fleet_floors`) and ``storage`` (:func:`fleet_storage`), each with a
        ``status``, per-job rows of the jobs that need one, totals and ``cost_per_day`` (None
        where the case gives no price). A floor's row holds it as an NVML power-smoothing
        profile too (``power_smoothing``, :func:`advisor.smoothing.floor_remedy`).
    """
    case = load_case(case)
    study = study or Study.from_case(case)
    fl = study.fleet
    rows, _ = _screen_rows(study)
    currency = case.costs.currency if priced(case.costs) else None
    if np.all(rows.sum(axis=1) <= study.limit_hz):  # the screen's own fleet verdict
        return {"request_safe": True, "currency": currency}
    floors = fleet_floors(case, study)
    floor_rows = [
        {
            "job": name,
            "floor_w": float(floors.setting_w[i]),
            "exact_floor_w": float(floors.floor_w[i]),
            "idle_w": float(fl.idle_w[i]),
            "extra_mwh_per_day": float(floors.extra_mwh_per_day[i]),
            "cost_per_day": energy_cost_per_day(case.costs, floors.extra_mwh_per_day[i]),
            "power_smoothing": floor_remedy(
                float(floors.floor_w[i]),
                float(floors.scale[i]),
                study.harmonics,
                float(fl.iteration_period_s[i]),
                float(fl.duty[i]),
                float(fl.tdp_w[i]),
                float(fl.idle_w[i]),
                float(fl.efficiency[i]),
                float(fl.n_gpu[i]),
            ),
        }
        for i, name in enumerate(fl.names)
        if floors.scale[i] < 1.0
    ]
    total_mwh = float(np.nansum(floors.extra_mwh_per_day))
    stores = fleet_storage(case, study) or []
    store_rows = [
        {
            "job": name,
            "site": case.jobs[i].site,
            "storage_mw": d.power_w / 1e6,
            "storage_kwh": d.energy_kwh,
            "lines": d.lines,
            "loss_mwh_per_day": d.loss_mwh_per_day,
            "cost_per_day": storage_cost_per_day(case.costs, d),
        }
        for i, (name, d) in enumerate(zip(fl.names, stores, strict=True))
        if d.lines
    ]

    def total(rows):
        costs = [r["cost_per_day"] for r in rows]
        return None if not costs or any(x is None for x in costs) else float(sum(costs))

    return {
        "request_safe": False,
        "currency": currency,
        "floors": {
            "status": floors.status,
            "binding": floors.binding,
            "extra_mwh_per_day": total_mwh,
            "cost_per_day": total(floor_rows),
            "jobs": floor_rows,
        },
        "storage": {
            "status": stores[0].status if stores else st.FAILED,
            "storage_mw": float(sum(r["storage_mw"] for r in store_rows)),
            "cost_per_day": total(store_rows),
            "jobs": store_rows,
        },
    }


# ---- costs ----------------------------------------------------------------------------------
def priced(costs: Costs | None) -> bool:
    """Whether ``costs`` gives any price to rank by (``costs: {}`` gives none)."""
    return costs is not None and any(
        v is not None
        for v in (
            costs.lost_throughput_per_gpu_hour,
            costs.energy_per_mwh,
            costs.storage_power_per_kw_day,
            costs.storage_energy_per_kwh_day,
            costs.move_per_gpu_day,
        )
    )


def throughput_cost_per_day(costs: Costs | None, lost_gpu_hours_per_day: float) -> float | None:
    """Value of the training not done [currency/day]; None without the price."""
    if costs is None or costs.lost_throughput_per_gpu_hour is None:
        return None
    return float(lost_gpu_hours_per_day * costs.lost_throughput_per_gpu_hour)


def energy_cost_per_day(costs: Costs | None, mwh_per_day: float) -> float | None:
    """Price of extra energy [currency/day]; None without the price."""
    if costs is None or costs.energy_per_mwh is None:
        return None
    return float(mwh_per_day * costs.energy_per_mwh)


def storage_cost_per_day(costs: Costs | None, design: StorageDesign) -> float | None:
    """Rating, capacity and round-trip losses of a store [currency/day]; None without prices."""
    if costs is None or (
        costs.storage_power_per_kw_day is None and costs.storage_energy_per_kwh_day is None
    ):
        return None
    total = (costs.storage_power_per_kw_day or 0.0) * design.power_w / 1e3
    total += (costs.storage_energy_per_kwh_day or 0.0) * design.energy_kwh
    losses = energy_cost_per_day(costs, design.loss_mwh_per_day)
    return float(total + (losses or 0.0))
