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
from . import status as st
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
    pad = [j for j, job in enumerate(jobs) if isinstance(job.schedule, PaddingSchedule)]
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
    rng = np.random.default_rng(0)
    for s in range(starts):
        t0 = periods[pad].copy() if s == 0 else rng.uniform(t_req[pad], t_max)
        x0 = np.concatenate([t0, gpus / np.maximum(hi_n, 1)])
        with quiet_stdout():
            # a hair inside the limit, so that round-off in the finite differences cannot
            # leave the point just outside it
            sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=1.0 - 1e-7)
        if not st.has_solution(st.from_ipopt(solver.stats()["return_status"])):
            continue
        x = np.asarray(sol["x"]).ravel()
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
