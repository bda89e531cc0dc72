"""Compliance reports: one self-contained HTML file, the same numbers as JSON, and CSV tables.

``advisor report CASE [--plan] --out DIR`` writes ``report.html`` (figures inline as SVG, no
external links or scripts), ``report.json``, ``jobs.csv``, ``fleet.csv``, ``simulation.csv`` and,
with ``--plan``, ``plan.csv`` and ``instructions.csv``. Everything is written to a temporary
folder beside ``DIR`` and moved into place at the end, so a failure leaves no half-written report.
This module only lays out what the library computed.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import html
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__
from .case import Case, load_case
from .coefficients import Study
from .files import check_out_dir, replaced_dir, write_csv
from .grid import threshold_angle_rad
from .optimizer.placement import capacity_use
from .screen import CAPACITY_NOTE, capacity_table, screen
from .simulate import time_domain_check

__all__ = ["has_placement", "placement_data", "planned_capacity", "report"]


def _versions() -> str:
    from importlib import metadata

    out = []
    for dist in ("numpy", "scipy", "pandas", "cvxpy", "highspy", "clarabel", "casadi"):
        try:
            out.append(f"{dist} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            continue
    return ", ".join(out)


def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _svg(fig) -> str:
    from .plots import plt

    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg") :]


def _num(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, float):
        return f"{v:,.{digits}f}"
    if isinstance(v, int):
        return f"{v:,d}"
    return html.escape(str(v))


#: Columns that are size limits [GPUs]: shown as whole GPUs, their floor (the largest whole
#: cluster within the limit); the JSON and CSV keep the real number.
_GPU_LIMITS = frozenset({"n_star", "n_star_harmonic", "n_star_min"})


def _whole_gpus(v: Any) -> str:
    if v is None or not math.isfinite(float(v)):
        return "—"
    return f"{math.floor(float(v)):,d}"


#: Column headers in words with units, for the HTML only (the JSON and CSV keep the field
#: names).
HEADERS = {
    "n_gpu": "GPUs",
    "iteration_period_s": "T_iter [s]",
    "n_star": "N* fundamental [GPUs]",
    "n_star_harmonic": "N* rule [GPUs]",
    "n_star_min": "N*_min [GPUs]",
    "deviation_mhz": "Δf [mHz]",
    "margin_mhz": "margin [mHz]",
    "limit_mhz": "limit [mHz]",
    "margin_kept_mhz": "planning margin kept [mHz]",
    "verdict": "verdict (steady state)",
    "danger_bands": "danger bands of T_iter [s]",
    "crossing_time_s": "crossing time [s]",
    "tie_line_mw": "tie-line swing [MW]",
    "peak_mhz": "peak Δf [mHz]",
    "steady_peak_mhz": "steady peak Δf [mHz]",
    "steady_bound_mhz": "steady bound Δf [mHz] (jobs' peaks added)",
    "startup_overshoot": "start-up overshoot [× steady bound]",
    "startup_violation": "start-up over the limit",
    "soft_start_s": "soft start tried [s]",
    "soft_start_peak_mhz": "peak with soft start [mHz]",
    "throughput": "θ, throughput / request",
    "steps": "accumulation steps",
    "requested_gpus": "requested GPUs",
    "requested_period_s": "requested T_iter [s]",
    "requested_site": "requested site",
    "throughput_change": "throughput change [%]",
    "binding": "binding row",
    "recommended": "the plan asks it",
    "cost_per_day": "cost per day",
    "energy_mwh_per_day": "energy [MWh/day]",
    "power_floor_w": "power floor [W per GPU]",
    "idle_w": "idle [W per GPU]",
    "storage_mw": "storage [MW]",
    "storage_kwh": "storage [kWh per cycle]",
    "lines": "lines removed",
    "gpus": "GPUs asked",
    "min_gpus": "min GPUs",
    "min_gpus_that_fits": "min GPUs that fits",
    "gpus_removed": "GPUs removed",
}

#: Columns shown as percentages (the data holds fractions).
_PERCENT = frozenset({"throughput_change"})


def _table(
    df: pd.DataFrame, digits: dict[str, int] | None = None, headers: dict[str, str] | None = None
) -> str:
    digits = digits or {}
    names = {**HEADERS, **(headers or {})}
    first = df.iloc[0] if len(df) else None

    def text_col(c) -> bool:
        return first is not None and isinstance(first[c], (str, bool, np.bool_, list))

    head = "".join(
        f'<th class="t">{html.escape(names.get(str(c), str(c)))}</th>'
        if text_col(c)
        else f"<th>{html.escape(names.get(str(c), str(c)))}</th>"
        for c in df.columns
    )
    rows = []
    for r in df.itertuples(index=False):
        cells = []
        for col, v in zip(df.columns, r, strict=True):
            if col == "verdict":
                cls = "ok" if v == "safe" else "bad"
                cells.append(f'<td class="t {cls}">{html.escape(str(v))}</td>')
            elif isinstance(v, list):
                cells.append(
                    '<td class="t">' + ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in v) + "</td>"
                    if v
                    else "<td>—</td>"
                )
            elif isinstance(v, str):
                cells.append(f'<td class="t">{html.escape(v)}</td>')
            elif isinstance(v, (bool, np.bool_)):
                cells.append(f'<td class="t">{"yes" if v else "no"}</td>')
            elif col in _GPU_LIMITS:
                cells.append(f"<td>{_whole_gpus(v)}</td>")
            elif col in _PERCENT and v is not None and math.isfinite(float(v)):
                cells.append(f"<td>{100 * float(v):+.{digits.get(col, 1)}f}</td>")
            else:
                cells.append(f"<td>{_num(v, digits.get(col, 2))}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    table = f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    return f'<div class="wide">{table}</div>'


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.5em}
h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0;max-width:100%}
th,td{border:1px solid #ccc;padding:.25em .45em;text-align:right;vertical-align:top}
th{background:#f3f3f3;font-weight:600}td:first-child,th:first-child{text-align:left}
td{white-space:nowrap}td.t,th.t{text-align:left}td.t{white-space:normal;overflow-wrap:break-word}td.any{overflow-wrap:anywhere}
.ok{color:#176b2c;font-weight:600}.bad{color:#b00020;font-weight:700}
.verdict{font-size:1.15em;padding:.6em 1em;border-radius:4px;display:inline-block}
.verdict.ok{background:#e6f4ea}.verdict.bad{background:#fde7ea}
.verdict.warn{background:#fff1d6;color:#8a3b00;font-weight:700}
figure{margin:1em 0}figure svg{max-width:100%;height:auto}
.wide{overflow-x:auto;max-width:100%}
code{background:#f5f5f5;padding:0 .2em;overflow-wrap:anywhere}
@page{size:A4;margin:12mm}
@media print{
body{max-width:none;margin:0;padding:0;font-size:9pt}
.wide{overflow:visible}
table{font-size:7.5pt}tr,figure{break-inside:avoid}th,td{padding:.15em .3em}
figure svg{max-height:240mm;width:auto}
h2{break-after:avoid}
}
"""


def _summary(case: Case, jobs: pd.DataFrame, fleet: pd.DataFrame) -> pd.DataFrame:
    """Per job: its verdict over every mode and area, the binding row and its margin."""
    rows = []
    for name, grp in jobs.groupby("job", sort=False):
        worst = grp.sort_values("margin_mhz").iloc[0]
        rows.append(
            {
                "job": name,
                "verdict": "safe" if (grp["verdict"] == "safe").all() else "unsafe",
                "binding mode": worst["mode"],
                "binding area": worst["area"],
                "deviation_mhz": worst["deviation_mhz"],
                **_kept(worst),
                "margin_mhz": worst["margin_mhz"],
                "n_star_harmonic": worst["n_star_harmonic"],
            }
        )
    worst = fleet.sort_values("margin_mhz").iloc[0]
    rows.append(
        {
            "job": "(fleet, all jobs together)",
            "verdict": "safe" if (fleet["verdict"] == "safe").all() else "unsafe",
            "binding mode": worst["mode"],
            "binding area": worst["area"],
            "deviation_mhz": worst["deviation_mhz"],
            **_kept(worst),
            "margin_mhz": worst["margin_mhz"],
            "n_star_harmonic": math.nan,
        }
    )
    out = pd.DataFrame(rows)
    if "margin_kept_mhz" in out and not (out["margin_kept_mhz"] > 0).any():
        out = out.drop(columns="margin_kept_mhz")  # no planning margin: the table as before
    return out


def _kept(row) -> dict:
    """The planning margin kept on a screen row, where the row has it [mHz]."""
    return {"margin_kept_mhz": row["margin_kept_mhz"]} if "margin_kept_mhz" in row else {}


def _margin_text(scr) -> str:
    """The sentence on the planning margin of a screen (:mod:`advisor.margin`), or ''."""
    kept = scr.fleet.get("margin_kept_mhz", None)
    notes = "".join(f" {html.escape(n)}." for n in getattr(scr, "notes", ()))
    if kept is None or not (kept > 0).any():
        return f"<p>{notes.strip()}</p>" if notes else ""
    lo, hi = float(kept.min()), float(kept.max())
    span = f"{lo:.3g}" if math.isclose(lo, hi) else f"{lo:.3g}-{hi:.3g}"
    return (
        f"<p>Planning margin kept below the limit: {span} mHz; every verdict, the plan and "
        f"its margins are against the limit less that margin.{notes}</p>"
    )


def _modal_data(case: Case) -> pd.DataFrame:
    study = Study.from_case(case)
    g = study.grid
    rows = []
    for k, m in enumerate(case.modes):
        rows.append(
            {
                "mode": m.name,
                "f_k [Hz]": _value_or_interval(m.frequency_hz),
                "ζ_k": _value_or_interval(m.damping_ratio),
                "group 1": ", ".join(m.between[0]),
                "group 2": ", ".join(m.between[1]),
                "E_eq [GW s]": g.equivalent_energy_j[k] / 1e9,
                "B (group 1)": float(g.participation[k, g.area_names.index(m.between[0][0])]),
                "time constant [s]": _value_or_interval(
                    sorted(
                        1 / (z * 2 * math.pi * f)
                        for f, z in zip(m.frequency_bounds_hz, m.damping_bounds, strict=True)
                    )
                    if m.uncertain
                    else 1 / (m.damping_ratio * 2 * math.pi * m.frequency_hz)
                ),
            }
        )
    return pd.DataFrame(rows)


def _value_or_interval(value):
    """A number as it is; an uncertain mode's interval ``[lo, hi]`` as the text ``lo–hi``."""
    if isinstance(value, list):
        return f"{value[0]:.4g}–{value[1]:.4g}"
    return value


def _assumptions(case: Case, scr, sim_run, planned_run=None, plain: bool = False) -> list[str]:
    """The assumptions of the screen and their check on this case (HTML, or plain text).

    ``sim_run`` and ``planned_run`` are the :class:`~advisor.simulate.SimulationResult` of the
    request and of the plan (if any); their start-up is worded by
    :func:`advisor.simulate.time_domain_check`, as in the banners.
    """
    sim = sim_run.results
    study = Study.from_case(case)
    g = study.grid
    # the relative angle swing at the deviations screened: |δ| = Δf/(|b_o| f_k) for the
    # fleet's rows, and at the limit
    angle_now, angle_limit = 0.0, 0.0
    for row in scr.fleet.itertuples(index=False):
        k, o = g.mode_names.index(row.mode), g.area_names.index(row.area)
        b = g.participation[k, o]
        if b:
            f = g.peak_frequency_hz[k]  # an uncertain mode's lowest: the largest angle
            angle_now = max(angle_now, float(threshold_angle_rad(row.deviation_mhz / 1e3, b, f)))
            angle_limit = max(angle_limit, float(threshold_angle_rad(study.limit_hz, b, f)))
    ok = angle_now < 0.5
    out = [
        f"<b>Linear range.</b> The relative angle swing |δ| = Δf/(|b_o| f_k) of the fleet as "
        f"requested reaches {angle_now:.3f} rad ({angle_limit:.3f} rad at the limit); the "
        f"linearised swing equations hold well below about 0.5 rad: "
        + (
            "checked."
            if ok
            else "<span class='bad'>NOT within it: treat the verdicts with care.</span>"
        ),
        "<b>One mode per reduction.</b> Each mode is its own two-group reduction and is checked "
        "on its own (paper Sec. III-D); the response of one mode does not include the others, "
        f"and the case lists {len(case.modes)} mode(s) (modes of the same name stem may be "
        "alternative damping assumptions of one mode, as in the paper's study).",
    ]
    if case.grid is not None:
        out.insert(
            0,
            "<b>Grid model.</b> This report screens the case's two-area areas and modes. The "
            f"case also names a network model ({html.escape(str(case.grid.case))}): "
            "<code>advisor screen</code> and <code>advisor optimize</code> use its frequency "
            "response, and <code>advisor validate</code> checks that response against "
            "time-domain simulation; file their outputs with this report.",
        )
    steady_ok = bool((sim["steady_peak_mhz"] <= case.max_deviation_mhz + 1e-9).all())
    out.append(
        "<b>Ideal forcing as the bound; envelope against one run.</b> The jobs are ideal "
        "TDP-to-idle square waves; communication power above idle, transition ramps and jitter "
        "only lower the lines. The screen's envelope rule bounds the peak over every relative "
        "phase of the lines; the simulation is one run from rest with every job starting in its "
        "compute phase, so its peak may be lower than the envelope (lines of different jobs align "
        "only over long times). The simulation of the request "
        + ("stays within" if steady_ok else "exceeds")
        + " the limit in its last quarter."
    )
    runs = [("As requested", sim_run)] + ([("As planned", planned_run)] if planned_run else [])
    words = []
    for what, run in runs:
        check = time_domain_check(run)
        text = html.escape(f"{what}, {check.sentence()}.")
        words.append(f"<span class='bad'>{text}</span>" if check.exceeds else text)
    out.append(
        "<b>Start-up.</b> The screen is the steady state; a start from rest at full swing can "
        "overshoot it while the mode builds up. " + " ".join(words)
    )
    if plain:
        import re

        return [re.sub(r"<[^>]+>", "", a) for a in out]
    return out


def _job_inputs(case: Case) -> pd.DataFrame:
    rows = []
    for j in case.jobs:
        gpu = case.gpu(j.gpu_model)
        site = case.sites[j.site]
        rows.append(
            {
                "job": j.name,
                "site (area)": f"{j.site} ({site.area})",
                "GPU (TDP/idle W)": f"{j.gpu_model} ({gpu.tdp_w:g}/{gpu.idle_w:g})",
                "efficiency": site.efficiency,
                "gpus": j.gpus,
                "min_gpus": j.smallest_gpus,
                "priority": j.priority,
                "T_iter [s]": j.requested_period_s,
                "duty": j.requested_duty,
                "knob": j.schedule.kind if j.schedule is not None else "fixed",
            }
        )
        if len(j.candidate_sites) > 1:
            rows[-1]["candidate sites"] = ", ".join(j.candidate_sites)
    return pd.DataFrame(rows)


def planned_capacity(result) -> list[dict[str, Any]] | None:
    """Each site's use of its capacities as planned (None when no site has a capacity or there
    is no plan): :func:`advisor.optimizer.placement.capacity_use` at the plan's sites and sizes."""
    if result.plan.empty or capacity_table(result.case) is None:
        return None
    plan = result.plan
    return capacity_use(result.case, list(plan["site"]), plan["n_gpu"].to_numpy())


def has_placement(case: Case) -> bool:
    """Whether the case places jobs: a job with a candidate site besides its own, or a site
    with a capacity (schema v2); a v1 case has neither, and its report no placement section."""
    return any(len(j.candidate_sites) > 1 for j in case.jobs) or capacity_table(case) is not None


def placement_data(case: Case, opt) -> dict[str, Any] | None:
    """The placement section's numbers: where each job runs, and each site's use.

    Returns
    -------
    dict or None
        None without a placement (:func:`has_placement`) or a plan. Else ``jobs``: per job
        ``job``, ``requested_site``, ``site`` (planned), ``candidate_sites``,
        ``requested_gpus``, ``n_gpu``, ``requested_period_s``, ``iteration_period_s`` [s] and
        ``duty``; ``requested`` and ``planned``: each site's use
        (:func:`advisor.optimizer.placement.capacity_use`: GPUs, peak MW with base load,
        capacities, shares, ``within``) at the request and at the plan.
    """
    if opt is None or opt.plan.empty or not has_placement(case):
        return None
    plan = opt.plan
    jobs = [
        {
            "job": row.job,
            "requested_site": row.requested_site,
            "site": row.site,
            "candidate_sites": list(job.candidate_sites),
            "requested_gpus": int(row.requested_gpus),
            "n_gpu": int(row.n_gpu),
            "requested_period_s": float(row.requested_period_s),
            "iteration_period_s": float(row.iteration_period_s),
            "duty": float(row.duty),
        }
        for row, job in zip(plan.itertuples(index=False), case.jobs, strict=True)
    ]
    return {
        "jobs": jobs,
        "requested": capacity_use(case),
        "planned": capacity_use(case, list(plan["site"]), plan["n_gpu"].to_numpy()),
    }


#: Digits of the site table's columns (whole GPUs, MW to 0.1 MW).
_SITE_DIGITS = {
    "capacity [GPUs]": 0,
    "peak MW requested": 1,
    "peak MW planned": 1,
    "capacity [MW]": 1,
}


def _site_table(requested: list[dict], planned: list[dict] | None = None) -> pd.DataFrame:
    """Each site's GPUs and peak MW (requested, and planned when given) beside its capacities
    ("—" where it has none), and whether it is within them (at the plan when given)."""
    rows = []
    for i, r in enumerate(requested):
        p = None if planned is None else planned[i]
        row: dict[str, Any] = {"site": r["site"], "GPUs requested": r["gpus"]}
        if p is not None:
            row["GPUs planned"] = p["gpus"]
        row["capacity [GPUs]"] = r["capacity_gpus"]
        row["peak MW requested"] = r["peak_mw"]
        if p is not None:
            row["peak MW planned"] = p["peak_mw"]
        row["capacity [MW]"] = None if r["capacity_mw"] is None else float(r["capacity_mw"])
        row["within its capacities" + (" (planned)" if p is not None else "")] = bool(
            (r if p is None else p)["within"]
        )
        rows.append(row)
    return pd.DataFrame(rows)


def _over_capacity_text(rows: list[dict]) -> str:
    """The sites over a capacity as requested, and what capacity is (HTML)."""
    over = [r["site"] for r in rows if not r["within"]]
    head = (
        f"<b>Over capacity as requested: {html.escape(', '.join(over))}</b> (reported, not "
        "refused). "
        if over
        else ""
    )
    return f"<p>{head}Capacity use: {html.escape(CAPACITY_NOTE)}.</p>"


def _placement_section(case: Case, place: dict[str, Any]) -> list[str]:
    """The plan's placement: each job's requested and planned site, size and schedule, and
    each site's use of its capacities, requested and planned (Figure 4)."""
    jobs = pd.DataFrame(place["jobs"]).drop(columns=["candidate_sites"])
    jobs = jobs.rename(
        columns={
            "site": "planned site",
            "n_gpu": "planned GPUs",
            "iteration_period_s": "planned T_iter [s]",
            "duty": "planned duty",
        }
    )
    moved = [j["job"] for j in place["jobs"] if j["site"] != j["requested_site"]]
    return [
        "<h3>Placement: where each job runs, within the sites' capacities</h3>",
        "<p>"
        + (
            f"The plan moves {html.escape(', '.join(moved))} from "
            + ("its requested site" if len(moved) == 1 else "their requested sites")
            if moved
            else "The plan keeps every job at its requested site"
        )
        + " (Figure 4). Each site's peak power is its jobs' GPUs at TDP through the site's "
        "efficiency, plus its base load.</p>",
        _table(jobs, {"requested_period_s": 3, "planned T_iter [s]": 3, "planned duty": 2}),
        _table(
            _site_table(place["requested"], place["planned"]),
            _SITE_DIGITS,
        ),
        _over_capacity_text(place["requested"]),
    ]


def _robust_section(opt) -> list[str]:
    """A plan robust over listed hours: what was proved, and its margin's distribution."""
    if opt.robust is None or opt.hours is None or opt.hours.empty:
        return []
    r = opt.robust
    margin = opt.hours["margin_mhz"].to_numpy()
    qs = (0.0, 0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
    dist = pd.DataFrame(
        {
            "share of hours at or below": [f"{100 * q:g} %" for q in qs],
            "margin_mhz": [float(np.quantile(margin, q)) for q in qs],
        }
    )
    worst = opt.hours.nsmallest(5, "margin_mhz")
    return [
        "<h3>Robust over the listed hours</h3>",
        f"<p>The plan is safe in the case's own modes and in every one of the "
        f"{r['hours_listed']:,} hours listed ({html.escape(str(r['source']))}; "
        f"{r['hours_distinct']:,} distinct): each was screened with the plan, and "
        f"{r['hours_in_programme']:,} entered the optimiser's programme as rows, in "
        f"{r['rounds']} round(s) of its cutting-plane loop. Nothing is claimed about hours "
        "not listed. The margin kept, per hour (the least over every mode and observed area, "
        "under the case's rule):</p>",
        _table(dist, {"margin_mhz": 3}),
        "<p>The hours with the least margin:</p>",
        _table(worst, {"deviation_mhz": 3, "margin_mhz": 3}),
    ]


def _negotiation_section(case: Case, table: dict[str, Any]) -> list[str]:
    """What to negotiate: per job and forced choice, the cost to the fleet, bracketed."""
    rows = pd.DataFrame(table["rows"])
    shown = pd.DataFrame(
        {
            "job": rows["job"],
            "forced choice": rows["choice"],
            "cost at least [weighted GPUs]": rows["cost_low"],
            "cost at most [weighted GPUs]": rows["cost_high"],
            "share of the plan at least [%]": 100 * rows["cost_share_low"].astype(float),
            "solve": rows["status"],
        }
    )
    priced = rows["cost_per_day_low"].notna().any()
    if priced:
        currency = case.costs.currency if case.costs is not None else ""
        shown.insert(5, f"cost at least [{currency}/day]", rows["cost_per_day_low"])
    return [
        "<h3>What to negotiate</h3>",
        "<p>Per job, the plan with that job pinned to its request (its flexibility's worth to "
        "the fleet), and forced to each site and schedule the plan does not use: each forced "
        "programme solved from the plan within "
        f"{table['node_limit']} branch-and-bound nodes ({table['proven']} of "
        f"{table['solves']} proven), so each cost lies between the plan's value less the "
        "forced programme's proven bound (at least) and less its best plan found (at most); "
        "“infeasible”: the choice cannot be forced at the jobs' min_gpus.</p>",
        _table(
            shown,
            {c: 1 for c in shown.columns if c.startswith("cost")}
            | {"share of the plan at least [%]": 2},
        ),
    ]


#: The files :func:`report` writes (a folder holding others is not replaced).
REPORT_FILES = (
    "report.html",
    "report.json",
    "jobs.csv",
    "fleet.csv",
    "simulation.csv",
    "plan.csv",
    "instructions.csv",
)


def report(
    case: str | Path | Case,
    out_dir: str | Path,
    plan: bool = False,
    negotiate: bool = False,
    scenarios=None,
    scenarios_file: str | None = None,
) -> Path:
    """Write the compliance report of a case into ``out_dir`` (replaced whole); with ``plan``
    the optimiser's plan, and with ``negotiate`` also what to negotiate (the cost of forcing
    each choice, :mod:`advisor.optimizer.negotiate`). With ``scenarios``
    (:class:`advisor.scenarios.Scenarios`, read from ``scenarios_file``) the plan is the one
    safe in every listed hour (:func:`advisor.optimizer.robust.optimize_robust`), and the
    report shows its margin's distribution over the hours."""
    from . import plots
    from .optimizer import optimize
    from .simulate import simulate

    case = load_case(case)
    check_out_dir(out_dir, REPORT_FILES)  # before the work
    out_dir = Path(out_dir)
    scr = screen(case)
    sim = simulate(case)
    if plan and scenarios is not None:
        from .optimizer.robust import optimize_robust

        opt = optimize_robust(case, scenarios)
    else:
        opt = optimize(case, negotiate=negotiate) if plan else None
    planned = None  # the plan screened and simulated, when there is one
    as_planned = None
    if opt is not None and not opt.plan.empty:
        from .simulate import planned_case

        as_planned = planned_case(case, opt)  # the optimiser runs once per report
        planned = (screen(as_planned), simulate(as_planned))
    now = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    inputs = {
        "case": case.name,
        "case_file": case.source,
        "case_sha256": _sha256(case.source) if Path(case.source).is_file() else None,
        "advisor_version": __version__,
        "libraries": _versions(),
        "generated_utc": now,
        "command": f"advisor report {case.source}{' --plan' if plan else ''}"
        f"{' --negotiate' if plan and negotiate else ''}"
        f"{f' --scenarios {scenarios_file}' if scenarios_file else ''} --out {out_dir}",
    }
    if inputs["case_sha256"] is None:
        from .case import packaged_cases

        packaged = packaged_cases().get(case.source)
        if packaged is not None:
            inputs["case_file"] = f"{case.source} (packaged: {packaged.name})"
            inputs["case_sha256"] = _sha256(str(packaged))
    summary = _summary(case, scr.jobs, scr.fleet)
    place = placement_data(case, opt)
    data: dict[str, Any] = {
        "inputs": inputs,
        "screen": scr.to_dict(),
        "summary": json.loads(summary.to_json(orient="records")),
        "simulation": sim.to_dict(),
        "optimize": opt.to_dict() if opt is not None else None,
        "planned_screen": planned[0].to_dict() if planned else None,
        "planned_simulation": planned[1].to_dict() if planned else None,
        "modal_data": json.loads(_modal_data(case).to_json(orient="records")),
        "assumptions": _assumptions(case, scr, sim, planned[1] if planned else None, plain=True),
        **({} if place is None else {"placement": place}),
    }
    figures = {
        "map": _svg(plots.resonance_map(case, plan=opt)),
        "response": _svg(
            plots.response(
                case,
                plan=planned is not None,
                points=6000,
                planned=as_planned,
            )
        ),
        "floor": _svg(plots.floor_chart(case)),
    }
    if place is not None:
        figures["placement"] = _svg(
            plots.placement_figure(place["requested"], place["planned"], place["jobs"], case.name)
        )
    page = _page(case, scr, summary, sim, opt, planned, figures, inputs, place)

    with replaced_dir(out_dir, REPORT_FILES) as tmp:
        (tmp / "report.html").write_text(page, encoding="utf-8")
        (tmp / "report.json").write_text(
            json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
        jobs = scr.jobs.copy()
        jobs["danger_bands"] = jobs["danger_bands"].map(json.dumps)
        write_csv(jobs, tmp / "jobs.csv")
        write_csv(scr.fleet, tmp / "fleet.csv")
        write_csv(sim.results, tmp / "simulation.csv")
        if opt is not None:
            write_csv(opt.plan, tmp / "plan.csv")
            write_csv(opt.instructions, tmp / "instructions.csv")
    return out_dir


def _plan_section(case, opt, planned, place=None) -> list[str]:
    parts = ["<h2>2. The plan, ranked instructions and safe windows</h2>"]
    if opt.status in ("infeasible", "failed") or opt.plan.empty:
        parts.append(
            f'<p class="verdict bad">No plan fits: the optimiser ended <b>{opt.status}</b>.</p>'
        )
        d = opt.diagnosis or {}
        if d:
            parts.append(f"<p>{html.escape(d.get('message', ''))}</p>")
            for b in d.get("binding", []):
                if "capacity" in b:  # a site's capacity (advisor.optimizer.diagnosis)
                    jobs = ", ".join(f"{x['job']} {x['needs']:,.1f} {b['unit']}" for x in b["jobs"])
                    parts.append(
                        f"<p>{html.escape(b['detail'])}; at their min_gpus: "
                        f"{html.escape(jobs)}.</p>"
                    )
                    continue
                jobs = ", ".join(f"{x['job']} {x['deviation_mhz']:.2f} mHz" for x in b["jobs"])
                parts.append(
                    f"<p>{html.escape(b['mode'])} at {html.escape(b['area'])}: "
                    f"{b['excess_mhz']:.2f} mHz over the limit; at their min_gpus: "
                    f"{html.escape(jobs)}.</p>"
                )
            if d.get("changes"):
                parts.append(_table(pd.DataFrame(d["changes"])))
        for note in opt.notes:
            parts.append(f"<p>Optimiser: {html.escape(note)}.</p>")
        return parts + _remedies_html(opt)
    p_scr, p_sim = planned
    worst = p_scr.fleet.sort_values("margin_mhz").iloc[0]
    parts.append(
        _banner(
            "As planned",
            bool(p_scr.safe),
            p_sim,
            f"binding {worst['mode']} at {worst['area']}, margin {worst['margin_mhz']:.3f} mHz",
        )
    )
    kept = float(worst.get("margin_kept_mhz", 0.0))
    if worst["margin_mhz"] < 0.01 * case.max_deviation_mhz and kept <= 0:
        parts.append(
            "<p><b>Note:</b> the plan uses the limit almost exactly on its binding row "
            "(the most throughput that fits); a margin against errors in the modal "
            "data is asked with <code>planning_margin_share</code> in the case or "
            "<code>--margin-share</code>.</p>"
        )
    elif worst["margin_mhz"] < 0.01 * case.max_deviation_mhz:
        parts.append(
            f"<p>The plan keeps {kept:.3f} mHz of planning margin below the limit on its "
            f"binding row, and {worst['margin_mhz']:.3f} mHz more.</p>"
        )
    parts += [
        f"<p>Optimiser status <b>{opt.status}</b>; objective {_num(opt.objective, 1)} of "
        f"{_num(opt.requested_objective, 1)} requested (Σ priority × GPUs × min(1, θ)); proven "
        f"upper bound {_num(opt.upper_bound, 1)}, gap "
        f"{_num(None if opt.gap is None else 100 * opt.gap, 3)} %."
        + "".join(f" {html.escape(n)}." for n in opt.notes)
        + (f" <b>{html.escape(opt.status_reason())}.</b>" if opt.status_reason() else "")
        + "</p>",
        _table(opt.plan, {"iteration_period_s": 3, "duty": 3, "throughput": 3}),
        (
            f"<p>{html.escape(opt.capped_throughput_note())}.</p>"
            if opt.capped_throughput_note()
            else ""
        ),
        *([] if place is None else _placement_section(case, place)),
        *([] if opt.negotiation is None else _negotiation_section(case, opt.negotiation)),
        *_robust_section(opt),
        (
            f"<p>Instructions: per job, every change ranked by its cost per day in "
            f"{html.escape(case.costs.currency)} from the case's <code>costs</code> (lost "
            "GPU-hours, extra energy, storage capital and losses); "
            "<i>the plan asks it</i> marks the plan's change (and a soft start it needs)."
            if case.costs
            else "<p>Instructions: per job, first what the plan asks (its change, and a soft "
            "start where its start from rest overshoots), then the schedule "
            "alternatives ranked by throughput lost, then the hardware remedies (the case has no "
            "<code>costs</code> to rank them against each other)."
        )
        + " The throughput change is relative to the request, with θ "
        "capped at 1 (a faster schedule counts as the request); the margin is the "
        "fleet's margin on the binding row after that change, the rest of the plan kept (for a "
        "soft start, the margin left by the simulation from rest with it); a "
        "power floor or a store keeps the job's requested schedule and size (their quantities "
        "in the second table).</p>",
        *(
            _instruction_tables(case, opt.instructions)
            if not opt.instructions.empty
            else ["<p>No job needs to change.</p>"]
        ),
        *_remedies_html(opt),
        "<p>Safe windows: the periods at which each job, at its planned size and with the duty "
        "its knob implies, fits beside the rest of the plan as planned, over the scanned "
        "periods; they differ from the request's danger bands because the others are planned "
        "too.</p>",
        _table(
            pd.DataFrame(
                [{"job": k, "safe windows of T_iter [s]": v} for k, v in opt.windows.items()]
            )
        ),
        f"<p>The plan simulated exactly from rest for {p_sim.duration_s:g} s (the default of "
        "<code>advisor simulate --plan</code>; peaks of unsynchronised jobs grow with the run "
        "towards the envelope):</p>",
        _table(p_sim.results, {"startup_overshoot": 3, "crossing_time_s": 2}),
        _time_domain_line("As planned", p_sim),
        *_startup_and_stops_html(opt.time_domain),
    ]
    return parts


def _startup_and_stops_html(td: dict | None) -> list[str]:
    """The plan's start-up (as the case starts it and every job together), its computed
    remedies with their cost, and each job's stop at once in steady state
    (``time_domain`` of :class:`~advisor.optimizer.OptimizeResult`)."""
    if not td:
        return []
    parts = ["<h3>Start-up and stops of the plan</h3>"]
    runs = td.get("startup")
    limit = td["limit_mhz"]
    if runs:
        parts.append(
            f"<p>From rest with the case's start times (stagger {runs['stagger_s']:g} s) the plan "
            f"peaks at {runs['as_given_peak_mhz']:.2f} mHz; with every job starting together at "
            f"{runs['together_peak_mhz']:.2f} mHz, against {limit:g} mHz.</p>"
        )
    fixes = []
    if td.get("soft_start_suffices"):
        fixes.append(
            f"the shortest soft start within the limit is {td['soft_start_s']:g} s (peak "
            f"{td['soft_start_peak_mhz']:.2f} mHz)"
        )
    if td.get("stagger_suffices"):
        fixes.append(
            f"the shortest start stagger within the limit is {td['stagger_s']:g} s (peak "
            f"{td['stagger_peak_mhz']:.2f} mHz)"
        )
    if fixes:
        parts.append(
            "<p>Computed by bisection on the simulation, to 0.1 s: "
            + html.escape("; ".join(fixes))
            + ". Their cost in GPU-hours per start is in the instructions (soft start, stagger "
            "start).</p>"
        )
    stops = td.get("stops") or []
    if stops:
        table = pd.DataFrame(
            [
                {
                    "job stopping": x["job"],
                    "mode": x["mode"],
                    "area": x["area"],
                    "at [s]": x["stop_s"],
                    "steady peak before [mHz]": x["before_peak_mhz"],
                    "peak after the stop [mHz]": x["peak_mhz"],
                    "most after a stop at any instant [mHz]": x["bound_mhz"],
                    "over the limit": x["exceeds"],
                }
                for x in stops
            ]
        )
        parts += [
            "<p>Each job stopping at once in steady state (a crash, the end of its run, a "
            "checkpoint pause: its swing and its mean load gone in one step), the others running "
            "on; simulated exactly at one instant of the cycles, and the most a stop at any "
            "instant can give (the others' own steady peaks added to the free oscillation the "
            "stopped job leaves), beside the start-up above:</p>",
            _table(table, {"at [s]": 1}),
        ]
        over = [x["job"] for x in stops if x["exceeds"]]
        if over:
            parts.append(
                f"<p class='bad'>A stop of {html.escape(', '.join(over))} takes the deviation "
                f"over the {limit:g} mHz limit.</p>"
            )
    return parts


#: The jobs table of section 4 is split in two (one table would not fit a page): these columns
#: go to the second.
_LIMIT_COLUMNS = ["n_star", "n_star_harmonic", "n_star_min", "danger_bands"]

#: The instructions' hardware quantities, shown in a second table of the hardware rows.
_HARDWARE_COLUMNS = ["energy_mwh_per_day", "power_floor_w", "storage_mw", "storage_kwh"]


def _cost_header(case) -> dict[str, str]:
    cur = case.costs.currency if case.costs is not None else ""
    return {"cost_per_day": f"cost [{cur}/day]"} if cur else {}


def _instruction_tables(case, inst: pd.DataFrame) -> list[str]:
    """The ranked instructions, and the hardware rows' quantities in a table of their own."""
    main = inst.drop(columns=_HARDWARE_COLUMNS).dropna(axis=1, how="all")
    out = [_table(main, {"margin_mhz": 3, "cost_per_day": 0}, _cost_header(case))]
    hard = inst[inst[_HARDWARE_COLUMNS].notna().any(axis=1)]
    if not hard.empty:
        cols = ["job", "rank", "action", *_HARDWARE_COLUMNS]
        out.append(
            _table(
                hard[cols].dropna(axis=1, how="all"),
                {"energy_mwh_per_day": 1, "power_floor_w": 0, "storage_kwh": 3},
            )
        )
    return out


def _remedies_html(opt) -> list[str]:
    """The hardware alternatives for the whole request, no schedule changed."""
    rem = opt.remedies
    if not rem or rem.get("request_safe", True):
        return []
    rows = [
        {
            "remedy": "power floor",
            "job": r["job"],
            "power_floor_w": r["floor_w"],
            "idle_w": r["idle_w"],
            "energy_mwh_per_day": r["extra_mwh_per_day"],
            "cost_per_day": r["cost_per_day"],
        }
        for r in rem["floors"]["jobs"]
    ] + [
        {
            "remedy": "storage",
            "job": r["job"],
            "site": r["site"],
            "storage_mw": r["storage_mw"],
            "storage_kwh": r["storage_kwh"],
            "lines": ", ".join(map(str, r["lines"])),
            "energy_mwh_per_day": r["loss_mwh_per_day"],
            "cost_per_day": r["cost_per_day"],
        }
        for r in rem["storage"]["jobs"]
    ]
    fl, sto = rem["floors"], rem["storage"]
    return [
        "<p>Hardware alternatives for the whole request, no schedule changed: the least-energy "
        f"power floors (a linear programme, {html.escape(fl['status'])}; binding "
        f"{html.escape(fl['binding'])}; +{fl['extra_mwh_per_day']:,.1f} MWh/day in all), or the "
        f"cheapest stores at the sites ({html.escape(sto['status'])}; "
        f"{sto['storage_mw']:,.2f} MW in all; for a store the energy is its "
        "round-trip loss).</p>",
        _table(
            pd.DataFrame(rows).dropna(axis=1, how="all"),
            {"power_floor_w": 1, "storage_kwh": 3, "cost_per_day": 0},
            _cost_header(opt.case),
        ),
    ]


def _banner(what: str, screen_safe: bool, run, binding: str = "") -> str:
    """The verdict banner: the screen's, unless the run from rest exceeds the limit (then not
    green, in the words of :func:`advisor.simulate.time_domain_check`)."""
    check = time_domain_check(run)
    tail = f"; {binding}" if binding else ""
    if not screen_safe:
        text, cls = f"{what}: the fleet is NOT within the limit{tail}.", "bad"
    elif check.exceeds:
        text, cls = f"{what}: {check.sentence()}{tail}.", "warn"
    else:
        text, cls = f"{what}: every job and the fleet are within the limit{tail}.", "ok"
    return f'<p class="verdict {cls}">{html.escape(text)}</p>'


def _time_domain_line(what: str, run) -> str:
    """The time-domain verdict under its table, in the banner's words."""
    check = time_domain_check(run)
    text = html.escape(f"{what}, {check.sentence()}.")
    return f"<p class='bad'>{text}</p>" if check.exceeds else f"<p>{text}</p>"


def _page(case, scr, summary, sim, opt, planned, figures, inputs, place=None) -> str:
    unsafe = (summary["verdict"] != "safe").any()
    verdict = _banner("As requested", not unsafe, sim)
    reaches = scr.jobs["deviation_mhz"] > 0
    parts = [
        f"<h1>Resonance screening report: {html.escape(case.name)}</h1>",
        f"<p>Limit {case.max_deviation_mhz:g} mHz at {', '.join(case.observed_areas)}; rule "
        f"<code>{case.rule}</code>, {case.harmonics} harmonics. Generated "
        f"{inputs['generated_utc']} by advisor {inputs['advisor_version']}.</p>",
        _margin_text(scr),
        verdict,
        "<h2>1. Verdict per job and for the fleet, as requested</h2>",
        "<p>Each job alone at its requested schedule, on its binding mode and area (least "
        "margin), and all jobs together.</p>",
        _table(summary, {"n_star_harmonic": 0}),
    ]
    if scr.capacity is not None and place is None:  # the plan's section shows it otherwise
        parts += [
            "<p>Each site's use of its capacities as requested:</p>",
            _table(_site_table(scr.capacity), _SITE_DIGITS),
            _over_capacity_text(scr.capacity),
        ]
    if opt is not None:
        parts += _plan_section(case, opt, planned, place)
    else:
        parts += [
            "<h2>2. What to change</h2>",
            "<p>Schedule every unsafe job outside its danger bands (section 4), or cap it at its "
            "N* under the rule, where its owner can; <code>advisor report --plan</code> adds the "
            "optimiser's plan within what each job's case entry allows (schedule, min_gpus), "
            "ranked instructions and safe windows, or why no plan fits.</p>",
        ]
        check = time_domain_check(sim)
        if check.startup_exceeds or (check.exceeds and not unsafe):
            # where the screen passes, or only the start-up exceeds, the run from rest asks
            # for more than the screen's advice above
            parts.append(f"<p class='bad'>From rest: {html.escape(check.remedy())}.</p>")
    parts += [
        "<h2>3. Figures</h2>",
        f"<figure>{figures['map']}<figcaption>Figure 1. Resonance map: N*(T_iter) per mode under "
        "the rule (solid) and at the fundamental (dashed), at the worst observed area; danger "
        "bands of the requested size shaded.</figcaption></figure>",
        f"<figure>{figures['response']}<figcaption>Figure 2. Exact simulated deviation at the "
        "request's binding mode and area"
        + (", request and plan" if planned is not None else ", the request")
        + ".</figcaption></figure>",
        f"<figure>{figures['floor']}<figcaption>Figure 3. Resonant floor N*_min over the (f_k, "
        "ζ_k) plane, for the mode, job and area named in its title.</figcaption></figure>",
        (
            f"<figure>{figures['placement']}<figcaption>Figure 4. Placement: each site's GPUs "
            "and grid-side peak power (base load included), requested (grey) and planned "
            "(blue), against its capacities (black ticks); and where each job went among its "
            "candidate sites (grey dots), from its requested site (open circle) to its planned "
            "one (filled), with its planned of its requested GPUs.</figcaption></figure>"
            if "placement" in figures
            else ""
        ),
        "<h2>4. Every job, mode and area, as requested</h2>",
        (
            f"<p>{int((~reaches).sum())} rows where a job does not reach a mode at an area "
            "(0 mHz) are left out.</p>"
            if (~reaches).any()
            else ""
        ),
        "<p>The deviation of each job alone at its requested size and schedule, its verdict, "
        "the resonant build-up time to the limit (eq. 7) and the tie-line swing:</p>",
        _table(
            scr.jobs.loc[reaches, [c for c in scr.jobs.columns if c not in _LIMIT_COLUMNS]],
            {"iteration_period_s": 3, "crossing_time_s": 1, "tie_line_mw": 1},
        ),
        "<p>The largest whole cluster within the limit at the fundamental (eq. 8), under the "
        "rule and on resonance (eq. 9), and the periods where the requested size fails:</p>",
        _table(scr.jobs.loc[reaches, ["job", "mode", "area", *_LIMIT_COLUMNS]]),
        _table(scr.fleet),
        "<h2>5. Time-domain check of the request</h2>",
        f"<p>The ideal square waves simulated exactly for {sim.duration_s:g} s from rest.</p>",
        _table(sim.results, {"startup_overshoot": 3, "crossing_time_s": 2}),
        _time_domain_line("As requested", sim),
        "<h2>6. Inputs: jobs, modal data and provenance</h2>",
        _table(_job_inputs(case), {"efficiency": 3, "T_iter [s]": 3, "duty": 3}),
        f"<p>Modal data from the case file <code>{html.escape(str(inputs['case_file']))}</code>"
        " (its comments give the sources).</p>",
        _table(_modal_data(case), {"f_k [Hz]": 3, "ζ_k": 3, "B (group 1)": 3}),
        "<h2>7. Assumptions and their check</h2>",
        "<ul>"
        + "".join(
            f"<li>{a}</li>" for a in _assumptions(case, scr, sim, planned[1] if planned else None)
        )
        + "</ul>",
        "<h2>8. To reproduce this report</h2>",
        "<table>"
        + "".join(
            f'<tr><th class="t">{html.escape(k.replace("_", " "))}</th>'
            f'<td class="t any">{html.escape(str(v))}</td></tr>'
            for k, v in inputs.items()
        )
        + "</table>",
    ]
    body = "\n".join(parts)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>Resonance report: {html.escape(case.name)}</title>"
        f"<style>{_CSS}</style></head><body>\n{body}\n</body></html>\n"
    )
