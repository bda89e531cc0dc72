"""``advisor verify``: a job's power trace against its declaration and the modes."""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from rich.table import Table

from .common import FormatOption, OptFormat, _console, _fmt, handles_bad_input


def _print_verify_table(result) -> None:
    con = _console()
    d = result.to_dict()
    colour = "green" if result.conforms and result.safe else "bold red"
    con.print(f"[bold]{result.job}[/]: [{colour}]{result.verdict}[/]")
    con.print(f"  declared in {result.case.name} ({result.case.source})", markup=False)
    con.print(f"  trace {result.trace.source}", markup=False)
    data, est = d["data"], d["estimate"]
    board = data["gpus_in_trace"]
    side = (
        f"board power of {board} GPU(s), × {data['scale_to_grid']:,.1f} to the job at the grid"
        if board
        else "grid-side power of the job"
    )
    con.print(
        f"  {data['samples']:,} samples over {data['duration_s']:.1f} s every "
        f"{data['sample_interval_s']:.3g} s; {side}"
    )
    if est["iteration_period_std_s"] is None or est["duty"] is None:
        con.print(
            f"  no periodic component; the power varies over {est['swing_w'] / 1e6:.3f} MW "
            "(2nd to 98th percentile)"
        )
    else:
        con.print(
            f"  T_iter {est['iteration_period_s']:.4f} ± {est['iteration_period_std_s']:.2g} s, "
            f"duty {est['duty']:.3f}, swing {est['swing_w'] / 1e6:.3f} MW, "
            f"{100 * est['jitter']:.2f} % of the variance off the lines"
        )
    for note in result.notes:
        con.print(f"  {note}", style="dim", markup=False)
    t = Table(title="Checks against the declared schedule", title_justify="left")
    for col in ("check", "result", "detail"):
        t.add_column(col, overflow="fold")
    for r in result.checks.itertuples(index=False):
        mark = "[green]pass[/]" if r.passed else "[bold red]FAIL[/]"
        t.add_row(r.check, mark if r.checked else "[dim]n/a[/]", r.detail)
    con.print(t)
    t = Table(title="Lines at the grid side (MW)", title_justify="left")
    for col in ("n", "f Hz", "measured", "± σ", "declared", "bound", "seen"):
        t.add_column(col, justify="right")
    for r in result.lines.itertuples(index=False):
        t.add_row(
            str(r.harmonic),
            f"{r.frequency_hz:.4f}",
            f"{r.amplitude_w / 1e6:.3f}",
            f"{r.amplitude_std_w / 1e6:.3f}",
            f"{r.declared_w / 1e6:.3f}",
            f"{r.bound_w / 1e6:.3f}",
            "yes" if r.seen else "[yellow]model[/]",
        )
    con.print(t)
    verdicts = {"safe": "[green]safe[/]", "unsafe": "[bold red]UNSAFE[/]"}
    for title, df, declared in (
        ("The job on its measured lines", result.modes, True),
        ("The fleet with the job's measured lines", result.fleet, False),
    ):
        t = Table(title=title, title_justify="left")
        cols = ["mode", "area", "Δf mHz", "Δf upper mHz"]
        cols += ["trace mHz", "lines mHz", "bound mHz", "declared mHz"] if declared else []
        cols += ["margin mHz", "verdict"]
        for col in cols:
            t.add_column(col, justify="left" if col in ("mode", "area", "verdict") else "right")
        for r in df.itertuples(index=False):
            row = [r.mode, r.area, f"{r.deviation_mhz:.3f}", f"{r.deviation_upper_mhz:.3f}"]
            if declared:
                row += [_fmt(r.deviation_trace_mhz, 3), f"{r.deviation_lines_mhz:.3f}"]
                row += [f"{r.deviation_bound_mhz:.3f}", f"{r.declared_deviation_mhz:.3f}"]
            row += [f"{r.margin_mhz:.3f}", verdicts.get(r.verdict, f"[yellow]{r.verdict}[/]")]
            t.add_row(*row)
        con.print(t)


@handles_bad_input
def verify_command(
    trace: Annotated[
        list[str],
        typer.Argument(
            metavar="TRACE",
            help="Power trace: plain CSV, nvidia-smi CSV, dcgmi dmon text or a Prometheus "
            "query_range JSON of dcgm-exporter (docs/trace-formats.md), or a packaged trace's "
            "name (advisor cases lists them); several files (the job's nodes) are summed on "
            "their common span of time.",
        ),
    ],
    case: Annotated[
        str, typer.Option("--case", metavar="CASE", help="Case file or packaged case name.")
    ],
    job: Annotated[str, typer.Option("--job", metavar="NAME", help="The job's name in the case.")],
    fmt: FormatOption = OptFormat.table,
    gpus_in_trace: Annotated[
        int | None,
        typer.Option(
            "--gpus-in-trace",
            metavar="GPUS",
            min=1,
            help="GPUs whose board power the trace sums (default: an nvidia-smi trace's own "
            "count; a plain trace is the job's grid-side power).",
        ),
    ] = None,
    period_tol: Annotated[
        float,
        typer.Option("--period-tol", metavar="SHARE", min=0.0, help="Relative period tolerance."),
    ] = 0.01,
    duty_tol: Annotated[
        float, typer.Option("--duty-tol", metavar="SHARE", min=0.0, help="Absolute duty tolerance.")
    ] = 0.05,
    amplitude_tol: Annotated[
        float,
        typer.Option(
            "--amplitude-tol", metavar="SHARE", min=0.0, help="Relative amplitude tolerance."
        ),
    ] = 0.02,
    meter_averaging: Annotated[
        float | None,
        typer.Option(
            "--meter-averaging",
            metavar="SECONDS",
            min=0.0,
            help="The meter's averaging window, s (default: 1 for nvidia-smi power.draw, "
            "0 for power.draw.instant and plain traces).",
        ),
    ] = None,
    time_column: Annotated[
        str | None,
        typer.Option(
            "--time-column",
            metavar="NAME",
            help="A plain CSV's time column (numbers: seconds; text: time stamps), where it is "
            "not time_s, time_seconds, timestamp, datetime or time.",
        ),
    ] = None,
    power_column: Annotated[
        str | None,
        typer.Option(
            "--power-column",
            metavar="NAME",
            help="A plain CSV's power column, where it is not power_w, power_watts, watts, "
            "power_kw or power_mw.",
        ),
    ] = None,
    unit: Annotated[
        str | None,
        typer.Option(
            "--unit",
            metavar="W|kW|MW",
            help="Unit of the power column, where its name does not say it.",
        ),
    ] = None,
    nvsmi_fields: Annotated[
        str | None,
        typer.Option(
            "--nvsmi-fields",
            metavar="FIELDS",
            help="The --query-gpu field list of an nvidia-smi CSV written with noheader "
            "(e.g. timestamp,index,power.draw.instant).",
        ),
    ] = None,
    dmon_interval: Annotated[
        float | None,
        typer.Option(
            "--dmon-interval",
            metavar="MS",
            help="The -d interval [ms] dcgmi dmon ran with (its output has no time stamps).",
        ),
    ] = None,
) -> None:
    """Verify a job's power trace: does it run as declared, and is it safe on its measured lines?

    Exit code 0 when it conforms and every row is safe, 1 otherwise, 2 when the input (or the
    data) cannot carry a verdict.
    """
    from ..meters import ReadOptions
    from ..verify import verify

    reading = ReadOptions(
        time_column=time_column,
        power_column=power_column,
        unit=unit,
        fields=None if nvsmi_fields is None else tuple(nvsmi_fields.split(",")),
        interval_ms=dmon_interval,
    )
    result = verify(
        trace if len(trace) > 1 else trace[0],
        case,
        job,
        gpus_in_trace=gpus_in_trace,
        period_tolerance=period_tol,
        duty_tolerance=duty_tol,
        amplitude_tolerance=amplitude_tol,
        meter_averaging_s=meter_averaging,
        reading=reading,
    )
    if fmt is OptFormat.json:
        sys.stdout.write(result.to_json() + "\n")
    else:
        _print_verify_table(result)
    if not (result.conforms and result.safe):
        raise typer.Exit(1)
