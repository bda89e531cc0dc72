"""The ``advisor`` command: a thin layer over the library, one command per library function.

Bad input (a :class:`~advisor.errors.CaseError`) prints one message naming the file, the field and
the value, and exits with code 2, without a traceback.
"""

from __future__ import annotations

import enum
import functools
import io
import json
import math
import sys
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from . import __version__
from .errors import CaseError
from .screen import ScreenResult, screen

__all__ = ["app", "main"]

app = typer.Typer(
    name="advisor",
    help="Pre-dispatch resonance screening of AI training schedules against grid modes.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_BAD_INPUT = 2
DEFAULT_CASE = "ieee39"

F = TypeVar("F", bound=Callable[..., Any])


def _console(stderr: bool = False) -> Console:
    file = sys.stderr if stderr else sys.stdout
    width = None if file.isatty() else 200
    return Console(file=file, width=width, soft_wrap=False)


def handles_bad_input(func: F) -> F:
    """Turn the library's :class:`CaseError` into its message on stderr and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except CaseError as err:
            for line in str(err).splitlines():
                print(f"error: {line}", file=sys.stderr)
            raise typer.Exit(EXIT_BAD_INPUT) from None

    return wrapper  # type: ignore[return-value]


class Format(str, enum.Enum):
    table = "table"
    json = "json"
    csv = "csv"


class CsvTable(str, enum.Enum):
    jobs = "jobs"
    fleet = "fleet"


def _fmt(value: float, digits: int = 1, thousands: bool = False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:,.{digits}f}" if thousands else f"{value:.{digits}f}"


def _bands_text(bands: list[list[float]]) -> str:
    return ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in bands) or "—"


def _verdict_text(verdict: str) -> str:
    return "[green]safe[/]" if verdict == "safe" else "[bold red]UNSAFE[/]"


def _print_screen_table(result: ScreenResult) -> None:
    con = _console()
    case = result.case
    con.print(
        f"[bold]{case.name}[/]  ({case.source})  rule: [bold]{case.rule}[/], "
        f"{case.harmonics} harmonics, limit {case.max_deviation_mhz:g} mHz"
    )
    t = Table(title="Jobs, each alone at its requested schedule", title_justify="left")
    for col, justify in [
        ("job", "left"),
        ("mode", "left"),
        ("area", "left"),
        ("GPUs", "right"),
        ("T_iter s", "right"),
        ("duty", "right"),
        ("N* fund.", "right"),
        ("N* rule", "right"),
        ("N*_min", "right"),
        ("Δf mHz", "right"),
        ("verdict", "left"),
        ("danger bands s", "left"),
        ("t_cross s", "right"),
        ("tie MW", "right"),
    ]:
        t.add_column(col, justify=justify)
    for r in result.jobs.itertuples(index=False):
        t.add_row(
            r.job,
            r.mode,
            r.area,
            f"{r.n_gpu:,d}",
            _fmt(r.iteration_period_s, 3),
            _fmt(r.duty, 2),
            _fmt(r.n_star, 0, True),
            _fmt(r.n_star_harmonic, 0, True),
            _fmt(r.n_star_min, 0, True),
            _fmt(r.deviation_mhz, 2),
            _verdict_text(r.verdict),
            _bands_text(r.danger_bands),
            _fmt(r.crossing_time_s, 1),
            _fmt(r.tie_line_mw, 1),
        )
    con.print(t)
    f = Table(title="Fleet, all jobs together", title_justify="left")
    for col in ("mode", "area", "Δf mHz", "margin mHz", "verdict"):
        f.add_column(col, justify="left" if col in ("mode", "area", "verdict") else "right")
    for r in result.fleet.itertuples(index=False):
        f.add_row(
            r.mode,
            r.area,
            _fmt(r.deviation_mhz, 2),
            _fmt(r.margin_mhz, 2),
            _verdict_text(r.verdict),
        )
    con.print(f)


def _csv(result: ScreenResult, which: CsvTable) -> str:
    df = (result.jobs if which is CsvTable.jobs else result.fleet).copy()
    if "danger_bands" in df:
        df["danger_bands"] = df["danger_bands"].map(json.dumps)
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.10g")
    return buf.getvalue()


@app.command("screen")
@handles_bad_input
def screen_command(
    case: Annotated[
        str, typer.Argument(help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_CASE,
    fmt: Annotated[Format, typer.Option("--format", "-f", help="Output format.")] = Format.table,
    table: Annotated[
        CsvTable, typer.Option("--table", help="Which table --format csv prints.")
    ] = CsvTable.jobs,
    check: Annotated[
        bool, typer.Option("--check", help="Exit with code 1 when any row is unsafe.")
    ] = False,
) -> None:
    """Screen every job against every mode at every observed area, and the fleet together."""
    result = screen(case)
    if fmt is Format.json:
        sys.stdout.write(result.to_json() + "\n")
    elif fmt is Format.csv:
        sys.stdout.write(_csv(result, table))
    else:
        _print_screen_table(result)
    if check and not result.safe:
        raise typer.Exit(1)


@app.command("cases")
def cases_command() -> None:
    """List the packaged cases."""
    from .case import packaged_cases

    for name, path in packaged_cases().items():
        print(f"{name}\t{path}")


def _version(value: bool) -> None:
    if value:
        print(f"advisor {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    """Pre-dispatch resonance screening of AI training schedules against grid modes."""


def main() -> None:
    """Entry point of the ``advisor`` command."""
    app()
