r"""The screen on the planner's network model: the network's response in place of eq. (5).

For a case with ``grid: {model: network, ...}`` every job's line n at :math:`f = n/T` deviates
each observed output o (a bus frequency, an area's centre-of-inertia frequency) by
:math:`N\,|H_{o,\mathrm{bus}}(j2\pi f)|\,a_n(d)` (:mod:`advisor.network.response`): every mode of
the network, its common-mode (governor, centre-of-inertia) response and the site's own coupling
are in :math:`H`. The rules, N*, danger bands and fleet aggregation are the screening core's
(:mod:`advisor.criterion`) with one "mode", ``network``, and the outputs as observed areas.
N*_min is the fundamental's N* at its worst period over the scan. The two-area quantities
without a network analogue (crossing time, tie-line swing) are NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..case import Case, load_case
from ..criterion import (
    danger_bands,
    fleet_deviation_hz,
    n_star_gpus,
    rule_deviation_per_gpu_hz,
    scan_grid_s,
)
from ..margin import study_margins
from ..screen import FLEET_COLUMNS, JOB_COLUMNS, ScreenResult, capacity_table
from ..smoothing import fleet_amplitudes_w
from .lines import MODE_NAME, network_study
from .model import NetworkModel

__all__ = ["network_screen"]


def network_screen(case: str | Path | Case, model: NetworkModel | None = None) -> ScreenResult:
    """Screen a case on its network model (``case.grid``); the same tables as :func:`screen`.

    ``model`` defaults to the case's network at its operating point, every site's mean draw
    added (:func:`advisor.network.lines.case_network`); the result's ``network`` records it.

    Raises
    ------
    CaseError
        When the case has no network grid, a site's bus is not in the model, or ANDES is missing.
    """
    case = load_case(case)
    study = network_study(case, model)  # raises on a missing grid or an unknown bus
    grid, fl = study.grid, study.fleet
    out_names = list(grid.area_names)
    n = study.harmonics.astype(float)
    margins = study_margins(case, study)
    lim = margins.planning_limit_hz[0]  # (O,): the limit less each output's planning margin
    o, jn = len(out_names), len(case.jobs)
    outputs = np.arange(o)[None, :]

    def lines(periods, duties, jobs) -> tuple[np.ndarray, np.ndarray]:
        """(f, c) per GPU for jobs at periods: shapes (M, N) and (M, O, N)."""
        jobs = np.atleast_1d(jobs)
        f, c = grid.line_coefficients_hz(
            n,
            0,
            fl.area_index[jobs][:, None],
            outputs,
            np.asarray(periods, float)[:, None],
            np.asarray(duties, float)[:, None],
            fl.swing_w[jobs][:, None],
            amplitude_w=fleet_amplitudes_w(
                fl,
                n,
                np.asarray(periods, float)[:, None],
                np.asarray(duties, float)[:, None],
                jobs=jobs[:, None],
            ),
        )
        return f[:, 0, :], c

    jobs = np.arange(jn)
    f_req, c_req = lines(fl.iteration_period_s, fl.duty, jobs)  # (J, N), (J, O, N)
    c4 = np.moveaxis(c_req, 0, 1)[None]  # (1, O, J, N)
    per_gpu = rule_deviation_per_gpu_hz(c4, study.rule)  # (1, O, J)
    deviation = per_gpu * fl.n_gpu
    fund = n_star_gpus(lim[:, None], c4[..., 0])

    # scan of periods: finer than the narrowest resonance of the network's modes in the band
    f_modes, zeta = grid.resonances()
    lo, hi = study.scan_periods_s
    lo = min(lo, float(fl.iteration_period_s.min()) / 1.25)
    hi = max(hi, float(fl.iteration_period_s.max()) * 1.25)
    periods = scan_grid_s(lo, hi, zeta if zeta.size else [0.05], n[None, :] / f_modes[:, None])

    # N*_min: the fundamental at its worst period over the scan, per job and output
    floor = np.empty((1, o, jn))
    bands: list[list[list[float]]] = []
    for j in range(jn):
        _, c_s = lines(periods, np.full(periods.size, fl.duty[j]), np.full(periods.size, j))
        floor[0, :, j] = n_star_gpus(lim, c_s[:, :, 0].max(axis=0))

        def excess_at(t, rows, j=j):
            t = np.asarray(t, float)
            _, c = lines(t, np.full(t.size, fl.duty[j]), np.full(t.size, j))
            dev = rule_deviation_per_gpu_hz(c, study.rule) * fl.n_gpu[j]  # (M, O)
            rows = np.asarray(rows, int)
            return dev[np.arange(t.size), rows] - lim[rows]

        excess = rule_deviation_per_gpu_hz(c_s, study.rule) * fl.n_gpu[j] - lim  # (P, O)
        bands.extend(danger_bands(periods, excess, excess_at, near_hz=0.02 * float(lim.max())))

    jj, oo = np.meshgrid(np.arange(jn), np.arange(o), indexing="ij")  # job, then output
    jj, oo = jj.ravel(), oo.ravel()
    table = pd.DataFrame(
        {
            "job": np.array(fl.names, dtype=object)[jj],
            "mode": MODE_NAME,
            "area": np.array(out_names, dtype=object)[oo],
            "n_gpu": fl.n_gpu[jj].astype(int),
            "iteration_period_s": fl.iteration_period_s[jj],
            "duty": fl.duty[jj],
            "n_star": fund[0, oo, jj],
            "n_star_harmonic": n_star_gpus(lim[oo], per_gpu[0, oo, jj]),
            "n_star_min": floor[0, oo, jj],
            "deviation_mhz": deviation[0, oo, jj] * 1e3,
            "limit_mhz": margins.limit_hz * 1e3,
            "margin_kept_mhz": margins.kept_hz[0, oo] * 1e3,
            "margin_mhz": (lim[oo] - deviation[0, oo, jj]) * 1e3,
            "verdict": np.where(deviation[0, oo, jj] <= lim[oo], "safe", "unsafe"),
            "danger_bands": bands,  # job by job, output by output
            "crossing_time_s": np.nan,
            "tie_line_mw": np.nan,
        }
    )[JOB_COLUMNS]

    # lines of different jobs coincide within the half-bandwidth of the nearest resonance
    fleet_dev = fleet_deviation_hz(
        f_req[None, None], c4, fl.n_gpu, study.rule, coincidence_hz=grid.coincidence_hz(f_req)
    )
    fleet = pd.DataFrame(
        {
            "mode": MODE_NAME,
            "area": out_names,
            "deviation_mhz": fleet_dev[0] * 1e3,
            "limit_mhz": margins.limit_hz * 1e3,
            "margin_kept_mhz": margins.kept_hz[0] * 1e3,
            "margin_mhz": (lim - fleet_dev[0]) * 1e3,
            "verdict": np.where(fleet_dev[0] <= lim, "safe", "unsafe"),
        }
    )[FLEET_COLUMNS]
    return ScreenResult(
        case=case,
        jobs=table,
        fleet=fleet,
        scan_periods_s=(float(lo), float(hi)),
        network=grid.provenance,
        capacity=capacity_table(case),
        notes=margins.notes,
    )
