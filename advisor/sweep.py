r"""The screen over many operating points at once (issue 7, first part: serial and vectorised).

For scenario s (:mod:`advisor.scenarios`), job j's line n deviates observed area o through mode
k by

.. math::

    N_j\,a_n(d_j)\,G(n/T_j;\ f_{sk}, \zeta_{sk}, E_{\mathrm{eq},sk}, b_{sk,\mathrm{site}(j)},
    b_{sk,o})

with the participations and equivalent energies of each scenario's area energies
(:func:`advisor.grid.participations_from_groups`) and the modal gain of eq. (5)
(:func:`advisor.grid.frequency_gain_hz_per_w`): the coefficient tensor of
:mod:`advisor.coefficients` with a leading scenario axis, built in blocks of scenarios so that
memory stays bounded. Per scenario and job: the deviation under the case's rule, its worst mode
and area, the verdict; per scenario: the fleet's deviation on each row
(:func:`advisor.criterion.fleet_deviation_many_hz`, the screening core's
:func:`~advisor.criterion.fleet_deviation_hz` over all the scenarios of a block at once) and its
margin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .case import Case, load_case
from .coefficients import Study
from .criterion import fleet_deviation_many_hz, rule_deviation_per_gpu_hz, scan_range_s
from .forcing import harmonic_amplitude_w
from .grid import frequency_gain_hz_per_w, group_masks, participations_from_groups
from .margin import study_margins
from .scenarios import Scenarios
from .smoothing import fleet_amplitudes_w

__all__ = [
    "BLOCK_FLOATS",
    "SweepPlans",
    "SweepResult",
    "blocks",
    "n_star_map",
    "request_fits",
    "scenario_coefficients_hz",
    "sweep_optimize",
    "sweep_screen",
    "sweep_windows",
]

#: Largest coefficient block built at once [floats] (16 MB).
BLOCK_FLOATS = 2_000_000


def scenario_coefficients_hz(
    study: Study, scenarios: Scenarios, case: Case, rows: slice = slice(None)
) -> NDArray:
    """Per-GPU deviation of every line in each scenario, shape (S, K, O, J, N) [Hz per GPU].

    The jobs at their requested schedules; ``rows`` selects scenarios. Exactly 0 for a vanished
    harmonic and for an area outside a mode, as in the screening core.
    """
    fl = study.fleet
    n = study.harmonics.astype(float)
    masks = group_masks(scenarios.area_names, [m.between for m in case.modes])
    b, e_eq = participations_from_groups(scenarios.kinetic_energy_j[rows], masks)  # (S,K,A),(S,K)
    f = n[None, :] / fl.iteration_period_s[:, None]  # (J, N)
    amp = harmonic_amplitude_w(n[None, :], fl.duty[:, None], fl.swing_w[:, None])  # (J, N)
    smoothed = fleet_amplitudes_w(fl, n, fl.iteration_period_s, fl.duty)  # a smoothed job's
    amp = amp if smoothed is None else smoothed
    area = fl.area_index
    fk = scenarios.frequency_hz[rows][:, :, None, None, None]
    zk = scenarios.damping_ratio[rows][:, :, None, None, None]
    gain = frequency_gain_hz_per_w(
        f[None, None, None],
        fk,
        zk,
        e_eq[:, :, None, None, None],
        b[:, :, area][:, :, None, :, None],  # (S, K, 1, J, 1)
        b[:, :, study.observed][:, :, :, None, None],  # (S, K, O, 1, 1)
        study.grid.nominal_frequency_hz,
    )
    return gain * amp


@dataclass(frozen=True)
class SweepResult:
    """What the screen found over the scenarios.

    Attributes
    ----------
    jobs : pandas.DataFrame
        One row per scenario and job: ``hour, job, deviation_mhz`` (the worst mode and observed
        area under the rule), ``mode, area`` (that row), ``margin_mhz``, ``verdict``.
    fleet : pandas.DataFrame
        One row per scenario: ``hour, deviation_mhz, mode, area`` (the fleet's worst row),
        ``margin_mhz``, ``verdict``.
    summary : pandas.DataFrame
        One row per job: ``hours_in_violation`` (of ``hours``), ``worst_hour``,
        ``worst_deviation_mhz``, ``worst_mode``, ``worst_area``.
    source : str
        The scenarios' source.
    failed : list
        Labels of the scenarios whose block was lost after its retries on a cluster: their rows
        have NaN deviations and the verdict ``not screened``, and ``hours`` in the summary
        counts only the screened ones.
    """

    jobs: pd.DataFrame
    fleet: pd.DataFrame
    summary: pd.DataFrame
    source: str
    failed: list = field(default_factory=list)


def _screen_block(case: Case, scenarios: Scenarios, rows: slice) -> dict[str, NDArray]:
    """The screen of scenarios ``rows`` (one task): per job the deviation [Hz] of its worst row
    (k * O + o, the least margin left below the row's planning limit, :mod:`advisor.margin`)
    and that row, per scenario the fleet's [Hz] and its row."""
    study = Study.from_case(case)
    k, o, j, _ = study.shape
    fl = study.fleet
    lim = study_margins(case, study).planning_limit_hz.reshape(k * o)
    c = scenario_coefficients_hz(study, scenarios, case, rows)  # (B, K, O, J, N)
    dev = rule_deviation_per_gpu_hz(c, study.rule) * fl.n_gpu  # (B, K, O, J)
    flat = dev.reshape(dev.shape[0], k * o, j)
    f_lines = study.harmonics[None, :] / fl.iteration_period_s[:, None]  # (J, N)
    coincidence = scenarios.damping_ratio[rows] * scenarios.frequency_hz[rows]  # (B, K)
    fd = fleet_deviation_many_hz(f_lines, c, fl.n_gpu, study.rule, coincidence)
    fd = fd.reshape(fd.shape[0], k * o)
    job_row = (flat - lim[None, :, None]).argmax(axis=1)  # (B, J)
    fleet_row = (fd - lim[None, :]).argmax(axis=1)  # (B,)
    return {
        "per_job": np.take_along_axis(flat, job_row[:, None, :], axis=1)[:, 0],
        "job_row": job_row,
        "fleet": fd[np.arange(fd.shape[0]), fleet_row],
        "fleet_row": fleet_row,
    }


def blocks(case: Case, scenarios: Scenarios, block_floats: int | None = None) -> list[slice]:
    """The scenario blocks of a sweep: each builds at most ``block_floats`` coefficients."""
    k, o, j, n = len(case.modes), len(case.observed_areas), len(case.jobs), case.harmonics
    step = max(1, (block_floats or BLOCK_FLOATS) // max(1, k * o * j * n))
    return [slice(lo, min(len(scenarios), lo + step)) for lo in range(0, len(scenarios), step)]


def sweep_screen(
    case: str | Case,
    scenarios: Scenarios,
    client=None,
    block_floats: int | None = None,
    progress=None,
) -> SweepResult:
    """Screen every job and the fleet of ``case`` in every scenario.

    Parameters
    ----------
    case : str or Case
        The case.
    scenarios : Scenarios
        Its operating points.
    client : dask.distributed.Client, optional
        Run the blocks of scenarios as tasks on this cluster (each retried twice if its worker
        is lost); the result is identical to the serial run. Without it, in this process.
    block_floats : int, optional
        Coefficients a block builds at most (default :data:`BLOCK_FLOATS`).
    progress : callable, optional
        Called with (blocks done, blocks) as blocks finish.

    Raises
    ------
    ValueError
        When the scenarios were made for another case's modes or areas.
    """
    case = load_case(case)
    study = Study.from_case(case)
    scenarios.check_case(case)
    _, o, j, _ = study.shape
    fl = study.fleet
    row_lim = study_margins(case, study).planning_limit_hz.ravel()  # (K * O,)
    s_all = len(scenarios)
    parts = blocks(case, scenarios, block_floats)
    done: dict[int, dict[str, NDArray]] = {}
    failed: list = []
    if client is None:
        for b, rows in enumerate(parts):
            done[b] = _screen_block(case, scenarios, rows)
            if progress is not None:
                progress(b + 1, len(parts))
    else:
        from dask.distributed import as_completed

        # keys of their own (hash=False): the same data scattered by the previous step under
        # its content hash could be released by that step as these tasks start (lost dependency)
        case_f, scen_f = client.scatter([case, scenarios], broadcast=True, hash=False)
        futures = client.map(
            _screen_block, [case_f] * len(parts), [scen_f] * len(parts), parts, retries=2,
            pure=False,
        )  # fmt: skip
        index = {f.key: b for b, f in enumerate(futures)}
        for count, fut in enumerate(as_completed(futures), start=1):
            b = index[fut.key]
            if fut.status == "finished":
                done[b] = fut.result()
            else:  # lost after its retries: its scenarios stay unscreened, the rest is kept
                failed.extend(scenarios.hours[parts[b]].tolist())
                done[b] = _unscreened(parts[b], len(scenarios), j)
            if progress is not None:
                progress(count, len(parts))
    per_job = np.concatenate([done[b]["per_job"] for b in range(len(parts))])
    job_row = np.concatenate([done[b]["job_row"] for b in range(len(parts))])
    fleet = np.concatenate([done[b]["fleet"] for b in range(len(parts))])
    fleet_row = np.concatenate([done[b]["fleet_row"] for b in range(len(parts))])
    modes = np.array(study.grid.mode_names, dtype=object)
    areas = np.array([study.grid.area_names[a] for a in study.observed], dtype=object)
    hours = scenarios.hours
    lim = row_lim[job_row]  # (S, J): the planning limit of each job's worst row
    fleet_lim = row_lim[fleet_row]
    km, om = np.divmod(job_row, o)
    jobs = pd.DataFrame(
        {
            "hour": np.repeat(hours, j),
            "job": np.tile(np.array(fl.names, dtype=object), s_all),
            "deviation_mhz": per_job.ravel() * 1e3,
            "mode": modes[km.ravel()],
            "area": areas[om.ravel()],
            "margin_mhz": (lim - per_job).ravel() * 1e3,
            "verdict": _verdicts(per_job.ravel(), lim.ravel()),
        }
    )
    fk, fo = np.divmod(fleet_row, o)
    fleet_df = pd.DataFrame(
        {
            "hour": hours,
            "deviation_mhz": fleet * 1e3,
            "mode": modes[fk],
            "area": areas[fo],
            "margin_mhz": (fleet_lim - fleet) * 1e3,
            "verdict": _verdicts(fleet, fleet_lim),
        }
    )
    if failed:  # a lost block's rows name no mode or area
        jobs.loc[jobs["deviation_mhz"].isna(), ["mode", "area"]] = None
        fleet_df.loc[fleet_df["deviation_mhz"].isna(), ["mode", "area"]] = None
    screened = ~np.isnan(fleet)
    worst = np.where(np.isnan(per_job), -np.inf, per_job - lim).argmax(axis=0)  # (J,)
    wk, wo = np.divmod(job_row[worst, np.arange(j)], o)
    none = np.isnan(per_job).all(axis=0)  # a job with no screened scenario has no worst hour
    summary = pd.DataFrame(
        {
            "job": list(fl.names),
            "hours_in_violation": (per_job > lim).sum(axis=0),
            "hours": int(screened.sum()),
            "worst_hour": np.where(none, np.nan, hours[worst].astype(float)),
            "worst_deviation_mhz": per_job[worst, np.arange(j)] * 1e3,
            "worst_mode": np.where(none, None, modes[wk]),
            "worst_area": np.where(none, None, areas[wo]),
        }
    )
    return SweepResult(
        jobs=jobs, fleet=fleet_df, summary=summary, source=scenarios.source, failed=sorted(failed)
    )


def _verdicts(deviation_hz: NDArray, limit_hz: NDArray | float) -> NDArray:
    """``safe``, ``unsafe``, or ``not screened`` where the deviation is NaN (a lost block)."""
    out = np.where(deviation_hz <= limit_hz, "safe", "unsafe").astype(object)
    out[np.isnan(deviation_hz)] = "not screened"
    return out


def _least_limit_hz(case: Case) -> float:
    """The least planning limit of any row of the case's study (:mod:`advisor.margin`) [Hz]."""
    return float(study_margins(case, Study.from_case(case)).planning_limit_hz.min())


def _unscreened(rows: slice, total: int, jobs: int) -> dict[str, NDArray]:
    """The results of a lost block: NaN deviations (row 0, which names no finding)."""
    b = len(range(*rows.indices(total)))
    return {
        "per_job": np.full((b, jobs), np.nan),
        "job_row": np.zeros((b, jobs), dtype=int),
        "fleet": np.full(b, np.nan),
        "fleet_row": np.zeros(b, dtype=int),
    }


def _window_block(case: Case, scenarios: Scenarios, rows: slice, job: int, periods_s: NDArray):
    """Whether job ``job`` alone, at its requested size, is within the limit at each period in
    each scenario of ``rows``: bool (B, P). The worst row is held to the least planning limit
    of any row (:mod:`advisor.margin`): exact without a margin or with one margin on every row,
    conservative otherwise."""
    dev = _per_gpu_block(case, scenarios, rows, job, periods_s) * case.jobs[job].gpus
    return dev <= _least_limit_hz(case)


def _per_gpu_block(case: Case, scenarios: Scenarios, rows: slice, job: int, periods_s: NDArray):
    """Job ``job``'s deviation per GPU under the rule at each period, the worst mode and observed
    area, in each scenario of ``rows``: (B, P) [Hz per GPU].

    The gain is linear in :math:`|b_a b_o|`, so the rule is reduced over the harmonics once per
    mode with unit participations and then weighted per observed area (as
    :func:`advisor.coefficients.line_coefficients_hz` does): exact, and O times less work.
    """
    study = Study.from_case(case)
    fl = study.fleet
    n = study.harmonics.astype(float)
    masks = group_masks(scenarios.area_names, [m.between for m in case.modes])
    b, e_eq = participations_from_groups(scenarios.kinetic_energy_j[rows], masks)  # (B,K,A),(B,K)
    f = n[None, :] / np.asarray(periods_s, float)[:, None]  # (P, N)
    amp = harmonic_amplitude_w(n, fl.duty[job], fl.swing_w[job])  # (N,)
    smoothed = fleet_amplitudes_w(fl, n, np.asarray(periods_s, float), fl.duty[job], jobs=job)
    amp = amp if smoothed is None else smoothed  # (P, N) for a smoothed job
    unit = frequency_gain_hz_per_w(
        f[None, None],
        scenarios.frequency_hz[rows][:, :, None, None],
        scenarios.damping_ratio[rows][:, :, None, None],
        e_eq[:, :, None, None],
        1.0,
        1.0,
        study.grid.nominal_frequency_hz,
    )  # (B, K, P, N)
    per_mode = rule_deviation_per_gpu_hz(unit * amp, study.rule)  # (B, K, P)
    weight = np.abs(b[:, :, fl.area_index[job]][:, :, None] * b[:, :, study.observed])  # (B,K,O)
    return (weight[..., None] * per_mode[:, :, None, :]).max(axis=(1, 2))


#: Window edges between two grid periods are bisected to this relative width [-].
EDGE_RTOL = 1e-9


def _refined_runs(case: Case, scenarios: Scenarios, parts: list[slice], job: int,
                  periods_s: NDArray, ok: NDArray, tests) -> list[list[list[float]]]:  # fmt: skip
    """Per test, the runs of grid periods where it holds, as intervals [first, last] [s], each
    inner edge bisected between its last safe and first unsafe grid period to
    :data:`EDGE_RTOL` (the safe side kept, so a window never takes in an unsafe period found).

    ``ok`` is the (S, P) safe mask on the grid; each test maps an (S, E) mask to (E,) bools
    (safe in every scenario; in a share of them).
    """
    out, safe_t, bad_t, which, where = [], [], [], [], []
    for q, test in enumerate(tests):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], test(ok).astype(int), [0]])))
        runs = []
        for r, (a, b) in enumerate(zip(edges[0::2], edges[1::2], strict=True)):
            runs.append([float(periods_s[a]), float(periods_s[b - 1])])
            for side, inside, outside in ((0, a, a - 1), (1, b - 1, b)):
                if 0 <= outside < periods_s.size:
                    safe_t.append(periods_s[inside])
                    bad_t.append(periods_s[outside])
                    which.append(q)
                    where.append((r, side))
        out.append(runs)
    good, bad, which = np.array(safe_t, float), np.array(bad_t, float), np.array(which, int)
    while good.size and np.max(np.abs(np.log(good / bad))) > EDGE_RTOL:
        mid = np.sqrt(good * bad)
        trial = np.concatenate([_window_block(case, scenarios, r, job, mid) for r in parts])
        safe = np.empty(mid.size, bool)
        for q, test in enumerate(tests):
            sel = which == q
            if sel.any():
                safe[sel] = test(trial[:, sel])
        good, bad = np.where(safe, mid, good), np.where(safe, bad, mid)
    for e, (r, side) in enumerate(where):
        out[which[e]][r][side] = float(good[e])
    return out


def sweep_windows(
    case: str | Case,
    scenarios: Scenarios,
    fraction: float = 0.95,
    points: int = 400,
    client=None,
    block_floats: int | None = None,
) -> pd.DataFrame:
    """Safe windows of T_iter per job over the scenarios: in every one, and in ``fraction``.

    Each job alone at its requested size and duty, on ``points`` periods log-spaced over the
    case's scan range (``scan_periods_s``, widened to hold the request as the screen does): a
    period is safe in a scenario when every mode and observed area is within the limit under the
    case's rule. The windows are the runs of safe grid periods; each edge inside the scan range
    is then bisected between its last safe and first unsafe grid period, over every scenario, to
    :data:`EDGE_RTOL` (the safe side kept). A window's ends at the scan range's ends stay there.
    A band of danger narrower than the grid's step (:math:`(T_{hi}/T_{lo})^{1/(P-1)} - 1`, 0.58 %
    for 400 points over 1-10 s) between two safe grid periods is not seen.

    Returns
    -------
    pandas.DataFrame
        One row per job: ``windows_all`` (intervals safe in every scenario), ``windows_share``
        (safe in at least ``fraction`` of them), ``fraction``, ``grid_step`` (relative),
        ``complete`` (False, and no windows, when a task of the job was lost on ``client``
        after its retries).
    """
    case = load_case(case)
    scenarios.check_case(case)
    study = Study.from_case(case)
    fl = study.fleet
    if not (0.0 < fraction <= 1.0):
        msg = f"fraction must lie in (0, 1], got {fraction}"
        raise ValueError(msg)
    lo, hi = scan_range_s(study)
    periods = np.geomspace(lo, hi, points)
    grid_step = float((hi / lo) ** (1 / (points - 1)) - 1)
    k, _, _, n = study.shape
    step = max(1, (block_floats or BLOCK_FLOATS) // max(1, k * points * n))
    parts = [slice(a, min(len(scenarios), a + step)) for a in range(0, len(scenarios), step)]
    rows = []
    if client is not None:
        case_f, scen_f = client.scatter([case, scenarios], broadcast=True, hash=False)
    for j, name in enumerate(fl.names):
        if client is None:
            masks = [_window_block(case, scenarios, r, j, periods) for r in parts]
        else:
            futures = client.map(
                _window_block, [case_f] * len(parts), [scen_f] * len(parts), parts,
                [j] * len(parts), [periods] * len(parts), retries=2, pure=False,
            )  # fmt: skip
            masks = [f.result() if f.status == "finished" else None for f in _settled(futures)]
        # a lost block leaves no windows: windows over fewer hours would be too wide
        complete = all(m is not None for m in masks)
        every = share = None
        if complete:
            every, share = _refined_runs(
                case, scenarios, parts, j, periods, np.concatenate(masks),
                (lambda m: m.all(axis=0), lambda m: m.mean(axis=0) >= fraction),
            )  # fmt: skip
        rows.append(
            {
                "job": name,
                "windows_all": every,
                "windows_share": share,
                "fraction": fraction,
                "grid_step": grid_step,
                "complete": complete,
            }
        )
    return pd.DataFrame(rows)


def _settled(futures: list) -> list:
    """The futures once each has finished or failed for good (after its retries)."""
    from dask.distributed import wait

    wait(futures)
    return futures


def n_star_map(
    case: str | Case, scenarios: Scenarios, job: int, points: int = 200, max_hours: int = 2000
) -> tuple[NDArray, NDArray, NDArray]:
    """N* of a job over scenarios and periods (the heatmap of a sweep): the largest safe size
    at each (hour, period), under the case's rule, the worst mode and observed area.

    Returns
    -------
    hours : numpy.ndarray
        The scenarios' labels, at most ``max_hours`` of them evenly strided, shape (H,).
    periods_s : numpy.ndarray
        Log-spaced over the case's scan range, shape (P,) [s].
    n_star : numpy.ndarray
        Shape (H, P) [GPUs]; inf where the job reaches no mode.
    """
    from .criterion import n_star_gpus

    case = load_case(case)
    scenarios.check_case(case)
    study = Study.from_case(case)
    periods = np.geomspace(*scan_range_s(study), points)
    pick = np.unique(np.linspace(0, len(scenarios) - 1, min(max_hours, len(scenarios))).astype(int))
    sub = Scenarios(
        scenarios.hours[pick],
        scenarios.frequency_hz[pick],
        scenarios.damping_ratio[pick],
        scenarios.kinetic_energy_j[pick],
        scenarios.mode_names,
        scenarios.area_names,
        scenarios.source,
    )
    per_gpu = _per_gpu_block(case, sub, slice(None), job, periods)
    # the worst row against the least planning limit: conservative where margins differ by row
    return sub.hours, periods, n_star_gpus(_least_limit_hz(case), per_gpu)


#: A request this close below the limit [relative] goes to the optimiser rather than being
#: taken as fitting, so that rounding never decides a plan.
FITS_RTOL = 1e-9

HOUR_COLUMNS = [
    "hour",
    "status",
    "objective",
    "upper_bound",
    "gap",
    "requested_objective",
    "value_share",
    "solved",
    "seconds",
    "note",
]
PLAN_JOB_COLUMNS = [
    "hour",
    "job",
    "site",
    "n_gpu",
    "iteration_period_s",
    "duty",
    "throughput",
    "changed",
]


@dataclass(frozen=True)
class SweepPlans:
    r"""The optimiser's plan in every scenario.

    Attributes
    ----------
    hours : pandas.DataFrame
        One row per scenario: ``hour, status`` (of :func:`advisor.optimize`: ``optimal``,
        ``feasible``, ``infeasible``, ``failed``), ``objective`` (the plan value
        :math:`\sum_j p_j N_j \min(1, \theta_j)`, priority-weighted GPUs), ``upper_bound``,
        ``gap``, ``requested_objective``, ``value_share`` (objective / requested), ``solved``
        (False: the request fits, so it is the proven optimum and no solver ran), ``seconds``
        (the optimiser's wall time), ``note``.
    jobs : pandas.DataFrame
        One row per scenario with a plan and job: ``hour, job, n_gpu, iteration_period_s,
        duty, throughput, changed``.
    summary : pandas.DataFrame
        One row per job: ``hours_changed`` (schedule or size moved), ``hours_resized`` (fewer
        GPUs than requested), ``least_gpus`` and ``least_gpus_hour``, ``hours_planned``.
    failed : list
        Labels of the scenarios whose task was lost after its retries (their status is
        ``failed``; every other row is complete).
    source : str
        The scenarios' source.
    """

    hours: pd.DataFrame
    jobs: pd.DataFrame
    summary: pd.DataFrame
    failed: list
    source: str


def _fits_block(case: Case, scenarios: Scenarios, rows: slice) -> NDArray:
    """Whether the request fits the optimiser's rows and the screen's fleet check, with
    :data:`FITS_RTOL` to spare, in each scenario of ``rows``: bool (B,)."""
    study = Study.from_case(case)
    fl = study.fleet
    c = scenario_coefficients_hz(study, scenarios, case, rows)  # (B, K, O, J, N)
    rows_hz = (rule_deviation_per_gpu_hz(c, study.rule) * fl.n_gpu).sum(axis=-1)  # (B, K, O)
    f_lines = study.harmonics[None, :] / fl.iteration_period_s[:, None]
    coincidence = scenarios.damping_ratio[rows] * scenarios.frequency_hz[rows]
    fleet = fleet_deviation_many_hz(f_lines, c, fl.n_gpu, study.rule, coincidence)
    room = study_margins(case, study).planning_limit_hz * (1 - FITS_RTOL)  # (K, O)
    return np.all(rows_hz <= room, axis=(1, 2)) & np.all(fleet <= room, axis=(1, 2))


def request_fits(case: str | Case, scenarios: Scenarios) -> NDArray:
    r"""Scenarios in which the requested fleet fits every row of the optimiser, shape (S,).

    The request is worth :math:`\sum_j p_j N_j`, a bound on every plan, so there it is the
    proven optimum (what :func:`advisor.optimize` returns without a solve).
    """
    case = load_case(case)
    scenarios.check_case(case)
    return np.concatenate([_fits_block(case, scenarios, r) for r in blocks(case, scenarios)])


def _plan_hour(case: Case, scenarios: Scenarios, s: int, time_limit_s: float | None):
    """The optimiser at scenario ``s`` (one task): its hour row and its plan rows."""
    from .optimizer.plan import REQUEST_FITS_NOTE, optimize

    res = optimize(scenarios.case_at(case, s), time_limit_s=time_limit_s, remedies=False,
                   two_area=True)  # fmt: skip
    return _hour_rows(scenarios.hours[s], res, solved=REQUEST_FITS_NOTE not in res.notes)


def _hour_rows(hour, res, solved: bool):
    share = None if res.objective is None else res.objective / res.requested_objective
    row = {
        "hour": hour,
        "status": res.status,
        "objective": res.objective,
        "upper_bound": res.upper_bound,
        "gap": res.gap,
        "requested_objective": res.requested_objective,
        "value_share": share,
        "solved": solved,
        "seconds": res.solve_seconds,
        "note": "; ".join(res.notes),
    }
    plan = res.plan.assign(hour=hour)[PLAN_JOB_COLUMNS] if res.objective is not None else None
    return row, plan


def _request_rows(case: Case, hour) -> dict:
    """The hour row of a scenario where the request fits: the request, optimal."""
    from .optimizer.plan import REQUEST_FITS_NOTE

    value = float(sum(j.priority * j.gpus for j in case.jobs))
    return {
        "hour": hour,
        "status": "optimal",
        "objective": value,
        "upper_bound": value,
        "gap": 0.0,
        "requested_objective": value,
        "value_share": 1.0,
        "solved": False,
        "seconds": 0.0,
        "note": "; ".join(
            [REQUEST_FITS_NOTE]
            + (["planned on the case's two-area modes"] if case.grid is not None else [])
        ),
    }


def _request_plans(case: Case, hours: NDArray) -> pd.DataFrame:
    """The plan rows of all the scenarios ``hours`` where the request fits, in one table: per
    hour, every job at its request (``PLAN_JOB_COLUMNS``, hour by hour, jobs in case order).

    One table for all of them rather than one per hour: a sweep where most hours fit spent most
    of its time building those small tables, in this process, while a cluster's workers waited.
    """
    jobs = case.jobs
    count = len(hours)
    return pd.DataFrame(
        {
            "hour": np.repeat(np.asarray(hours), len(jobs)),
            "job": np.tile(np.array([j.name for j in jobs], dtype=object), count),
            "site": np.tile(np.array([j.site for j in jobs], dtype=object), count),
            "n_gpu": np.tile(np.array([j.gpus for j in jobs]), count),
            "iteration_period_s": np.tile(
                np.array([j.requested_period_s for j in jobs], dtype=float), count
            ),
            "duty": np.tile(np.array([j.requested_duty for j in jobs], dtype=float), count),
            "throughput": 1.0,
            "changed": False,
        }
    )[PLAN_JOB_COLUMNS]


def _in_scenario_order(parts: list[tuple[NDArray, pd.DataFrame]]) -> pd.DataFrame:
    """Plan tables, each with the scenario index of each of its rows, as one table in scenario
    order (a scenario's rows kept in their order)."""
    parts = [(s, df) for s, df in parts if len(df)]
    if not parts:
        return pd.DataFrame(columns=PLAN_JOB_COLUMNS)
    table = pd.concat([df for _, df in parts], ignore_index=True)
    order = np.argsort(np.concatenate([s for s, _ in parts]), kind="stable")
    return table.iloc[order].reset_index(drop=True)


def sweep_optimize(
    case: str | Case,
    scenarios: Scenarios,
    client=None,
    time_limit_s: float | None = None,
    progress=None,
    fits: NDArray | None = None,
) -> SweepPlans:
    """The optimiser's plan in every scenario: where the cluster pays, hour by hour.

    In the scenarios where the request fits (:func:`request_fits`, found for all of them at
    once) it is the plan, proven optimal, with no solve; every other scenario is one call of
    :func:`advisor.optimize` on :meth:`Scenarios.case_at` (its two-area modes; no remedies),
    run in this process or as tasks on ``client``.

    Parameters
    ----------
    case : str or Case
        The case (jobs may carry schedules, ``min_gpus`` and priorities).
    scenarios : Scenarios
        Its operating points.
    client : dask.distributed.Client, optional
        Run the solves as tasks on this cluster, one per scenario, each retried twice if it
        fails and rerun if its worker is lost; a task that still fails leaves its scenario
        ``failed`` (listed in ``failed``) and every other row complete. Identical to the
        serial run otherwise.
    time_limit_s : float, optional
        Each solve's time limit [s] (:func:`advisor.optimize`).
    progress : callable, optional
        Called with (solves done, solves) as they finish.
    fits : numpy.ndarray of bool, optional
        :func:`request_fits` of these scenarios, when the caller has it already.

    Raises
    ------
    ValueError
        When the scenarios were made for another case's modes or areas.
    """
    case = load_case(case)
    if fits is None:
        fits = request_fits(case, scenarios)
    todo = [int(s) for s in np.flatnonzero(~fits)]
    fitting = np.flatnonzero(fits)
    futures = []
    if client is not None and todo:  # the solves first: the workers start on them at once
        case_f, scen_f = client.scatter([case, scenarios], broadcast=True, hash=False)
        futures = client.map(
            _plan_hour, [case_f] * len(todo), [scen_f] * len(todo), todo,
            [time_limit_s] * len(todo), retries=2, pure=False,
        )  # fmt: skip
    # meanwhile the hours where the request fits, all at once
    rows: dict[int, dict] = {int(s): _request_rows(case, scenarios.hours[s]) for s in fitting}
    parts = [(np.repeat(fitting, len(case.jobs)), _request_plans(case, scenarios.hours[fitting]))]
    failed = []

    def settle(s: int, row: dict, plan: pd.DataFrame | None) -> None:
        rows[s] = row
        if plan is not None:
            parts.append((np.full(len(plan), s), plan))

    if client is None:
        for count, s in enumerate(todo, start=1):
            settle(s, *_plan_hour(case, scenarios, s, time_limit_s))
            if progress is not None:
                progress(count, len(todo))
    elif todo:
        from dask.distributed import as_completed

        index = {f.key: s for s, f in zip(todo, futures, strict=True)}
        for count, fut in enumerate(as_completed(futures), start=1):
            s = index[fut.key]
            if fut.status == "finished":
                settle(s, *fut.result())
            else:
                settle(s, *_lost_rows(scenarios.hours[s], fut))
                failed.append(scenarios.hours[s])
            if progress is not None:
                progress(count, len(todo))
    hours = pd.DataFrame([rows[s] for s in range(len(scenarios))], columns=HOUR_COLUMNS)
    jobs = _in_scenario_order(parts)
    return SweepPlans(
        hours=hours,
        jobs=jobs,
        summary=_plan_summary(case, jobs),
        failed=sorted(failed),
        source=scenarios.source,
    )


def _lost_rows(hour, fut):
    try:
        why = repr(fut.exception())
    except Exception as err:  # a cancelled future has no exception to give
        why = f"{fut.status} ({err!r})"
    row = dict.fromkeys(HOUR_COLUMNS)
    row.update(hour=hour, status="failed", solved=True, note=f"task lost: {why}")
    return row, None


def _plan_summary(case: Case, jobs: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for spec in case.jobs:
        mine = jobs[jobs["job"] == spec.name]
        least = mine.loc[mine["n_gpu"].idxmin()] if len(mine) else None
        rows.append(
            {
                "job": spec.name,
                "hours_planned": len(mine),
                "hours_changed": int(mine["changed"].sum()),
                "hours_resized": int((mine["n_gpu"] < spec.gpus).sum()),
                "least_gpus": None if least is None else int(least["n_gpu"]),
                "least_gpus_hour": None if least is None else least["hour"],
            }
        )
    return pd.DataFrame(rows)
