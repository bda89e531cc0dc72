"""``advisor simulate``: the exact time-domain run and its verdict."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from ..errors import CaseError
from .common import (
    DEFAULT_CASE,
    CaseArgument,
    FormatOption,
    OptFormat,
    _check_figure_path,
    _console,
    _fmt,
    _print_time_domain,
    handles_bad_input,
)


@handles_bad_input
def simulate_command(
    case: CaseArgument = DEFAULT_CASE,
    plan: Annotated[
        bool, typer.Option("--plan", help="Simulate the optimiser's plan, not the request.")
    ] = False,
    duration: Annotated[
        float | None,
        typer.Option("--duration", metavar="SECONDS", min=1.0, help="Simulated time, s."),
    ] = None,
    fmt: FormatOption = OptFormat.table,
    ramp: Annotated[
        float,
        typer.Option(
            "--ramp", metavar="SECONDS", min=0.0, help="Transition ramp of every edge, s."
        ),
    ] = 0.0,
    comm_power: Annotated[
        float | None,
        typer.Option(
            "--comm-power", metavar="W", min=0.0, help="Communication-phase board power, W per GPU."
        ),
    ] = None,
    soft_start: Annotated[
        float,
        typer.Option(
            "--soft-start", metavar="SECONDS", min=0.0, help="Ramp every job in over this many s."
        ),
    ] = 0.0,
    plot: Annotated[
        str,
        typer.Option(
            "--plot", metavar="FILE", help="Also draw the response (request and plan) to .png/.svg."
        ),
    ] = "",
) -> None:
    """Simulate the jobs' square waves exactly; peak deviation per mode and observed area."""
    from ..simulate import simulate

    if plot:
        _check_figure_path("--plot", plot)  # before the work
    try:
        result = simulate(
            case,
            duration_s=duration,
            plan=plan,
            ramp_s=ramp,
            comm_power_w=comm_power,
            soft_start_s=soft_start,
        )
    except ValueError as err:  # a ramp longer than a phase, no plan to simulate
        raise CaseError.single(str(case), "", str(err)) from None
    if plot:
        from .. import plots

        plots.save(plots.response(case, duration_s=result.duration_s, plan=plan), plot)
    if fmt is OptFormat.json:
        sys.stdout.write(json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n")
        return
    con = _console()
    con.print(
        f"[bold]{result.case.name}[/]  simulated {result.duration_s:g} s"
        + ("  (the optimiser's plan)" if plan else "")
        + (
            "  on the case's two-area modes (its network model: advisor validate)"
            if result.case.grid is not None
            else ""
        )
    )
    t = Table()
    cols = ("mode", "area", "peak mHz", "steady peak mHz", "steady bound mHz", "crossing s",
            "overshoot")  # fmt: skip
    for col in cols:
        t.add_column(col, justify="left" if col in ("mode", "area") else "right")
    for r in result.results.itertuples(index=False):
        t.add_row(
            Text(r.mode),
            Text(r.area),
            _fmt(r.peak_mhz, 2),
            _fmt(r.steady_peak_mhz, 2),
            _fmt(r.steady_bound_mhz, 2),
            _fmt(r.crossing_time_s, 2),
            _fmt(r.startup_overshoot, 3),
        )
    con.print(t)
    from ..simulate import time_domain_check

    what = "as planned" if plan else "as requested"
    _print_time_domain(con, what, time_domain_check(result).to_dict())
