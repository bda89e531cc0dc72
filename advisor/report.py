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
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd

from . import __version__
from .case import Case, load_case
from .coefficients import Study
from .grid import threshold_angle_rad
from .screen import screen

__all__ = ["report"]


def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _svg(fig) -> str:
    from .plots import plt

    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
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


def _table(df: pd.DataFrame, digits: dict[str, int] | None = None) -> str:
    digits = digits or {}
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    rows = []
    for r in df.itertuples(index=False):
        cells = []
        for col, v in zip(df.columns, r, strict=True):
            if col == "verdict":
                cls = "ok" if v == "safe" else "bad"
                cells.append(f'<td class="{cls}">{html.escape(str(v))}</td>')
            elif isinstance(v, list):
                cells.append(
                    "<td>" + ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in v) + "</td>"
                    if v
                    else "<td>—</td>"
                )
            else:
                cells.append(f"<td>{_num(v, digits.get(col, 2))}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.5em}
h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.ok{color:#176b2c;font-weight:600}.bad{color:#b00020;font-weight:700}
.verdict{font-size:1.15em;padding:.6em 1em;border-radius:4px;display:inline-block}
.verdict.ok{background:#e6f4ea}.verdict.bad{background:#fde7ea}
figure{margin:1em 0}figure svg{max-width:100%;height:auto}
code{background:#f5f5f5;padding:0 .2em}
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
            "margin_mhz": worst["margin_mhz"],
            "n_star_harmonic": math.nan,
        }
    )
    return pd.DataFrame(rows)


def _modal_data(case: Case) -> pd.DataFrame:
    study = Study.from_case(case)
    g = study.grid
    rows = []
    for k, m in enumerate(case.modes):
        rows.append(
            {
                "mode": m.name,
                "f_k [Hz]": m.frequency_hz,
                "ζ_k": m.damping_ratio,
                "group 1": ", ".join(m.between[0]),
                "group 2": ", ".join(m.between[1]),
                "E_eq [GW s]": g.equivalent_energy_j[k] / 1e9,
                "B (group 1)": float(g.participation[k, g.area_names.index(m.between[0][0])]),
                "time constant [s]": 1 / (m.damping_ratio * 2 * math.pi * m.frequency_hz),
            }
        )
    return pd.DataFrame(rows)


def _assumptions(case: Case, sim: pd.DataFrame) -> list[str]:
    study = Study.from_case(case)
    g = study.grid
    out = []
    worst_angle = 0.0
    for k in range(len(g.mode_names)):
        for o in study.observed:
            b = g.participation[k, o]
            if b:
                angle = float(threshold_angle_rad(study.limit_hz, b, g.frequency_hz[k]))
                worst_angle = max(worst_angle, angle)
    out.append(
        f"<b>Linear range.</b> At the limit the largest relative angle swing of any mode is "
        f"{worst_angle:.3f} rad (|δ| = Δf_max/(|b_o| f_k)); the linearised swing equations hold "
        f"well below about 0.5 rad: {'checked' if worst_angle < 0.5 else 'NOT within it'}."
    )
    out.append(
        "<b>One mode per reduction.</b> Each mode is its own two-group reduction and is checked "
        "on its own (paper Sec. III-D); the response of one mode does not include the others, "
        f"and the case lists {len(case.modes)} mode(s)."
    )
    steady_ok = bool((sim["steady_peak_mhz"] <= case.max_deviation_mhz + 1e-9).all())
    out.append(
        "<b>Ideal forcing as the bound.</b> The jobs are ideal TDP-to-idle square waves; "
        "communication power above idle, transition ramps and jitter only lower the lines. "
        "The exact simulation of the ideal waves "
        + ("stays within" if steady_ok else "exceeds")
        + " the limit in steady state."
    )
    flagged = sim[sim["startup_violation"]]
    if not flagged.empty:
        r = flagged.iloc[0]
        out.append(
            f"<b>Start-up.</b> {len(flagged)} row(s) exceed the limit while starting although "
            f"their steady state does not (e.g. {html.escape(r['mode'])} at "
            f"{html.escape(r['area'])}: {r['peak_mhz']:.2f} mHz); a soft start over "
            f"{r['soft_start_s']:.0f} s leaves {r['soft_start_peak_mhz']:.2f} mHz."
        )
    else:
        out.append(
            "<b>Start-up.</b> No start-up transient exceeds the limit where the steady "
            "state does not."
        )
    return out


def report(case: str | Path | Case, out_dir: str | Path, plan: bool = False) -> Path:
    """Write the compliance report of a case into ``out_dir`` (replaced whole)."""
    from . import plots
    from .optimizer import optimize
    from .simulate import simulate

    case = load_case(case)
    out_dir = Path(out_dir)
    scr = screen(case)
    sim = simulate(case)
    opt = optimize(case) if plan else None
    now = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    inputs = {
        "case": case.name,
        "case_file": case.source,
        "case_sha256": _sha256(case.source) if Path(case.source).is_file() else None,
        "advisor_version": __version__,
        "generated_utc": now,
        "command": f"advisor report {case.source}{' --plan' if plan else ''} --out {out_dir}",
    }
    if inputs["case_sha256"] is None:
        from .case import packaged_cases

        packaged = packaged_cases().get(case.source)
        if packaged is not None:
            inputs["case_file"] = f"{case.source} (packaged: {packaged.name})"
            inputs["case_sha256"] = _sha256(str(packaged))
    summary = _summary(case, scr.jobs, scr.fleet)
    data: dict[str, Any] = {
        "inputs": inputs,
        "screen": scr.to_dict(),
        "summary": json.loads(summary.to_json(orient="records")),
        "simulation": sim.to_dict(),
        "optimize": opt.to_dict() if opt is not None else None,
    }
    figures = {
        "map": _svg(plots.resonance_map(case, plan=opt)),
        "response": _svg(plots.response(case, plan=plan, points=6000)),
        "floor": _svg(plots.floor_chart(case)),
    }
    page = _page(case, scr, summary, sim, opt, figures, inputs)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "report.html").write_text(page, encoding="utf-8")
        (tmp / "report.json").write_text(
            json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
        jobs = scr.jobs.copy()
        jobs["danger_bands"] = jobs["danger_bands"].map(json.dumps)
        jobs.to_csv(tmp / "jobs.csv", index=False, float_format="%.10g")
        scr.fleet.to_csv(tmp / "fleet.csv", index=False, float_format="%.10g")
        sim.results.to_csv(tmp / "simulation.csv", index=False, float_format="%.10g")
        if opt is not None:
            opt.plan.to_csv(tmp / "plan.csv", index=False, float_format="%.10g")
            opt.instructions.to_csv(tmp / "instructions.csv", index=False, float_format="%.10g")
        old = None
        if out_dir.exists():
            old = out_dir.with_name(f".{out_dir.name}-old")
            if old.exists():
                shutil.rmtree(old)
            out_dir.rename(old)
        tmp.rename(out_dir)
        if old is not None:
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _page(case, scr, summary, sim, opt, figures, inputs) -> str:
    unsafe = (summary["verdict"] != "safe").any()
    verdict = (
        '<p class="verdict bad">As requested, the fleet is NOT within the limit.</p>'
        if unsafe
        else '<p class="verdict ok">As requested, every job and the fleet are within the limit.</p>'
    )
    parts = [
        f"<h1>Resonance screening report: {html.escape(case.name)}</h1>",
        f"<p>Limit {case.max_deviation_mhz:g} mHz at {', '.join(case.observed_areas)}; rule "
        f"<code>{case.rule}</code>, {case.harmonics} harmonics. Generated "
        f"{inputs['generated_utc']} by advisor {inputs['advisor_version']}.</p>",
        verdict,
        "<h2>1. Verdict per job and for the fleet</h2>",
        "<p>Each job alone at its requested schedule, on its binding mode and area (least "
        "margin), and all jobs together.</p>",
        _table(summary, {"n_star_harmonic": 0}),
    ]
    if opt is not None:
        parts += [
            "<h2>2. The plan, ranked instructions and safe windows</h2>",
            f"<p>Status <b>{opt.status}</b>; objective {_num(opt.objective, 1)} of "
            f"{_num(opt.requested_objective, 1)} requested (priority-weighted GPUs); proven upper "
            f"bound {_num(opt.upper_bound, 1)}, gap "
            f"{_num(None if opt.gap is None else 100 * opt.gap, 3)} %.</p>",
            _table(opt.plan, {"iteration_period_s": 3, "duty": 3, "throughput": 3}),
            _table(opt.instructions, {"throughput_change": 4, "margin_mhz": 3})
            if not opt.instructions.empty
            else "<p>No job needs to change.</p>",
            _table(
                pd.DataFrame(
                    [{"job": k, "safe windows of T_iter [s]": v} for k, v in opt.windows.items()]
                )
            ),
        ]
    parts += [
        "<h2>3. Figures</h2>",
        f"<figure>{figures['map']}<figcaption>Resonance map: N*(T_iter) per mode under the rule "
        "(solid) and at the fundamental (dashed); danger bands shaded.</figcaption></figure>",
        f"<figure>{figures['response']}<figcaption>Exact simulated deviation at the binding mode "
        "and area.</figcaption></figure>",
        f"<figure>{figures['floor']}<figcaption>Resonant floor N*_min over the (f_k, ζ_k) "
        "plane.</figcaption></figure>",
        "<h2>4. Every job, mode and area</h2>",
        _table(
            scr.jobs,
            {
                "iteration_period_s": 3,
                "n_star": 0,
                "n_star_harmonic": 0,
                "n_star_min": 0,
                "crossing_time_s": 1,
                "tie_line_mw": 1,
            },
        ),
        _table(scr.fleet),
        "<h2>5. Time-domain check</h2>",
        f"<p>The ideal square waves simulated exactly for {sim.duration_s:g} s from rest.</p>",
        _table(sim.results, {"startup_overshoot": 3, "crossing_time_s": 2}),
        "<h2>6. Modal data and its provenance</h2>",
        f"<p>From the case file <code>{html.escape(str(inputs['case_file']))}</code>.</p>",
        _table(_modal_data(case), {"f_k [Hz]": 3, "ζ_k": 3, "B (group 1)": 3}),
        "<h2>7. Assumptions and their check</h2>",
        "<ul>" + "".join(f"<li>{a}</li>" for a in _assumptions(case, sim.results)) + "</ul>",
        "<h2>8. Inputs, to reproduce this report</h2>",
        "<table>"
        + "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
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
