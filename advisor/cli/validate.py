"""``advisor validate``: ANDES simulations against the screens, the validation block."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table

from ..errors import CaseError
from .common import FormatOption, OptFormat, _console, _fmt, handles_bad_input


@handles_bad_input
def validate_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file with a network grid (grid: ...).")
    ],
    jobs: Annotated[
        list[str],
        typer.Option("--job", metavar="NAME", help="A job whose square wave to simulate (repeat)."),
    ],
    periods: Annotated[
        list[str],
        typer.Option(
            "--periods",
            metavar="SECONDS",
            help="Iteration periods to simulate, s (1,2.5,4 or repeat).",
        ),
    ],
    fmt: FormatOption = OptFormat.table,
    harmonics: Annotated[
        int | None,
        typer.Option("--harmonics", metavar="N", min=1, help="Lines compared (the case's)."),
    ] = None,
    duration: Annotated[
        float,
        typer.Option(
            "--duration", metavar="SECONDS", min=10.0, help="Simulated time per period, s."
        ),
    ] = 60.0,
    settle: Annotated[
        float,
        typer.Option("--settle", metavar="SECONDS", min=0.0, help="Start of the steady window, s."),
    ] = 30.0,
    workers: Annotated[
        int,
        typer.Option("--workers", metavar="N", min=1, help="Simulations at once (one core each)."),
    ] = 1,
    out: Annotated[
        str | None,
        typer.Option(
            "--out",
            metavar="DIR",
            help="Folder for summary, lines, curves (CSV), validation.json and .png.",
        ),
    ] = None,
    plan: Annotated[
        str | None,
        typer.Option(
            "--plan",
            metavar="FILE",
            help="A plan of the case (advisor optimize CASE --format json): every job at its "
            "planned site and size, about the plan's operating point.",
        ),
    ] = None,
    write_case: Annotated[
        str | None,
        typer.Option(
            "--write-case",
            metavar="FILE",
            help="Write the case with a validation block (each output's worst model error and "
            "the swing it was measured at): the least planning margin the advisor accepts. A "
            "block already in the case keeps its studies at other swings.",
        ),
    ] = None,
) -> None:
    """Simulate jobs' square waves at their buses in ANDES and compare with the screens.

    The steady lines of each simulation are compared with the network's frequency response and
    with the two-area screen. With --plan, the case is the plan's: each job at the site (bus)
    and size the optimiser placed it at, the network loaded with the plan's mean draws. About
    40 s of computing a period. Needs the optional extra (ANDES):

    \b
      pip install 'advisor[network]'
    """
    from ..files import check_out_dir
    from ..jsonable import jsonable
    from ..network.validate import VALIDATION_FILES, check_periods, validation

    values, texts = [], []
    for text in periods:
        for item in text.split(","):
            try:
                value = float(item)
            except ValueError:
                raise CaseError.single("--periods", "", "not a number", item) from None
            values.append(value)
            texts.append(item)
    if settle >= duration:
        raise CaseError.single("--settle", "", f"must be below --duration {duration:g}", settle)
    check_periods(values, duration, settle, "--periods", texts)
    if out is not None:
        check_out_dir(out, VALIDATION_FILES)  # before hours of simulation
    if write_case is not None:
        _check_writable(write_case)  # before hours of simulation
    subject = case
    if plan is not None:
        from ..case import load_case
        from ..optimizer.planfile import read_plan
        from ..simulate import planned_case

        loaded = load_case(case)
        subject = planned_case(loaded, plan=read_plan(plan, loaded))
    result = validation(subject, jobs, values, harmonics, duration, settle, workers)
    summary = result.summary
    worst = summary.loc[summary["ratio"].sub(1).abs().idxmax()] if len(summary) else None
    data = {
        "case": result.case_name,
        "case_file": case,
        "jobs": {j: {"swing_w": w} for j, w in result.swing_w.items()},
        "two_area_area": result.outputs,
        "network": result.provenance,
        "summary": summary.to_dict(orient="records"),
        "lines": result.lines.to_dict(orient="records"),
    }
    if out is not None:
        _write_validation(out, result, data)
    if write_case is not None:
        from ..network.validate import validation_block

        what = f"advisor validate {case} --job {' --job '.join(jobs)} --periods " + ",".join(texts)
        _write_validated_case(case, write_case, validation_block(result, what))
    if fmt is OptFormat.json:
        sys.stdout.write(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
        return
    con = _console()
    added = result.provenance.get("operating_point", {}).get("added_loads_mw", {})
    con.print(
        "operating point: the case's with the sites' mean draw added ("
        + (", ".join(f"bus {b}: {mw:,.1f} MW" for b, mw in added.items()) or "none")
        + "); each wave swings about it"
    )
    for job, w in result.swing_w.items():
        bus = summary.loc[summary["job"] == job, "bus"].iloc[0]
        con.print(f"[bold]{job}[/] at bus {bus}: {w / 1e6:,.1f} MW square wave")
    t = Table(
        title="Deviation under the case's rule: ANDES simulation vs the network response and the "
        "two-area screen",
        title_justify="left",
    )
    for col in ("job", "T_iter s", "output", "simulated mHz", "network mHz", "ratio",
                "two-area mHz", "two-area / sim"):  # fmt: skip
        t.add_column(col, justify="left" if col in ("job", "output") else "right")
    for r in summary.itertuples(index=False):
        t.add_row(
            r.job,
            f"{r.iteration_period_s:.3f}",
            r.output,
            f"{r.simulated_mhz:.3f}",
            f"{r.network_mhz:.3f}",
            _fmt(r.ratio, 3),
            _fmt(r.two_area_mhz, 3),
            _fmt(r.two_area_ratio, 2),
        )
    con.print(t)
    if worst is not None:
        strong = result.lines[result.lines["strong"]]
        far = strong.loc[strong["ratio"].sub(1).abs().idxmax()]
        con.print(
            f"Largest departure: {worst['ratio']:.3f} under the rule ({worst['job']}, "
            f"T {worst['iteration_period_s']:g} s, {worst['output']}); per line "
            f"{far['ratio']:.3f} (line {int(far['harmonic'])}, {far['job']}, "
            f"T {far['iteration_period_s']:g} s, {far['output']})"
        )


def _check_writable(path: str) -> None:
    """A file the command may write: its folder exists and it is not a folder."""
    from pathlib import Path

    target = Path(path)
    if target.is_dir() or not target.parent.is_dir():
        raise CaseError.single(path, "", "cannot write the case there (no such folder)")


def _write_validated_case(case: str, path: str, block: dict) -> None:
    """The case's own data with ``validation: block`` merged in, checked as a case, written to
    ``path`` (:func:`advisor.network.validate.write_validated_case`)."""
    from ..network.validate import write_validated_case

    write_validated_case(case, path, block)


def _write_validation(out: str, result, data: dict) -> None:
    """summary.csv, lines.csv, curves.csv, validation.json and .png into ``out`` (whole)."""
    from .. import plots
    from ..files import replaced_dir, write_csv
    from ..jsonable import jsonable
    from ..network.validate import VALIDATION_FILES

    title = f"{result.case_name}: ANDES simulation against the network and two-area screens"
    fig = plots.validation_figure(result, title=title)
    with replaced_dir(out, VALIDATION_FILES) as tmp:
        write_csv(result.summary, tmp / "summary.csv")
        write_csv(result.lines, tmp / "lines.csv")
        write_csv(result.curves, tmp / "curves.csv")
        (tmp / "validation.json").write_text(
            json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
        plots.save(fig, tmp / "validation.png")
