"""The ``advisor`` command: a thin layer over the library, one command per library function.

Bad input (a :class:`~advisor.errors.CaseError`) prints one message naming the file, the field and
the value, and exits with code 2, without a traceback.
"""

from __future__ import annotations

import contextlib
import enum
import functools
import inspect
import io
import json
import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from . import __version__
from .errors import CaseError

if TYPE_CHECKING:
    from .screen import ScreenResult

# Each command imports what it runs when it runs it: the optimiser (cvxpy and its solvers),
# matplotlib, dask and ANDES cost seconds to import, which --help and the commands that do not
# use them should not wait for (tests/test_startup.py, benchmarks/bench_startup.py).

__all__ = ["app", "main"]


class _Command(typer.core.TyperCommand):
    """A command whose help reads as plain text in a terminal.

    In the list of commands its whole first paragraph shows (click cuts it at the first full stop,
    "Fig." included, or at 45 characters); an argument shows its name, not its type, and in the
    usage line a required one shows bare (typer writes {CASE}), an optional one in brackets.
    """

    def get_short_help_str(self, limit: int = 45) -> str:
        first = inspect.cleandoc(self.help or "").split("\n\n")[0]
        return " ".join(first.split())

    def collect_usage_pieces(self, ctx: typer.Context) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if param.param_type_name == "argument":
                name = param.metavar or param.name.upper()
                pieces.append(name if param.required else f"[{name}]")
        return pieces

    def format_options(self, ctx: typer.Context, formatter: Any) -> None:
        args, opts = [], []
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is None:
                continue
            if param.param_type_name == "argument":
                args.append((param.metavar or param.name.upper(), record[1]))
            else:
                opts.append(record)
        for title, rows in (("Arguments", args), ("Options", opts)):
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)


app = typer.Typer(
    name="advisor",
    help="Pre-dispatch resonance screening of AI training schedules against grid modes.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain click help: rich's markup took "[network]" in "pip install 'advisor[network]'" for a
    # style tag and dropped it, and kept the docstrings' line ends (tests/test_cli_help.py)
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)

EXIT_BAD_INPUT = 2
DEFAULT_CASE = "ieee39"

F = TypeVar("F", bound=Callable[..., Any])


def _console(stderr: bool = False) -> Console:
    """A console on stdout (or stderr): the terminal's width, or where the output is not a
    terminal, ``COLUMNS`` if set, else 200 columns."""
    import os

    file = sys.stderr if stderr else sys.stdout
    width = None
    if not file.isatty():
        columns = os.environ.get("COLUMNS", "")
        width = int(columns) if columns.isdigit() and int(columns) >= 40 else 200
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
    capacity = "capacity"


def _fmt(value: float, digits: int = 1, thousands: bool = False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:,.{digits}f}" if thousands else f"{value:.{digits}f}"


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


#: A job table wider than the terminal is printed in parts, each repeating the row's names.
_ROW_NAMES = ("job", "mode", "area")
#: The narrowest a column of names may be made before it folds [characters].
NAME_COLUMN_MIN = 12


def _plain_len(cell: Any) -> int:
    text = cell.plain if isinstance(cell, Text) else Text.from_markup(str(cell)).plain
    return max((len(line) for line in text.splitlines()), default=0)


def _table_of(title: str, columns: list, cells: list[list], keep) -> Table:
    """A table of the ``keep`` columns: numbers never cut (a column as wide as its widest
    number), names and bands folded, but never narrower than :data:`NAME_COLUMN_MIN`."""
    t = Table(title=title, title_justify="left")
    chosen = [i for i, (col, _) in enumerate(columns) if col in keep]
    for i in chosen:
        col, justify = columns[i]
        widest = max([len(col)] + [_plain_len(row[i]) for row in cells])
        number = justify == "right"
        t.add_column(
            col,
            justify=justify,
            no_wrap=number,
            overflow="fold",
            min_width=widest if number else min(widest, NAME_COLUMN_MIN),
        )
    for row in cells:
        t.add_row(*(row[i] for i in chosen))
    return t


def _print_wide_table(con: Console, title: str, columns: list, cells: list[list]) -> None:
    """``cells`` as one table where the terminal holds it, else in as few parts as hold, each
    with the row's names (:data:`_ROW_NAMES`) and the next columns in order that fit beside
    them (a column that fits nowhere gets a part of its own and folds)."""
    from rich.measure import Measurement

    unbounded = con.options.update(max_width=100_000)  # the width it needs, not the one it has

    def fits(keep) -> bool:
        table = _table_of(title, columns, cells, keep)
        return Measurement.get(con, unbounded, table).maximum <= con.width

    names = [col for col, _ in columns]
    if fits(names):
        con.print(_table_of(title, columns, cells, names))
        return
    keys = [c for c in names if c in _ROW_NAMES]
    rest = [c for c in names if c not in _ROW_NAMES]
    parts: list[list[str]] = []
    while rest:
        part = [rest.pop(0)]
        while rest and fits(keys + part + rest[:1]):
            part.append(rest.pop(0))
        parts.append(part)
    for k, part in enumerate(parts, start=1):
        con.print(_table_of(f"{title} ({k} of {len(parts)})", columns, cells, keys + part))


def _range_text(values_mhz) -> str:
    """Margins as text: one value, or the least and the most [mHz]."""
    lo, hi = float(min(values_mhz)), float(max(values_mhz))
    return f"{lo:.3g}" if math.isclose(lo, hi, rel_tol=1e-9) else f"{lo:.3g}-{hi:.3g}"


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


def _print_capacity_table(con: Console, title: str, rows: list[dict[str, Any]]) -> None:
    """Each site's GPUs and grid-side peak MW against its capacities
    (:func:`advisor.optimizer.placement.capacity_use` rows)."""
    from .screen import use_text

    t = Table(title=title, title_justify="left")
    t.add_column("site")
    t.add_column("GPUs", justify="right")
    t.add_column("peak MW (with base load)", justify="right")
    t.add_column("within")
    for r in rows:
        t.add_row(
            Text(r["site"]),
            use_text(r["gpus"], r["capacity_gpus"], r["gpu_share"], "GPUs"),
            use_text(r["peak_mw"], r["capacity_mw"], r["mw_share"], "MW"),
            "yes" if r["within"] else "[bold yellow]NO[/]",
        )
    con.print(t)


def _print_capacity_note(con: Console, rows: list[dict[str, Any]]) -> None:
    """The sites over a capacity (reported, not refused), and what capacity is."""
    from .screen import CAPACITY_NOTE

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


def _whole_gpus(value: float) -> str:
    """A size limit as whole GPUs: the floor, the largest whole cluster within it ("—" when
    there is no bound). The JSON keeps the real number."""
    if value is None or not math.isfinite(value):
        return "—"
    return f"{math.floor(value):,d}"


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


#: ``--margin-share`` of screen, optimize and sweep (:func:`advisor.margin.with_margin_share`).
MarginShareOption = Annotated[
    float | None,
    typer.Option(
        "--margin-share",
        metavar="SHARE",
        help="Planning margin kept below the limit on every mode, a share of the limit in "
        "[0, 1) (e.g. 0.1), in place of the case's margins; a validated model error in the "
        "case still raises it.",
    ),
]


@app.command("screen")
@handles_bad_input
def screen_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_CASE,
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
    from .case import load_case

    if table is not None and fmt is not Format.csv:
        raise CaseError.single("--table", "", "applies to --format csv only", table.value)
    from .margin import with_margin_share

    loaded = with_margin_share(load_case(case), margin_share)
    if loaded.grid is not None and not two_area:
        from .network.screen import network_screen

        result = network_screen(loaded)
    else:
        from .screen import screen

        result = screen(loaded)
    if fmt is Format.json:
        sys.stdout.write(result.to_json() + "\n")
    elif fmt is Format.csv:
        sys.stdout.write(_csv(result, table or CsvTable.jobs))
    else:
        _print_screen_table(result, show_all)
    if check and not result.safe:
        raise typer.Exit(1)


class OptFormat(str, enum.Enum):
    table = "table"
    json = "json"


EXIT_INFEASIBLE = 1
EXIT_FAILED = 3
DEFAULT_FLEET = "fleet"


def _windows_text(windows: list[list[float]]) -> str:
    return ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in windows) or "none"


def _site_text(site: str, requested: str) -> Text:
    """A planned site, with the requested one where the plan moved the job."""
    return Text(site if site == requested else f"{site} (asked {requested})")


def _print_optimize_table(result) -> None:
    from .remedies import priced

    con = _console()
    case = result.case
    con.print(f"[bold]{case.name}[/]  ({case.source})  rule: [bold]{case.rule}[/]")
    colour = {"optimal": "green", "feasible": "yellow"}.get(result.status, "bold red")
    head = f"status: [{colour}]{result.status}[/]"
    if result.objective is not None:
        head += f"   objective {result.objective:,.1f}"
        head += f" (request {result.requested_objective:,.1f})"
    if result.upper_bound is not None:
        head += f"   upper bound {result.upper_bound:,.1f}   gap {100 * result.gap:.3f} %"
    head += f"   {result.solve_seconds:.2f} s"
    con.print(head)
    reason = result.status_reason()
    if reason:
        con.print(f"  {reason}", style="yellow", markup=False)
    for note in result.notes:
        con.print(f"  {note}", style="dim", markup=False)
    if result.time_domain:
        _print_time_domain(con, "as planned", result.time_domain)
        stops = result.time_domain.get("stops") or []
        if stops:  # each job stopping at once in steady state, beside the start-up
            words = ", ".join(f"{x['job']} {x['bound_mhz']:.2f}" for x in stops)
            over = any(x["exceeds"] for x in stops)
            con.print(
                f"  stops at once (most after, mHz): {words}"
                + (" - over the limit" if over else ""),
                style="bold red" if over else "dim",
                markup=False,
            )
    kept = [r["margin_kept_mhz"] for r in result.margins]
    if any(k > 0 for k in kept):
        con.print(
            f"planning margin kept below the limit of {case.max_deviation_mhz:g} mHz: "
            f"{_range_text(kept)} mHz; least margin left beyond it "
            f"{result.least_margin_mhz:.3f} mHz",
            markup=False,
        )
    if not result.plan.empty:
        t = Table(title="Plan", title_justify="left")
        for col in ("job", "site", "GPUs", "of", "T_iter s", "duty", "θ", "steps", "changed"):
            t.add_column(col, justify="left" if col in ("job", "site", "changed") else "right")
        for r in result.plan.itertuples(index=False):
            steps = "—" if r.steps is None or r.steps != r.steps else f"{int(r.steps)}"
            t.add_row(
                Text(r.job),
                _site_text(r.site, r.requested_site),
                f"{r.n_gpu:,d}",
                f"{r.requested_gpus:,d}",
                f"{r.iteration_period_s:.3f}",
                f"{r.duty:.2f}",
                f"{r.throughput:.3f}",
                steps,
                "[yellow]yes[/]" if r.changed else "no",
            )
        con.print(t)
        capped = result.capped_throughput_note()
        if capped:
            con.print(f"  {capped}.", style="dim", markup=False)
        from .report import planned_capacity

        use = planned_capacity(result)
        if use is not None:
            _print_capacity_table(con, "Sites, capacity use as planned", use)
    costs = case.costs if priced(case.costs) else None
    if not result.instructions.empty:
        title = (
            f"Instructions ranked by cost per day ({costs.currency}); ★ = what the plan asks "
            "(its change, and a soft start where its start from rest overshoots)"
            if costs
            else "Instructions (first what the plan asks: its change, and a soft start where "
            "its start from rest overshoots; then alternatives, hardware last: no costs in "
            "the case)"
        )
        t = Table(title=title, title_justify="left")
        cols = ["job", "rank", "action", "detail", "throughput", "margin mHz", "binding"]
        cols += [f"{costs.currency}/day"] if costs else []
        right = {"rank", "throughput", "margin mHz", *(cols[7:] if costs else [])}
        for col in cols:
            t.add_column(col, justify="right" if col in right else "left", overflow="fold")
        for r in result.instructions.itertuples(index=False):
            row = [
                Text(r.job),
                f"{r.rank}{' ★' if r.recommended and costs else ''}",
                Text(r.action),
                Text(r.detail),
                f"{100 * r.throughput_change:+.1f} %",
                _fmt(r.margin_mhz, 3),
                Text(r.binding),
            ]
            if costs:
                row.append(_fmt(r.cost_per_day, 0, thousands=True))
            t.add_row(*row)
        con.print(t)
    rem = result.remedies
    if rem and not rem.get("request_safe", True):
        cur = rem.get("currency")
        t = Table(
            title="Hardware alternatives for the whole request (no schedule changed)",
            title_justify="left",
        )
        for col in ("remedy", "job", "what", *([f"{cur}/day"] if cur else [])):
            t.add_column(col, overflow="fold", justify="right" if col.endswith("/day") else "left")
        from .smoothing import describe

        fl = rem["floors"]
        for r in fl["jobs"]:
            row = [
                "power floor",
                r["job"],
                f"floor at {r['floor_w']:,.0f} W per GPU (idle {r['idle_w']:,.0f} W): "
                f"+{r['extra_mwh_per_day']:,.1f} MWh/day; {describe(r['power_smoothing'])}",
            ]
            t.add_row(*row, *([_fmt(r["cost_per_day"], 0, thousands=True)] if cur else []))
        for r in rem["storage"]["jobs"]:
            lines = ", ".join(map(str, r["lines"]))
            row = [
                "storage",
                r["job"],
                f"at {r['site']}: {r['storage_mw']:,.2f} MW, {r['storage_kwh']:,.2f} kWh per "
                f"cycle (lines {lines}); losses {r['loss_mwh_per_day']:,.1f} MWh/day",
            ]
            t.add_row(*row, *([_fmt(r["cost_per_day"], 0, thousands=True)] if cur else []))
        con.print(t)
        con.print(
            f"  floors in all: +{fl['extra_mwh_per_day']:,.1f} MWh/day ({fl['status']}, binding "
            f"{fl['binding']}); storage in all: {rem['storage']['storage_mw']:,.2f} MW "
            f"({rem['storage']['status']})",
            style="dim",
        )
    if result.windows:
        t = Table(
            title="Safe windows of T_iter (s) given the rest of the plan", title_justify="left"
        )
        t.add_column("job")
        t.add_column("windows", overflow="fold")
        for job, windows in result.windows.items():
            t.add_row(Text(job), _windows_text(windows))
        con.print(t)
    if result.diagnosis:
        d = result.diagnosis
        con.print(d.get("message", ""), style="bold red", markup=False)
        for b in d.get("binding", []):
            if "capacity" in b:  # a site's capacity (advisor.optimizer.diagnosis)
                jobs = ", ".join(f"{x['job']} {x['needs']:,.1f} {b['unit']}" for x in b["jobs"][:5])
                con.print(f"  {b['detail']}; at min_gpus: {jobs}", markup=False)
                continue
            jobs = ", ".join(f"{x['job']} {x['deviation_mhz']:.2f} mHz" for x in b["jobs"][:5])
            con.print(
                f"  {b['mode']} at {b['area']}: +{b['excess_mhz']:.2f} mHz over the "
                f"limit; at min_gpus: {jobs}",
                markup=False,
            )
        for c in d.get("changes", []):
            con.print(f"  fix: {c['detail']}", markup=False)


def _print_time_domain(con: Console, what: str, check: dict[str, Any]) -> None:
    """The time-domain verdict (:func:`advisor.simulate.time_domain_check`, JSON form), red
    where the run exceeds the limit."""
    if check["exceeds"]:
        con.print(f"[bold red]TIME DOMAIN[/]: {escape(what)}, {escape(check['sentence'])}.")
    else:
        con.print(f"time domain: {what}, {check['sentence']}.", style="dim", markup=False)


@app.command("optimize")
@handles_bad_input
def optimize_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_FLEET,
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
    time_limit: Annotated[
        float | None,
        typer.Option(
            "--time-limit",
            metavar="SECONDS",
            min=0.0,
            help="Time limit of the mixed-integer solve, s.",
        ),
    ] = None,
    gap: Annotated[
        float | None,
        typer.Option(
            "--gap",
            metavar="SHARE",
            min=0.0,
            max=0.999,
            help="Stop at a plan proven within this relative gap of the bound (e.g. 0.001); "
            "the default, 1e-7, is the optimum.",
        ),
    ] = None,
    two_area: Annotated[
        bool,
        typer.Option(
            "--two-area", help="On a network grid case, plan on its areas and modes instead."
        ),
    ] = False,
    negotiate: Annotated[
        bool,
        typer.Option(
            "--negotiate",
            help="Also what to negotiate: each job's flexibility worth, and the cost of "
            "forcing each site and schedule the plan does not use.",
        ),
    ] = False,
    scenarios: Annotated[
        str | None,
        typer.Option(
            "--scenarios",
            metavar="FILE",
            help="One plan safe in every hour of a scenario table (CSV or Parquet, as for "
            "sweep), besides the case's own modes.",
        ),
    ] = None,
    share: Annotated[
        float | None,
        typer.Option(
            "--share",
            metavar="Q",
            min=1e-9,
            max=1.0,
            help="With --scenarios: safe in at least this share of the listed hours (e.g. "
            "0.99), with a proven bound.",
        ),
    ] = None,
    startup: Annotated[
        bool,
        typer.Option(
            "--startup",
            help="Also bound the start-up from rest within the limit (every job at full swing, "
            "whatever its phase and start time; two-area modes).",
        ),
    ] = False,
    margin_share: MarginShareOption = None,
) -> None:
    """Plan the fleet: sites, schedules and sizes with the most throughput within every mode's
    limit and every site's capacity.

    Exit code 0 with a plan, 1 when no plan fits (infeasible), 2 on bad input, 3 when the
    solvers fail.
    """
    from .margin import with_margin_share
    from .optimizer import optimize

    loaded = case
    if margin_share is not None:
        from .case import load_case

        loaded = with_margin_share(load_case(case), margin_share)
    if scenarios is not None:
        from .case import load_case
        from .optimizer.robust import optimize_robust
        from .scenarios import read_scenarios

        loaded = load_case(loaded)
        if negotiate or two_area or startup:
            which = "--negotiate" if negotiate else "--two-area" if two_area else "--startup"
            raise CaseError.single(which, "", "does not apply with --scenarios", True)
        result = optimize_robust(
            loaded, read_scenarios(scenarios, loaded), time_limit_s=time_limit, gap=gap,
            share=share,
        )  # fmt: skip
    else:
        if share is not None:
            raise CaseError.single("--share", "", "needs --scenarios (a share of its hours)", share)
        result = optimize(
            loaded,
            time_limit_s=time_limit,
            two_area=two_area,
            negotiate=negotiate,
            gap=gap,
            startup=startup,
        )
    if fmt is OptFormat.json:
        sys.stdout.write(json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n")
    else:
        _print_optimize_table(result)
        if result.negotiation is not None:
            _print_negotiation(result.negotiation, result.case)
    if result.status == "infeasible":
        raise typer.Exit(EXIT_INFEASIBLE)
    if result.status == "failed":
        raise typer.Exit(EXIT_FAILED)


def _print_negotiation(table: dict, case) -> None:
    """The negotiation table: per job, what forcing each choice would cost the fleet."""
    con = _console()
    currency = case.costs.currency if case.costs is not None else ""
    t = Table(
        title=f"What to negotiate (plan value {table['plan_value']:,.1f}; each forced solve "
        f"within {table['node_limit']} nodes, {table['proven']} of {table['solves']} proven)",
        title_justify="left",
    )
    for col in ("job", "forced", "cost at least", "at most", "share", f"{currency}/day", "status"):
        t.add_column(col, justify="left" if col in ("job", "forced", "status") else "right")
    for r in table["rows"]:

        def num(v, fmt=",.1f"):
            return "—" if v is None else format(v, fmt)

        t.add_row(
            Text(r["job"]),
            Text(r["choice"] if r["status"] != "infeasible" else r["choice"] + " (cannot be)"),
            num(r["cost_low"]),
            num(r["cost_high"]),
            "—" if r["cost_share_low"] is None else f"{100 * r['cost_share_low']:.2f} %",
            num(r["cost_per_day_low"], ",.0f"),
            r["status"],
        )
    con.print(t)


@app.command("simulate")
@handles_bad_input
def simulate_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_CASE,
    plan: Annotated[
        bool, typer.Option("--plan", help="Simulate the optimiser's plan, not the request.")
    ] = False,
    duration: Annotated[
        float | None,
        typer.Option("--duration", metavar="SECONDS", min=1.0, help="Simulated time, s."),
    ] = None,
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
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
    from .simulate import simulate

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
        from . import plots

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
    from .simulate import time_domain_check

    what = "as planned" if plan else "as requested"
    _print_time_domain(con, what, time_domain_check(result).to_dict())


class PlotKind(str, enum.Enum):
    map = "map"
    floor = "floor"
    response = "response"


@app.command("plot")
@handles_bad_input
def plot_command(
    kind: Annotated[PlotKind, typer.Argument(metavar="KIND", help="map, floor or response.")],
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_CASE,
    out: Annotated[
        str, typer.Option("--out", "-o", metavar="FILE", help="Figure file, .png or .svg.")
    ] = "",
    plan: Annotated[
        bool, typer.Option("--plan", help="map: mark the optimiser's plan too.")
    ] = False,
) -> None:
    """Draw the resonance map (Fig. 3), the floor chart (Fig. 5) or the response (Fig. 4)."""

    from . import plots

    _check_figure_path("--out", out)
    if kind is PlotKind.map:
        from .optimizer import optimize

        fig = plots.resonance_map(case, plan=optimize(case) if plan else None)
    elif kind is PlotKind.floor:
        fig = plots.floor_chart(case)
    else:
        fig = plots.response(case)
    print(plots.save(fig, out))


def _check_figure_path(flag: str, out: str) -> None:
    """A figure file to write: ending .png or .svg, in a folder that exists (before any work)."""
    from pathlib import Path

    if not out or Path(out).suffix.lower() not in (".png", ".svg"):
        raise CaseError.single(flag, "", "give the figure file, ending .png or .svg", out)
    folder = Path(out).parent
    if not folder.is_dir():
        raise CaseError.single(flag, "", "no such folder to write into", str(folder))


@app.command("report")
@handles_bad_input
def report_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ] = DEFAULT_CASE,
    out: Annotated[
        str, typer.Option("--out", "-o", metavar="DIR", help="Folder to write (replaced whole).")
    ] = "",
    plan: Annotated[
        bool, typer.Option("--plan", help="Include the optimiser's plan and instructions.")
    ] = False,
    negotiate: Annotated[
        bool,
        typer.Option(
            "--negotiate", help="With --plan: also what forcing each choice would cost the fleet."
        ),
    ] = False,
    scenarios: Annotated[
        str | None,
        typer.Option(
            "--scenarios",
            metavar="FILE",
            help="With --plan: the plan safe in every hour of this scenario table, and its "
            "margin's distribution over the hours.",
        ),
    ] = None,
) -> None:
    """Write a compliance report: report.html (self-contained), report.json, CSV tables."""
    from .report import report

    if not out:
        raise CaseError.single("--out", "", "give the folder to write the report into")
    if negotiate and not plan:
        raise CaseError.single("--negotiate", "", "needs --plan (it negotiates over the plan)")
    table = None
    if scenarios is not None:
        from .case import load_case
        from .scenarios import read_scenarios

        if not plan or negotiate:
            why = "needs --plan" if not plan else "does not apply with --negotiate"
            raise CaseError.single("--scenarios", "", why, scenarios)
        table = read_scenarios(scenarios, load_case(case))
    print(report(case, out, plan=plan, negotiate=negotiate, scenarios=table,
                 scenarios_file=scenarios))  # fmt: skip


@app.command("synth")
@handles_bad_input
def synth_command(
    out: Annotated[
        str, typer.Argument(metavar="FILE", help="CSV file to write (time_s, power_mw).")
    ],
    period: Annotated[
        float, typer.Option("--period", metavar="SECONDS", min=0.01, help="Iteration period, s.")
    ] = 2.4,
    duty: Annotated[
        float, typer.Option("--duty", metavar="SHARE", min=0.01, max=0.99, help="Compute duty.")
    ] = 0.8,
    swing: Annotated[
        float, typer.Option("--swing", metavar="MW", min=0.0, help="Swing, MW.")
    ] = 66.7,
    floor: Annotated[
        float, typer.Option("--floor", metavar="MW", min=0.0, help="Idle floor, MW.")
    ] = 11.1,
    duration: Annotated[
        float, typer.Option("--duration", metavar="SECONDS", min=1.0, help="Record, s.")
    ] = 600.0,
    rate: Annotated[
        float, typer.Option("--rate", metavar="HZ", min=0.1, help="Meter rate, Hz.")
    ] = 20.0,
    jitter: Annotated[
        float, typer.Option("--jitter", metavar="SHARE", min=0.0, help="Period jitter (share).")
    ] = 0.0,
    ramp: Annotated[
        float, typer.Option("--ramp", metavar="SECONDS", min=0.0, help="Edge ramp, s.")
    ] = 0.0,
    comm: Annotated[
        float,
        typer.Option(
            "--comm", metavar="SHARE", min=0.0, max=1.0, help="Comm-phase power, share of swing."
        ),
    ] = 0.0,
    noise: Annotated[
        float, typer.Option("--noise", metavar="MW", min=0.0, help="Meter noise, MW.")
    ] = 0.0,
    missing: Annotated[
        float,
        typer.Option(
            "--missing", metavar="SHARE", min=0.0, max=0.9, help="Share of samples dropped."
        ),
    ] = 0.0,
    seed: Annotated[int, typer.Option("--seed", metavar="N", help="Random seed.")] = 0,
    smooth: Annotated[
        float,
        typer.Option(
            "--smooth", metavar="SECONDS", min=0.0, help="First-order smoothing time constant, s."
        ),
    ] = 0.0,
    nvidia_smi: Annotated[
        int | None,
        typer.Option(
            "--nvidia-smi",
            metavar="GPUS",
            min=1,
            help="Write the nvidia-smi CSV of a node of this many GPUs (board power from "
            "--tdp and --idle; --swing, --floor and --noise are then ignored).",
        ),
    ] = None,
    tdp: Annotated[
        float, typer.Option("--tdp", metavar="W", min=0.0, help="Board compute power, W.")
    ] = 700.0,
    idle: Annotated[
        float, typer.Option("--idle", metavar="W", min=0.0, help="Board idle power, W.")
    ] = 100.0,
    spread: Annotated[
        float,
        typer.Option(
            "--spread", metavar="W", min=0.0, help="Per-GPU reading noise, W (nvidia-smi)."
        ),
    ] = 0.0,
    averaged: Annotated[
        bool,
        typer.Option(
            "--averaged",
            help="nvidia-smi: write power.draw as a 1 s mean (Ampere and newer) instead of "
            "power.draw.instant.",
        ),
    ] = False,
) -> None:
    """Write a synthetic power trace of known parameters (for testing telemetry checks).

    A plain CSV (time_s, power_mw) of grid-side power, or with --nvidia-smi N the CSV that
    "nvidia-smi --query-gpu=timestamp,index,power.draw.instant --format=csv" writes for N GPUs
    (power.draw, a 1 s mean, with --averaged).
    """
    from .files import write_text_atomic
    from .synth import nvidia_smi_csv, synthesize

    board = nvidia_smi is not None
    if board and idle > tdp:
        raise CaseError.single("--idle", "", f"exceeds --tdp {tdp:g} W", idle)
    df = synthesize(
        period,
        duty,
        (tdp - idle) if board else swing * 1e6,
        idle if board else floor * 1e6,
        duration,
        rate,
        jitter,
        ramp,
        comm,
        0.0 if board else noise * 1e6,
        missing,
        seed,
        smooth_s=smooth,
    )
    if board:
        text = nvidia_smi_csv(df, nvidia_smi, spread_w=spread, seed=seed, averaged=averaged)
    else:
        text = df.assign(power_mw=df["power_w"] / 1e6)[["time_s", "power_mw"]].to_csv(
            index=False, float_format="%.6f"
        )
    write_text_atomic(out, text)
    print(out)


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


@app.command("verify")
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
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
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
    from .meters import ReadOptions
    from .verify import verify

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


@app.command("modes")
@handles_bad_input
def modes_command(
    case: Annotated[
        str,
        typer.Argument(
            metavar="CASE", help="Dynamic case file (ANDES xlsx/json, PSS/E raw) or ANDES name."
        ),
    ],
    dyr: Annotated[
        str | None, typer.Option("--dyr", metavar="FILE", help="PSS/E dyr file beside a raw file.")
    ] = None,
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
    write_case: Annotated[
        str | None,
        typer.Option(
            "--write-case",
            metavar="FILE",
            help="Write the inter-area modes as the areas and modes of a case file (YAML).",
        ),
    ] = None,
    template: Annotated[
        str | None,
        typer.Option(
            "--template",
            metavar="CASE",
            help="With --write-case: a case without areas and modes, whose other fields "
            "(sites, jobs, limits) the written case keeps.",
        ),
    ] = None,
    local: Annotated[
        bool, typer.Option("--local", help="With --write-case: write the local modes too.")
    ] = False,
) -> None:
    """Electromechanical modes of a dynamic network case: frequency, damping, coherent groups.

    Needs the optional extra (ANDES):

    \b
      pip install 'advisor[network]'
    """
    import yaml

    from .files import write_text_atomic
    from .network import electromechanical_modes, load_network
    from .network.casefile import case_fragment

    for name, value in (("--template", template), ("--local", local or None)):
        if value is not None and write_case is None:
            raise CaseError.single(name, "", "applies to --write-case only", value)
    model = load_network(case, dyr)
    modes = electromechanical_modes(model)
    rows = [
        {
            "mode": i,
            "frequency_hz": m.frequency_hz,
            "damping_ratio": m.damping_ratio,
            "kind": m.kind,
            "electromechanical_share": m.electromechanical_share,
            "group_1_buses": [str(b) for b in model.machine_bus[m.groups[0]]],
            "group_2_buses": [str(b) for b in model.machine_bus[m.groups[1]]],
            "group_1_energy_gws": m.group_energy_j[0] / 1e9,
            "group_2_energy_gws": m.group_energy_j[1] / 1e9,
            "equivalent_energy_gws": m.equivalent_energy_j / 1e9,
            "participation_b": m.participation_b,
            "shape": [[float(abs(z)), float(np.degrees(np.angle(z)))] for z in m.shape],
        }
        for i, m in enumerate(modes)
    ]
    if write_case is not None:
        chosen = [m for m in modes if local or m.kind == "inter-area"]
        if not chosen:
            raise CaseError.single(model.source, "", "no inter-area mode to write (try --local)")
        data = case_fragment(model, chosen)
        if template is not None:
            from .network.casefile import merge_template

            data = merge_template(model, chosen, template, data)
        write_text_atomic(write_case, yaml.safe_dump(data, sort_keys=False))
    if fmt is OptFormat.json:
        out = {"model": model.source, "sha256": model.sha256, "modes": rows}
        out["machines"] = list(model.machine_names)
        out["machine_buses"] = [str(b) for b in model.machine_bus]
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
        return
    con = _console()
    con.print(f"[bold]{model.source}[/]  sha256 {model.sha256 or '—'}")
    op = model.operating_point
    con.print(
        f"  {len(model.machine_names)} machines, load {op['load_mw']:,.1f} MW, power flow in "
        f"{op['power_flow_iterations']} iterations (ANDES {op['andes']}); E on each "
        "machine's own rating"
    )
    t = Table(title="Electromechanical modes", title_justify="left")
    for col in ("f Hz", "ζ", "kind", "group 1 (largest swing)", "group 2", "E1 GW s", "E2 GW s"):
        t.add_column(col, justify="left" if col.startswith(("kind", "group")) else "right")
    for r in rows:
        t.add_row(
            f"{r['frequency_hz']:.3f}",
            f"{r['damping_ratio']:.3f}",
            r["kind"],
            " ".join(r["group_1_buses"]),
            " ".join(r["group_2_buses"]),
            f"{r['group_1_energy_gws']:.2f}",
            f"{r['group_2_energy_gws']:.2f}",
        )
    con.print(t)
    if write_case is not None:
        con.print(f"  wrote {write_case}")


@app.command("validate")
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
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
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
    from .files import check_out_dir
    from .jsonable import jsonable
    from .network.validate import VALIDATION_FILES, check_periods, validation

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
        from .case import load_case
        from .optimizer.planfile import read_plan
        from .simulate import planned_case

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
        from .network.validate import validation_block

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
    """The case's own data with ``validation: block``, checked as a case, written to ``path``."""
    from pathlib import Path

    import yaml

    from .case import case_from_dict, read_case_data

    data, _ = read_case_data(case)
    old = data.get("validation") if isinstance(data, dict) else None
    if isinstance(old, dict) and isinstance(old.get("outputs"), list):
        # a study at another amplitude is kept beside this one (the error's growth with the
        # swing, advisor.margin.validated_error_share); one at the same amplitude is replaced
        new = {(e["output"], e.get("mode"), e["amplitude_mw"]) for e in block["outputs"]}
        kept = [
            e
            for e in old["outputs"]
            if not isinstance(e, dict)
            or (e.get("output"), e.get("mode"), e.get("amplitude_mw")) not in new
        ]
        sources = [x for x in (old.get("source"), block.get("source")) if x]
        block = {
            "outputs": kept + block["outputs"],
            **({"source": "; ".join(sources)} if sources else {}),
        }
    data = {**data, "validation": block}
    case_from_dict(data, path)  # what is written loads
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    Path(path).write_text(text, encoding="utf-8")


def _write_validation(out: str, result, data: dict) -> None:
    """summary.csv, lines.csv, curves.csv, validation.json and .png into ``out`` (whole)."""
    from . import plots
    from .files import replaced_dir, write_csv
    from .jsonable import jsonable
    from .network.validate import VALIDATION_FILES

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


#: What ``advisor sweep --out`` writes.
SWEEP_TABLES = ("jobs", "fleet", "summary", "plans", "plan_jobs", "plan_summary")
SWEEP_FILES = (
    *(f"{t}.{ext}" for t in SWEEP_TABLES for ext in ("csv", "parquet")),
    "scenarios.csv",
    "windows.csv",
    "sweep.png",
)


@app.command("sweep")
@handles_bad_input
def sweep_command(
    case: Annotated[
        str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
    ],
    scenarios: Annotated[
        str | None,
        typer.Option(
            "--scenarios",
            metavar="FILE",
            help="Scenario table, CSV or .parquet (hour, <mode>.*, ...).",
        ),
    ] = None,
    monte_carlo: Annotated[
        int | None,
        typer.Option("--monte-carlo", metavar="N", min=1, help="Instead: this many draws."),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", metavar="N", help="Seed of the Monte Carlo draws.")
    ] = 0,
    damping_sigma: Annotated[
        float,
        typer.Option(
            "--damping-sigma", metavar="SIGMA", min=0.0, help="Lognormal sigma of damping."
        ),
    ] = 0.0,
    frequency_sigma: Annotated[
        float,
        typer.Option("--frequency-sigma", metavar="SIGMA", min=0.0, help="Lognormal sigma of f_k."),
    ] = 0.0,
    energy_sigma: Annotated[
        float,
        typer.Option(
            "--energy-sigma", metavar="SIGMA", min=0.0, help="Lognormal sigma of area energies."
        ),
    ] = 0.0,
    inertia_steps: Annotated[
        int | None,
        typer.Option(
            "--inertia-decline", metavar="STEPS", min=1, help="Instead: this many steps of decline."
        ),
    ] = None,
    share: Annotated[
        float,
        typer.Option(
            "--share", metavar="SHARE", min=0.0, help="Share of inertia replaced per step."
        ),
    ] = 0.02,
    fmt: Annotated[
        OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
    ] = OptFormat.table,
    out: Annotated[
        str | None,
        typer.Option(
            "--out", metavar="DIR", help="Folder for jobs, fleet and summary tables (CSV, Parquet)."
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            metavar="N",
            min=1,
            help="Workers of a local dask cluster (default: one per core when the sweep has "
            "more than one block; 1 runs in this process).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="ADDRESS",
            help="Address of an existing dask scheduler to run on.",
        ),
    ] = None,
    windows: Annotated[
        bool,
        typer.Option("--windows", help="Also each job's safe windows of T_iter over the hours."),
    ] = False,
    fraction: Annotated[
        float,
        typer.Option(
            "--fraction",
            metavar="SHARE",
            min=0.0,
            max=1.0,
            help="With --windows: safe in this share of hours.",
        ),
    ] = 0.95,
    optimize: Annotated[
        bool,
        typer.Option("--optimize", help="Also the optimiser's plan in every scenario."),
    ] = False,
    time_limit: Annotated[
        float | None,
        typer.Option(
            "--time-limit",
            metavar="SECONDS",
            min=0.0,
            help="With --optimize: each solve's time limit, s (default: none).",
        ),
    ] = None,
    margin_share: MarginShareOption = None,
) -> None:
    """Screen the case in every scenario: per job the hours in violation, the fleet per hour.

    With --windows also each job's safe windows of T_iter over the hours, with --optimize also
    the optimiser's plan in every hour.
    """
    from .case import load_case
    from .scenarios import inertia_decline, read_scenarios
    from .scenarios import monte_carlo as draw

    given = [x is not None for x in (scenarios, monte_carlo, inertia_steps)]
    if sum(given) != 1:
        raise CaseError.single(
            "--scenarios", "", "give exactly one of --scenarios, --monte-carlo, --inertia-decline"
        )
    from .margin import with_margin_share

    loaded = with_margin_share(load_case(case), margin_share)
    if out is not None:
        from .files import check_out_dir

        check_out_dir(out, SWEEP_FILES)
    if scenarios is not None:
        table = read_scenarios(scenarios, loaded)
    elif monte_carlo is not None:
        table = draw(loaded, monte_carlo, seed, damping_sigma, frequency_sigma, energy_sigma)
    else:
        if not 0.0 <= share < 1.0:
            raise CaseError.single("--share", "", "must lie in [0, 1)", share)
        table = inertia_decline(loaded, inertia_steps, share)
    if windows and fraction <= 0:
        raise CaseError.single("--fraction", "", "must be above 0", fraction)
    if time_limit is not None and not optimize:
        raise CaseError.single("--time-limit", "", "applies to --optimize only", time_limit)
    from .sweep import blocks, request_fits, sweep_optimize, sweep_screen, sweep_windows

    quiet = fmt is OptFormat.json
    parts = len(blocks(loaded, table))
    plans = safe = None
    with _Engine(workers, scheduler) as engine:
        result = _with_bar(
            quiet,
            f"screening {len(table):,} scenarios",
            parts,
            lambda tick: sweep_screen(
                loaded, table, client=engine.client(parts, cheap=True), progress=tick
            ),
        )
        if windows:
            safe = sweep_windows(
                loaded, table, fraction, client=engine.client(parts * len(loaded.jobs), cheap=True)
            )
        if optimize:
            fits = request_fits(loaded, table)
            todo = int((~fits).sum())
            plans = _with_bar(
                quiet,
                f"planning {todo:,} scenarios",
                todo,
                lambda tick: sweep_optimize(
                    loaded, table, client=engine.client(todo), time_limit_s=time_limit,
                    progress=tick, fits=fits,
                ),
            )  # fmt: skip
    notes = []
    if loaded.grid is not None:
        notes.append(
            "screened on the case's two-area modes: a scenario moves modal frequency, damping "
            f"and inertia, which the network model {loaded.grid.case} holds at one operating point"
        )
    if plans is not None:
        unplanned = plans.hours[plans.hours["objective"].isna()]
        if len(unplanned):
            kinds = unplanned["status"].value_counts()
            notes.append(
                f"{len(unplanned):,} scenarios have no plan ("
                + ", ".join(f"{v:,} {k}" for k, v in kinds.items())
                + "; their reasons are in the plans table's note column)"
            )
    lost = sorted({*result.failed, *(plans.failed if plans is not None else [])})
    if safe is not None and not safe["complete"].all():
        gone = ", ".join(safe.loc[~safe["complete"], "job"])
        notes.append(f"the safe windows of {gone} are lost (a task failed after its retries)")
    if lost:
        notes.append(
            f"{len(lost):,} scenarios lost after their retries (marked 'not screened' or "
            f"'failed'; every other row is complete): {', '.join(f'{h:g}' for h in lost[:20])}"
            + (" ..." if len(lost) > 20 else "")
        )
    if out is not None:
        from .files import replaced_dir, write_csv

        with replaced_dir(out, SWEEP_FILES) as tmp:
            tables = {"jobs": result.jobs, "fleet": result.fleet, "summary": result.summary}
            if plans is not None:
                tables.update(plans=plans.hours, plan_jobs=plans.jobs, plan_summary=plans.summary)
            parquet = True
            for name, df in tables.items():
                write_csv(df, tmp / f"{name}.csv")
                # Parquet needs pyarrow (advisor[sweep]); the CSV is written either way
                if parquet:
                    try:
                        df.to_parquet(tmp / f"{name}.parquet", index=False)
                    except ImportError:
                        parquet = False
                        skipped = (
                            f"no Parquet tables in {out}, only CSV: writing Parquet needs "
                            "pyarrow (pip install 'advisor[sweep]')"
                        )
                        notes.append(skipped)
            write_csv(table.to_frame(), tmp / "scenarios.csv")
            from . import plots
            from .sweep import n_star_map

            maps = {}
            for j, spec in enumerate(loaded.jobs[:4]):
                hours, periods, n_star = n_star_map(loaded, table, j)
                maps[spec.name] = (hours, periods, n_star, float(spec.gpus))
            plots.save(
                plots.sweep_figure(result, maps, loaded.max_deviation_mhz, plans),
                tmp / "sweep.png",
            )
            if safe is not None:
                flat = safe.assign(
                    windows_all=safe["windows_all"].map(json.dumps),
                    windows_share=safe["windows_share"].map(json.dumps),
                )
                write_csv(flat, tmp / "windows.csv")
    if fmt is OptFormat.json:
        from .jsonable import jsonable

        data = {
            "case": loaded.name,
            "scenarios": result.source,
            "summary": result.summary.to_dict(orient="records"),
            "fleet": result.fleet.to_dict(orient="records"),
            "jobs": result.jobs.to_dict(orient="records"),
        }
        if safe is not None:
            data["windows"] = safe.to_dict(orient="records")
        if plans is not None:
            data["plans"] = {
                "hours": plans.hours.to_dict(orient="records"),
                "jobs": plans.jobs.to_dict(orient="records"),
                "summary": plans.summary.to_dict(orient="records"),
            }
        data["failed"] = lost
        data["notes"] = notes
        sys.stdout.write(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
        for note in notes:  # on stderr in either form, as the README says
            print(f"note: {note}", file=sys.stderr)
        if lost or (safe is not None and not safe["complete"].all()):
            raise typer.Exit(1)
        return
    con = _console()
    unsafe = int((result.fleet["verdict"] == "unsafe").sum())
    least = result.fleet["margin_mhz"].min()
    margin = "none screened" if _missing(least) else f"{least:.2f} mHz"
    con.print(
        f"[bold]{loaded.name}[/]  {len(table):,} scenarios ({result.source}); the fleet is over "
        f"the limit in {unsafe:,}; least fleet margin {margin}"
    )
    t = Table(title="Per job, over the scenarios", title_justify="left")
    for col in ("job", "hours unsafe", "worst hour", "worst Δf mHz", "mode", "area"):
        t.add_column(col, justify="left" if col in ("job", "mode", "area") else "right")
    for r in result.summary.itertuples(index=False):
        seen = not _missing(r.worst_deviation_mhz)
        t.add_row(
            r.job,
            f"{r.hours_in_violation:,} of {r.hours:,}",
            f"{r.worst_hour:g}" if seen else "-",
            f"{r.worst_deviation_mhz:.2f}" if seen else "-",
            r.worst_mode if seen else "-",
            r.worst_area if seen else "-",
        )
    con.print(t)
    if safe is not None:
        w = Table(
            title="Safe windows of T_iter (s), each job alone at its request (edges bisected; "
            f"a band narrower than the {100 * safe['grid_step'].iloc[0]:.2f} % grid step is not "
            "seen)",
            title_justify="left",
        )
        w.add_column("job")
        w.add_column("every hour")
        w.add_column(f"≥ {100 * fraction:g} % of hours")
        for r in safe.itertuples(index=False):
            if r.complete:
                w.add_row(r.job, _windows_text(r.windows_all), _windows_text(r.windows_share))
            else:
                w.add_row(r.job, "lost (a task failed)", "lost (a task failed)")
        con.print(w)
    if plans is not None:
        _print_plans(con, plans)
    for note in notes:
        _console(stderr=True).print(f"[yellow]note:[/] {escape(note)}")
    if lost or (safe is not None and not safe["complete"].all()):
        raise typer.Exit(1)


def _print_plans(con, plans) -> None:
    """The optimiser over the hours: statuses, the plan value's spread, per job what moved."""
    h = plans.hours
    share = h["value_share"].astype(float)
    con.print(_plans_sentence(h), markup=False, highlight=False)
    if share.notna().any():
        worst = int(share.idxmin())
        planned = int(share.notna().sum())
        over = "" if planned == len(h) else f" (over the {planned:,} scenarios with a plan)"
        con.print(
            f"Plan value / request: least {share.min():.4f} (hour {h['hour'].iloc[worst]:g}), "
            f"median {share.median():.4f}, mean {share.mean():.4f}{over}."
        )
    t = Table(title="Per job, the plans over the scenarios", title_justify="left")
    for col in ("job", "hours changed", "hours resized", "least GPUs", "at hour"):
        t.add_column(col, justify="left" if col == "job" else "right")
    for r in plans.summary.itertuples(index=False):
        least = "-" if _missing(r.least_gpus) else f"{int(r.least_gpus):,}"
        at = "-" if _missing(r.least_gpus_hour) else f"{r.least_gpus_hour:g}"
        t.add_row(r.job, f"{r.hours_changed:,}", f"{r.hours_resized:,}", least, at)
    con.print(t)


#: Statuses of the optimiser, in the order a summary names them.
STATUS_ORDER = ("optimal", "feasible", "infeasible", "failed")


def _status_counts(statuses) -> str:
    """``"3 optimal, 1 feasible"``: each status present, in :data:`STATUS_ORDER` then any other."""
    counts = statuses.value_counts()
    order = [k for k in STATUS_ORDER if k in counts] + sorted(set(counts.index) - {*STATUS_ORDER})
    return ", ".join(f"{counts[k]:,} {k}" for k in order)


def _plans_sentence(hours) -> str:
    """One sentence on a sweep's plans table: the scenarios where the request fits (no solve)
    and, apart, those the optimiser solved, each with its statuses (``solved``, ``status``)."""
    fits = hours[~hours["solved"].astype(bool)]
    solved = hours[hours["solved"].astype(bool)]
    parts = []
    if len(fits):
        all_of = "all " if len(solved) == 0 and len(fits) > 1 else ""
        parts.append(
            f"the request fits in {all_of}{len(fits):,} ({_status_counts(fits['status'])}, "
            "no solve)"
        )
    if len(solved):
        parts.append(f"{len(solved):,} solved ({_status_counts(solved['status'])})")
    return f"The optimiser in {len(hours):,} scenarios: " + "; ".join(parts or ["none"]) + "."


def _missing(x) -> bool:
    """None or NaN (a job with no plan in any scenario)."""
    return x is None or (isinstance(x, float) and math.isnan(x))


def _with_bar(quiet: bool, label: str, total: int, run):
    """``run(tick)`` with a progress bar on stderr that ``tick(done, total)`` moves."""
    from rich.progress import Progress

    with Progress(console=_console(stderr=True), transient=True, disable=quiet) as bar:
        task = bar.add_task(label, total=max(1, total))
        return run(lambda done, _total: bar.update(task, completed=done))


#: Screening blocks that make a local cluster worth starting by default.
CHEAP_TASKS_FOR_A_CLUSTER = 64


class _Engine:
    """Where a sweep's tasks run: this process, a local dask cluster (started when first
    needed, one worker per core unless ``workers``), or the cluster at ``scheduler``."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self.workers, self.scheduler = workers, scheduler
        self._stack = contextlib.ExitStack()
        self._client = None

    def __enter__(self) -> _Engine:
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def client(self, tasks: int, cheap: bool = False):
        """A dask client for ``tasks`` tasks, or None to run them in this process.

        By default (no ``--workers``, no ``--scheduler``) a local cluster runs more than one
        solve; ``cheap`` tasks (blocks of the vectorised screen, about 0.1 s each) stay in this
        process unless there are at least :data:`CHEAP_TASKS_FOR_A_CLUSTER` of them, since a
        cluster's start-up (about 6 s) and transfers cost more than they save (measured:
        benchmarks/README.md, ``bench_sweep.py``).
        """
        if tasks == 0:
            return None
        if self.scheduler is None:
            if self.workers == 1:
                return None
            if self.workers is None and tasks < (CHEAP_TASKS_FOR_A_CLUSTER if cheap else 2):
                return None
        if self._client is not None:
            return self._client
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            flag = "--scheduler" if self.scheduler is not None else "--workers"
            raise CaseError.single(
                flag, "", "a dask cluster needs the extra: pip install 'advisor[sweep]'"
            ) from None
        if self.scheduler is not None:
            try:
                client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as err:
                raise CaseError.single(
                    "--scheduler", "", f"cannot reach the scheduler: {err}", self.scheduler
                ) from None
        else:
            import os

            n = self.workers or os.cpu_count() or 1
            cluster = self._stack.enter_context(
                LocalCluster(n_workers=n, threads_per_worker=1, dashboard_address=":0")
            )
            client = Client(cluster)
        self._client = self._stack.enter_context(client)
        return self._client


@app.command("cases")
def cases_command() -> None:
    """List the packaged cases and the packaged power traces, each by name and file.

    A command that takes a case (CASE, --case) takes a packaged case's name; advisor verify
    takes a packaged trace's name for its TRACE.
    """
    from .case import packaged_cases
    from .telemetry import packaged_traces

    for title, files in (
        ("Packaged cases (CASE, --case):", packaged_cases()),
        ("Packaged power traces (TRACE of advisor verify):", packaged_traces()),
    ):
        print(title)
        width = max((len(name) for name in files), default=0)
        for name, path in files.items():
            print(f"  {name:<{width}}  {path}")
        if not files:
            print("  none")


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


# every command's help through _Command (plain text, see there)
for _info in app.registered_commands:
    _info.cls = _Command


def main() -> None:
    """Entry point of the ``advisor`` command."""
    app()
