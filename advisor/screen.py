"""The screen: every job against every mode at every observed area, and the fleet together.

``advisor.screen(case)`` and ``advisor screen CASE`` are the same thing on a case's areas and
modes; :func:`screen_case` is the command's choice for any case (a network model's own response
where the case has one). The job table has one row per job × mode × observed area, the fleet
table one row per mode × observed area; both are pandas DataFrames, and
:meth:`ScreenResult.to_dict` gives the JSON form (``inf`` and ``nan`` as ``null``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .case import Case, load_case
from .coefficients import Study
from .criterion import (
    fleet_deviation_hz,
    job_danger_bands,
    n_star_gpus,
    rule_deviation_per_gpu_hz,
    study_scan_grid_s,
)
from .forcing import harmonic_amplitude_w
from .grid import crossing_time_s, tie_line_swing_w
from .jsonable import jsonable
from .margin import study_margins
from .smoothing import fleet_amplitudes_w

__all__ = [
    "CAPACITY_NOTE",
    "FLEET_COLUMNS",
    "JOB_COLUMNS",
    "ScreenResult",
    "capacity_table",
    "screen",
    "screen_case",
]

#: Columns of :attr:`ScreenResult.jobs`, in order.
JOB_COLUMNS = [
    "job",
    "mode",
    "area",
    "n_gpu",
    "iteration_period_s",
    "duty",
    "n_star",
    "n_star_harmonic",
    "n_star_min",
    "deviation_mhz",
    "limit_mhz",
    "margin_kept_mhz",
    "margin_mhz",
    "verdict",
    "danger_bands",
    "crossing_time_s",
    "tie_line_mw",
]
#: Columns of :attr:`ScreenResult.fleet`, in order.
FLEET_COLUMNS = [
    "mode",
    "area",
    "deviation_mhz",
    "limit_mhz",
    "margin_kept_mhz",
    "margin_mhz",
    "verdict",
]

#: What the capacity table is, in the output: a site's own limit, outside the modal verdict.
CAPACITY_NOTE = (
    "capacity is a site's own limit (its GPUs, its grid connection), not a stability limit: "
    "a request that breaks it is reported here and does not change the modal verdict; "
    "advisor optimize plans within it"
)


def capacity_table(case: Case) -> list[dict[str, Any]] | None:
    """Each site's use of its capacities as requested, or None when no site has a capacity.

    The rows of :func:`advisor.optimizer.placement.capacity_use` (``gpus`` [GPUs], ``peak_mw``:
    the jobs' grid-side peak power, every GPU at TDP through the site's efficiency, plus
    ``base_load_mw`` [MW]; ``gpu_share``, ``mw_share`` of the capacities; ``within``).
    """
    if not any(
        s.capacity_gpus is not None or s.capacity_mw is not None for s in case.sites.values()
    ):
        return None
    from .optimizer.placement import capacity_use

    return capacity_use(case)


def use_text(used: float, capacity: float | None, share: float | None, unit: str) -> str:
    """A site's use as text: ``used`` of ``capacity`` (share %), or ``used`` alone where the
    site has no such capacity; ``unit`` ``"GPUs"`` (whole) or ``"MW"`` (0.1 MW)."""
    text = f"{used:,.0f}" if unit == "GPUs" else f"{used:,.1f}"
    if capacity is None or share is None:
        return f"{text} (no capacity)"
    cap = f"{capacity:,.0f}" if unit == "GPUs" else f"{capacity:,.1f}"
    return f"{text} of {cap} ({100 * share:.0f} %)"


@dataclass(frozen=True)
class ScreenResult:
    """What the screen found.

    Attributes
    ----------
    case : Case
        The case screened.
    jobs : pandas.DataFrame
        One row per job × mode × observed area (:data:`JOB_COLUMNS`). ``n_star`` is eq. (8) at
        the fundamental, ``n_star_min`` eq. (9) at the job's duty, ``n_star_harmonic`` the
        largest size passing under the case's rule [GPUs, real; ``inf`` where the job does not
        reach the mode]; ``deviation_mhz`` is the job alone at its requested size under the
        rule; ``danger_bands`` the periods [s] where that size fails; ``crossing_time_s`` eq. (7)
        with that deviation as the steady amplitude (``inf`` if within the limit);
        ``tie_line_mw`` the fundamental's tie-line swing. On an uncertain mode (intervals)
        every figure holds over its box: deviations and tie-line swings at each line's worst
        mode, ``n_star_min`` at the box's least floor (f_lo, ζ_lo), ``crossing_time_s`` a lower
        bound (the worst amplitude with the box's shortest time constant).
    fleet : pandas.DataFrame
        One row per mode × observed area (:data:`FLEET_COLUMNS`): every job together at its
        requested schedule, under the rule.
    scan_periods_s : tuple of float
        The periods the danger bands were sought over [s]: the case's ``scan_periods_s``,
        widened to hold every requested period.
    network : dict or None
        On a network grid: the model, the operating point it was linearised about and the
        outputs' machines (:func:`advisor.network.lines.network_provenance`).
    capacity : list of dict or None
        When a site has a capacity (schema v2): each site's use of it as requested
        (:func:`capacity_table`). Reported, not part of :attr:`safe` (:data:`CAPACITY_NOTE`).
    notes : tuple of str
        What the screen changed of what was asked (a planning margin raised to the validated
        model error, :mod:`advisor.margin`).

    Every row carries ``limit_mhz`` (the case's limit), ``margin_kept_mhz`` (the planning margin
    kept below it, :mod:`advisor.margin`) and ``margin_mhz``: the margin left, limit less the
    margin kept less the deviation; the verdict is ``safe`` when it is not negative.
    """

    case: Case
    jobs: pd.DataFrame
    fleet: pd.DataFrame
    scan_periods_s: tuple[float, float]
    network: dict[str, Any] | None = None
    capacity: list[dict[str, Any]] | None = None
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: ``jobs`` and ``fleet`` as lists of rows, non-finite numbers as None;
        on a network grid, ``network``: the model and the operating point screened on; when a
        site has a capacity, ``capacity``: ``within`` (every site within), ``note`` and
        ``sites`` (:func:`capacity_table`)."""
        extra = {} if self.network is None else {"network": jsonable(self.network)}
        if self.notes:  # what the screen changed of what was asked (a margin raised)
            extra["notes"] = list(self.notes)
        if self.capacity is not None:
            extra["capacity"] = {
                "within": self.capacity_within,
                "note": CAPACITY_NOTE,
                "sites": jsonable(self.capacity),
            }
        return {
            "case": self.case.name,
            "source": self.case.source,
            "rule": self.case.rule,
            "max_deviation_mhz": self.case.max_deviation_mhz,
            "harmonics": self.case.harmonics,
            "scan_periods_s": list(self.scan_periods_s),
            "jobs": [_clean(r) for r in self.jobs.to_dict(orient="records")],
            "fleet": [_clean(r) for r in self.fleet.to_dict(orient="records")],
            **extra,
        }

    def to_json(self, indent: int | None = 2) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @property
    def safe(self) -> bool:
        """True when every job row and every fleet row is within the limit (the modal verdict;
        capacities are not in it, :attr:`capacity_within`)."""
        return bool(
            (self.jobs["verdict"] == "safe").all() and (self.fleet["verdict"] == "safe").all()
        )

    @property
    def capacity_within(self) -> bool:
        """True when every site is within its capacities as requested (or none has one)."""
        return all(r["within"] for r in self.capacity or ())


def _clean(row: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in row.items():
        if isinstance(value, (float, np.floating)):
            value = float(value)
            out[key] = value if math.isfinite(value) else None
        elif isinstance(value, np.integer):
            out[key] = int(value)
        else:
            out[key] = value
    return out


def _verdict(deviation_hz: np.ndarray, limit_hz: np.ndarray | float) -> np.ndarray:
    return np.where(deviation_hz <= limit_hz, "safe", "unsafe")


def screen(case: str | Path | Case) -> ScreenResult:
    """Screen a case: each job alone and the fleet together, on every mode and observed area.

    Parameters
    ----------
    case : str, pathlib.Path or Case
        A case file, a packaged case name (``"ieee39"``) or a loaded case.

    Returns
    -------
    ScreenResult
        With the ``jobs`` and ``fleet`` tables.

    Raises
    ------
    CaseError
        If the case cannot be loaded.

    Examples
    --------
    >>> res = screen("ieee39")
    >>> res.jobs.loc[0, ["mode", "verdict"]].tolist()
    ['inter-area-z0.03', 'unsafe']
    """
    case = load_case(case)
    study = Study.from_case(case)
    grid, fl = study.grid, study.fleet
    k, o, j, _ = study.shape
    margins = study_margins(case, study)
    row_lim = margins.planning_limit_hz  # (K, O): the limit less the planning margin
    lim = row_lim[:, :, None]

    f_hz, c = study.coefficients()  # (K, O, J, N)
    per_gpu = rule_deviation_per_gpu_hz(c, study.rule)  # (K, O, J)
    deviation = per_gpu * fl.n_gpu
    n_star_fund = n_star_gpus(lim, c[..., 0])
    # resonant floor: the fundamental on the mode, f = f_k
    # (of an uncertain mode: its worst over the box, the peak of the worst gain at f_lo)
    fk = grid.peak_frequency_hz
    _, c_res = study.coefficients(iteration_period_s=1.0 / fk[:, None, None], harmonics=[1])
    n_star_floor = n_star_gpus(lim, c_res[..., 0])
    bands = job_danger_bands(study, limit_hz=row_lim)

    fast_fk, fast_zeta = grid.fastest_decay()  # an uncertain mode's earliest crossing
    crossing = crossing_time_s(deviation, lim, fast_fk[:, None, None], fast_zeta[:, None, None])
    smoothed = fleet_amplitudes_w(fl, [1], fl.iteration_period_s, fl.duty)  # a smoothed job's
    per_gpu_w = harmonic_amplitude_w(1, fl.duty, fl.swing_w) if smoothed is None else smoothed[:, 0]
    fundamental_w = per_gpu_w * fl.n_gpu
    b_site = grid.participation[:, fl.area_index]  # (K, J)
    f_fund = 1.0 / fl.iteration_period_s
    tie_fk, tie_zeta = grid.mode_at(f_fund, np.arange(k)[:, None], tie_line=True)
    tie_w = tie_line_swing_w(f_fund, tie_fk, tie_zeta, b_site, fundamental_w)
    tie_w = np.broadcast_to(tie_w[:, None, :], (k, o, j))

    kk, oo, jj = np.meshgrid(np.arange(k), np.arange(o), np.arange(j), indexing="ij")
    jobs = pd.DataFrame(
        {
            "job": np.array(fl.names, dtype=object)[jj.ravel()],
            "mode": np.array(grid.mode_names, dtype=object)[kk.ravel()],
            "area": np.array(grid.area_names, dtype=object)[study.observed[oo.ravel()]],
            "n_gpu": fl.n_gpu[jj.ravel()].astype(int),
            "iteration_period_s": fl.iteration_period_s[jj.ravel()],
            "duty": fl.duty[jj.ravel()],
            "n_star": n_star_fund.ravel(),
            "n_star_harmonic": n_star_gpus(lim, per_gpu).ravel(),
            "n_star_min": n_star_floor.ravel(),
            "deviation_mhz": deviation.ravel() * 1e3,
            "limit_mhz": np.full(deviation.size, margins.limit_hz * 1e3),
            "margin_kept_mhz": np.broadcast_to(margins.kept_hz[:, :, None], deviation.shape).ravel()
            * 1e3,
            "margin_mhz": (np.broadcast_to(lim, deviation.shape) - deviation).ravel() * 1e3,
            "verdict": _verdict(deviation, lim).ravel(),
            "danger_bands": bands,
            "crossing_time_s": crossing.ravel(),
            "tie_line_mw": tie_w.ravel() / 1e6,
        }
    )
    order = np.lexsort((oo.ravel(), kk.ravel(), jj.ravel()))  # job, then mode, then area
    jobs = jobs.iloc[order].reset_index(drop=True)[JOB_COLUMNS]

    # lines inside one resonance peak (closer than ζ_k f_k) coincide under the line rule
    fleet_dev = fleet_deviation_hz(
        f_hz, c, fl.n_gpu, study.rule, coincidence_hz=grid.coincidence_hz(0.0)
    )  # (K, O)
    km, om = np.meshgrid(np.arange(k), np.arange(o), indexing="ij")
    fleet = pd.DataFrame(
        {
            "mode": np.array(grid.mode_names, dtype=object)[km.ravel()],
            "area": np.array(grid.area_names, dtype=object)[study.observed[om.ravel()]],
            "deviation_mhz": fleet_dev.ravel() * 1e3,
            "limit_mhz": np.full(fleet_dev.size, margins.limit_hz * 1e3),
            "margin_kept_mhz": margins.kept_hz.ravel() * 1e3,
            "margin_mhz": (row_lim - fleet_dev).ravel() * 1e3,
            "verdict": _verdict(fleet_dev, row_lim).ravel(),
        }
    )[FLEET_COLUMNS]
    scan = study_scan_grid_s(study)
    return ScreenResult(
        case=case,
        jobs=jobs,
        fleet=fleet,
        scan_periods_s=(float(scan[0]), float(scan[-1])),
        capacity=capacity_table(case),
        notes=margins.notes,
    )


def screen_case(case: str | Path | Case, two_area: bool = False) -> ScreenResult:
    """The screen a case's grid asks for (``advisor screen``): on its network model's own
    frequency response where it has one (``grid: {model: network}``,
    :func:`advisor.network.screen.network_screen`, which needs the extra ``advisor[network]``),
    else, or with ``two_area``, on its areas and modes (:func:`screen`).

    Raises
    ------
    CaseError
        If the case cannot be loaded, or its network model cannot be screened.
    """
    loaded = load_case(case)
    if loaded.grid is not None and not two_area:
        from .network.screen import network_screen

        return network_screen(loaded)
    return screen(loaded)
