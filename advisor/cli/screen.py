"""``advisor screen``: the job and fleet tables of a screen, its CSV tables."""

from __future__ import annotations

import enum
import io
import json
import math
import sys
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from ..errors import CaseError
from .common import (
    DEFAULT_CASE,
    CaseArgument,
    Format,
    MarginShareOption,
    _console,
    _fmt,
    _print_capacity_table,
    _print_wide_table,
    _range_text,
    _whole_gpus,
    handles_bad_input,
)

if TYPE_CHECKING:
    from ..screen import ScreenResult


class CsvTable(str, enum.Enum):
    jobs = "jobs"
    fleet = "fleet"
    capacity = "capacity"


def _edge_digits(lo: float, hi: float) -> int:
    """Enough decimals that a band's two edges read apart (3 at least)."""
    width = hi - lo
    return 3 if width >= 0.01 else min(9, 3 + math.ceil(-math.log10(max(width, 1e-9)) - 2))


def _bands_text(bands: list[list[float]], scan: tuple[float, float]) -> str:
    parts = []
    for lo, hi in bands:
        d = _edge_digits(lo, hi)
        left = "*" if lo <= scan[0] else ""
        right = "*" if hi >= scan[1] else ""
        parts.append(f"[{left}{lo:.{d}f}, {hi:.{d}f}{right}]")
    return ", ".join(parts) or "—"


def _verdict_text(verdict: str) -> str:
    return "[green]safe[/]" if verdict == "safe" else "[bold red]UNSAFE[/]"


#: Job-table columns: header, justification; numbers never wrap, names and bands fold.
_JOB_TABLE = [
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
]


def _print_screen_table(result: ScreenResult, show_all: bool) -> None:
    con = _console()
    case = result.case
    scan = result.scan_periods_s
    con.print(
        f"[bold]{case.name}[/]  ({case.source})  rule: [bold]{case.rule}[/], "
        f"{case.harmonics} harmonics, limit {case.max_deviation_mhz:g} mHz, "
        f"periods scanned {scan[0]:g}-{scan[1]:g} s"
    )
    kept = result.fleet["margin_kept_mhz"]
    margined = bool((kept > 0).any())
    if margined:
        con.print(
            f"planning margin kept below the limit: {_range_text(kept)} mHz; every verdict is "
            "against the limit less the margin (margin mHz: what is left).",
            markup=False,
        )
    for note in result.notes:
        con.print(f"note: {note}", style="dim", markup=False)
    jobs = result.jobs
    reaches = jobs["deviation_mhz"] > 0
    hidden = int((~reaches).sum())
    if not show_all:
        jobs = jobs[reaches]
    open_band = False
    cells = []
    for r in jobs.itertuples(index=False):
        bands = _bands_text(r.danger_bands, scan)
        open_band |= "*" in bands
        cells.append(
            [
                Text(r.job),
                Text(r.mode),
                Text(r.area),
                f"{r.n_gpu:,d}",
                _fmt(r.iteration_period_s, 3),
                _fmt(r.duty, 2),
                _whole_gpus(r.n_star),
                _whole_gpus(r.n_star_harmonic),
                _whole_gpus(r.n_star_min),
                _fmt(r.deviation_mhz, 2),
                *((_fmt(r.margin_kept_mhz, 2), _fmt(r.margin_mhz, 2)) if margined else ()),
                _verdict_text(r.verdict),
                bands,
                _fmt(r.crossing_time_s, 1),
                _fmt(r.tie_line_mw, 1),
            ]
        )
    layout = _JOB_TABLE
    if margined:  # the margin kept and left beside the deviation
        at = [c for c, _ in _JOB_TABLE].index("Δf mHz") + 1
        layout = [*_JOB_TABLE[:at], ("kept mHz", "right"), ("margin mHz", "right")]
        layout += _JOB_TABLE[at:]
    _print_wide_table(con, "Jobs, each alone at its requested schedule", layout, cells)
    notes = []
    if hidden and not show_all:
        notes.append(
            f"{hidden} rows where the job does not reach the mode at that area (0 mHz) "
            "are hidden; --all shows them."
        )
    if open_band:
        notes.append(
            f"* the band runs to the end of the periods scanned ({scan[0]:g}-{scan[1]:g} s)."
        )
    for note in notes:
        con.print(note, style="dim")
    f = Table(title="Fleet, all jobs together", title_justify="left")
    cols = ("mode", "area", "Δf mHz", *(("kept mHz",) if margined else ()), "margin mHz")
    for col in (*cols, "verdict"):
        number = col not in ("mode", "area", "verdict")
        f.add_column(col, justify="right" if number else "left", no_wrap=number, overflow="fold")
    for r in result.fleet.itertuples(index=False):
        f.add_row(
            r.mode,
            r.area,
            _fmt(r.deviation_mhz, 2),
            *((_fmt(r.margin_kept_mhz, 2),) if margined else ()),
            _fmt(r.margin_mhz, 2),
            _verdict_text(r.verdict),
        )
    con.print(f)
    if result.capacity is not None:
        _print_capacity_table(con, "Sites, capacity use as requested", result.capacity)
        _print_capacity_note(con, result.capacity)
    bad_jobs = result.jobs[result.jobs["verdict"] != "safe"]
    bad_fleet = result.fleet[result.fleet["verdict"] != "safe"]
    if bad_jobs.empty and bad_fleet.empty:
        con.print("[green]Every job and the fleet are within the limit on every mode and area.[/]")
        con.print(
            "This is the steady state: a job started from rest can overshoot it for a while "
            "(most just outside a danger band); advisor simulate checks the start and names "
            "the soft start that avoids an overshoot.",
            style="dim",
        )
        return
    con.print(
        f"[bold red]UNSAFE[/]: {len(bad_jobs)} of {len(result.jobs)} job rows, "
        f"{len(bad_fleet)} of {len(result.fleet)} fleet rows."
    )
    for r in bad_jobs.itertuples(index=False):
        con.print(
            f"  {r.job} on {r.mode} at {r.area}: {r.deviation_mhz:.2f} mHz at {r.n_gpu:,d} GPUs; "
            f"N* rule {_whole_gpus(r.n_star_harmonic)}; "
            f"outside {_bands_text(r.danger_bands, scan)} s"
        )
    for r in bad_fleet.itertuples(index=False):
        con.print(f"  fleet on {r.mode} at {r.area}: {r.deviation_mhz:.2f} mHz")


def _print_capacity_note(con: Console, rows: list[dict[str, Any]]) -> None:
    """The sites over a capacity (reported, not refused), and what capacity is."""
    from ..screen import CAPACITY_NOTE

    for r in rows:
        if r["within"]:
            continue
        over = []
        if r["gpu_share"] is not None and r["gpu_share"] > 1:
            over.append(f"{r['gpus']:,d} GPUs of {r['capacity_gpus']:,d}")
        if r["mw_share"] is not None and r["mw_share"] > 1:
            over.append(f"{r['peak_mw']:,.1f} MW of {r['capacity_mw']:,.1f}")
        con.print(f"[bold yellow]OVER CAPACITY[/]: {escape(r['site'])} asks {' and '.join(over)}.")
    con.print(f"Sites: {CAPACITY_NOTE}.", style="dim", markup=False)


def _csv(result: ScreenResult, which: CsvTable) -> str:
    if which is CsvTable.capacity:
        if result.capacity is None:
            raise CaseError.single(
                "--table", "", "no site of the case has a capacity (schema v2)", which.value
            )
        import pandas as pd

        df = pd.DataFrame(result.capacity)
    else:
        df = (result.jobs if which is CsvTable.jobs else result.fleet).copy()
    if "danger_bands" in df:
        df["danger_bands"] = df["danger_bands"].map(json.dumps)
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.10g")
    return buf.getvalue()


@handles_bad_input
def screen_command(
    case: CaseArgument = DEFAULT_CASE,
    fmt: Annotated[
        Format, typer.Option("--format", "-f", metavar="[table|json|csv]", help="Output format.")
    ] = Format.table,
    table: Annotated[
        CsvTable | None,
        typer.Option(
            "--table",
            metavar="[jobs|fleet|capacity]",
            help="With --format csv: which table to print (default jobs; capacity: each "
            "site's use of its capacities, when a site has one).",
        ),
    ] = None,
    check: Annotated[
        bool, typer.Option("--check", help="Exit with code 1 when any row is unsafe.")
    ] = False,
    show_all: Annotated[
        bool, typer.Option("--all", help="Table: also the rows where a job does not reach a mode.")
    ] = False,
    two_area: Annotated[
        bool,
        typer.Option(
            "--two-area", help="With a network grid in the case: screen on the two-area modes."
        ),
    ] = False,
    margin_share: MarginShareOption = None,
) -> None:
    """Screen every job against every mode at every observed area, and the fleet together.

    A case whose grid is a network model (grid: model: network) is screened on the network's
    own frequency response; with --two-area on the case's areas and modes instead. The network
    model needs the optional extra (ANDES):

    \b
      pip install 'advisor[network]'
    """
    from ..case import load_case

    if table is not None and fmt is not Format.csv:
        raise CaseError.single("--table", "", "applies to --format csv only", table.value)
    from ..margin import with_margin_share
    from ..screen import screen_case

    result = screen_case(with_margin_share(load_case(case), margin_share), two_area)
    if fmt is Format.json:
        sys.stdout.write(result.to_json() + "\n")
    elif fmt is Format.csv:
        sys.stdout.write(_csv(result, table or CsvTable.jobs))
    else:
        _print_screen_table(result, show_all)
    if check and not result.safe:
        raise typer.Exit(1)
