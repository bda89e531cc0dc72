"""Continuous refinement of padding jobs with casadi and IPOPT.

A padding job may take any period in [T_request, max_iteration_period_s]; its deviation is
nonconvex in T (resonance peaks of every harmonic, and duty zeros of |sin(nπ t_c/T)|). Starting
from the best discrete plan (periods on the grid of :mod:`advisor.optimizer.options`), the NLP

.. math::

    \\max \\sum_j p_j \\theta_j(T_j) N_j \\quad\\text{s.t.}\\quad
    \\sum_j N_j c_{r}(j, T_j) \\le \\Delta f_\\max \\;\\forall r,\\quad
    T_j \\in [T_j^{req}, T_j^{max}],\\ \\underline N_j \\le N_j \\le \\overline N_j,

is solved by IPOPT from several starts, the sizes of the other jobs free at their planned
schedules. The per-GPU deviation :math:`c_r(j, T)` is not written again for casadi: a
:class:`casadi.Callback` evaluates the screening core's own tensor
(:func:`advisor.optimizer.options.option_coefficients_hz`), with derivatives by central finite
differences and a limited-memory Hessian. A result is kept only if, with whole GPUs, the
screening core re-checks it feasible and it beats the discrete plan.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..case import PaddingSchedule
from .discrete import fit_sizes, quiet_stdout
from .options import option_coefficients_hz

if TYPE_CHECKING:
    from .plan import _Problem

__all__ = ["refine_padding"]


class _Deviation(ca.Callback):
    """Per-GPU deviation of one padding job on every row, as a function of its period."""

    def __init__(self, name: str, fn, n_rows: int) -> None:
        ca.Callback.__init__(self)
        self._fn = fn
        self._rows = n_rows
        self.construct(name, {"enable_fd": True, "fd_method": "central"})

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self._rows, 1)

    def eval(self, arg):
        return [ca.DM(self._fn(float(arg[0])))]


def refine_padding(
    p: _Problem,
    choice: NDArray,
    gpus: NDArray,
    periods: NDArray,
    duties: NDArray,
    upper: float | None,
    starts: int = 4,
):
    """Improve the padding jobs' periods (and every size) from the discrete plan.

    Returns
    -------
    tuple or None
        ``(periods, duties, thetas, gpus, note)`` of a better plan that passes the re-check,
        or None.
    """
    case, study, prog = p.case, p.study, p.programme
    jobs = case.jobs
    pad = [
        j
        for j, job in enumerate(jobs)
        if isinstance(job.schedule, PaddingSchedule)
        and job.schedule.max_iteration_period_s > job.requested_period_s
    ]
    if not pad:
        return None
    rows = prog.deviation.shape[0]
    limit = prog.limit_hz
    n_jobs = len(jobs)
    priority = np.array([j.priority for j in jobs])
    t_req = np.array([j.requested_period_s for j in jobs])
    t_comp = np.array([j.requested_duty * j.requested_period_s for j in jobs])
    lo_n, hi_n = prog.smallest, prog.largest
    theta_fixed = np.minimum(1.0, p.opts.throughput[choice])
    c_fixed = prog.deviation[:, choice]  # (R, J) at the planned schedules

    def dev_of(j: int):
        def fn(t: float) -> NDArray:
            c = option_coefficients_hz(
                study, np.array([j]), np.array([t]), np.array([t_comp[j] / t])
            )
            return c.reshape(rows) / limit

        return fn

    callbacks = [_Deviation(f"dev_{j}", dev_of(j), rows) for j in pad]
    t_max = np.array([jobs[j].schedule.max_iteration_period_s for j in pad])

    tv = ca.MX.sym("T", len(pad))
    nv = ca.MX.sym("n", n_jobs)  # sizes as fractions of the request
    scale = float(np.sum(priority * hi_n)) or 1.0
    theta = [1.0] * n_jobs
    load = ca.MX.zeros(rows, 1)
    for j in range(n_jobs):
        if j in pad:
            i = pad.index(j)
            theta[j] = t_req[j] / tv[i]
            load = load + callbacks[i](tv[i]) * (nv[j] * hi_n[j])
        else:
            theta[j] = float(theta_fixed[j])
            load = load + ca.DM(c_fixed[:, j] / limit) * (nv[j] * hi_n[j])
    objective = sum(priority[j] * hi_n[j] * nv[j] * theta[j] for j in range(n_jobs)) / scale
    nlp = {"x": ca.vertcat(tv, nv), "f": -objective, "g": load}
    opts = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": 300,
        "ipopt.tol": 1e-9,
        "ipopt.hessian_approximation": "limited-memory",
    }
    with quiet_stdout():
        solver = ca.nlpsol("refine", "ipopt", nlp, opts)
    lbx = np.concatenate([t_req[pad], lo_n / np.maximum(hi_n, 1)])
    ubx = np.concatenate([t_max, np.ones(n_jobs)])

    base = float(np.sum(priority * gpus * theta_fixed))
    best = None
    # a dense one-dimensional search per padding job first (the others held), a few rounds of
    # coordinate ascent: the global structure of the resonance peaks, which IPOPT alone misses
    dense_t, dense_n = _coordinate_ascent(p, pad, periods, duties, gpus, t_comp, t_max)
    cand = _whole_and_checked(p, choice, pad, dense_t[pad], dense_n, t_comp)
    if cand is not None:
        value = float(np.sum(priority * cand[3] * np.minimum(1.0, cand[2])))
        if value > base * (1 + 1e-9):
            best = (value, cand)
    rng = np.random.default_rng(0)
    for s in range(starts + 1):
        if s == 0:
            t0 = dense_t[pad].copy()
        elif s == 1:
            t0 = periods[pad].copy()
        else:
            t0 = rng.uniform(t_req[pad], t_max)
        sizes0 = dense_n if s == 0 else gpus
        x0 = np.concatenate([t0, sizes0 / np.maximum(hi_n, 1)])
        with quiet_stdout():
            # a hair inside the limit, so that round-off in the finite differences cannot
            # leave the point just outside it
            sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=1.0 - 1e-7)
        # any iterate is a candidate, converged or not: the re-check below is the arbiter
        x = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(x)):
            continue
        x = np.clip(x, lbx, ubx)  # IPOPT relaxes bounds by its tolerance
        t = x[: len(pad)]
        # a move below round-off is no move
        t = np.where(np.isclose(t, t_req[pad], rtol=1e-9, atol=0), t_req[pad], t)
        x[: len(pad)] = t
        cand = _whole_and_checked(p, choice, pad, x[: len(pad)], x[len(pad) :] * hi_n, t_comp)
        if cand is None:
            continue
        value = float(np.sum(priority * cand[3] * np.minimum(1.0, cand[2])))
        if value > base * (1 + 1e-9) and (best is None or value > best[0]):
            best = (value, cand)
    if best is None:
        return None
    value, (periods, duties, thetas, sizes) = best
    note = f"padding periods refined by IPOPT: objective {base:,.1f} -> {value:,.1f}"
    return periods, duties, thetas, sizes, note


#: Periods per padding job in the dense search.
DENSE_POINTS = 2000


def _coordinate_ascent(p, pad, periods, duties, gpus, t_comp, t_max, rounds: int = 3):
    """Each padding job in turn takes its best period on a dense grid, the rest of the plan held:
    its size is the largest the rows' budgets allow there, its value p·θ(T)·N."""
    prog = p.programme
    k, o, _, _ = p.study.shape
    periods = periods.astype(float).copy()
    duties = duties.astype(float).copy()
    sizes = gpus.astype(float).copy()
    jobs = np.arange(len(p.case.jobs))
    for _ in range(rounds):
        moved = False
        for i, j in enumerate(pad):
            duties[pad] = t_comp[pad] / periods[pad]
            c_now = option_coefficients_hz(p.study, jobs, periods, duties).reshape(k * o, -1)
            others = c_now @ sizes - c_now[:, j] * sizes[j]
            budget = prog.limit_hz - others
            t0 = p.case.jobs[j].requested_period_s
            grid = np.geomspace(t0, t_max[i], DENSE_POINTS)
            grid = np.unique(np.concatenate([grid, [periods[j]]]))
            c = option_coefficients_hz(p.study, np.full(grid.size, j), grid, t_comp[j] / grid)
            c = c.reshape(k * o, -1)
            with np.errstate(divide="ignore", invalid="ignore"):
                room = np.where(c > 0, budget[:, None] / c, np.inf).min(axis=0)
            n = np.floor(np.clip(room, 0, prog.largest[j]))
            ok = n >= prog.smallest[j]
            if not ok.any():
                continue
            value = np.where(ok, t0 / grid * n, -np.inf)
            b = int(np.argmax(value))
            current = t0 / periods[j] * sizes[j]
            if value[b] > current * (1 + 1e-12):
                periods[j], sizes[j], moved = grid[b], n[b], True
        if not moved:
            break
    return periods, sizes


def _whole_and_checked(p: _Problem, choice, pad, t_pad, n_real, t_comp):
    """Whole GPUs, re-checked by the screening core; shrink padding sizes if round-off bites."""
    prog = p.programme
    jobs = np.arange(len(p.case.jobs))
    periods = p.opts.period_s[choice].copy()
    duties = p.opts.duty[choice].copy()
    thetas = p.opts.throughput[choice].copy()
    for i, j in enumerate(pad):
        periods[j] = t_pad[i]
        duties[j] = t_comp[j] / t_pad[i]
        thetas[j] = p.case.jobs[j].requested_period_s / t_pad[i]
    sizes = np.clip(np.floor(n_real + 1e-9), prog.smallest, prog.largest)
    k, o, _, _ = p.study.shape
    c = option_coefficients_hz(p.study, jobs, periods, duties).reshape(k * o, -1)
    fitted = fit_sizes(c, sizes, prog.smallest, prog.limit_hz)
    if fitted is None:
        return None
    return periods, duties, thetas, fitted
