"""What every command shares: the typer app, the plain form of its help, the console, the
handling of bad input (exit code 2, no traceback) and the formatting helpers of the tables.

Each command imports what it runs when it runs it: the optimiser (cvxpy and its solvers),
matplotlib, dask and ANDES cost seconds to import, which ``--help`` and the commands that do not
use them should not wait for (tests/test_startup.py, benchmarks/bench_startup.py). A sub-app
whose dependencies are an extra (``advisor serve``) is registered by :func:`add_lazy_typer`: its
module is imported only when the sub-app is run or asked for its own help.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import inspect
import math
import sys
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from .. import __version__
from ..errors import CaseError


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


@dataclasses.dataclass(frozen=True)
class LazyApp:
    """A sub-app known by where it lives, imported when first run."""

    #: ``"package.module:attribute"``, the attribute a :class:`typer.Typer`.
    target: str
    #: Its line in ``advisor --help`` (shown without importing it).
    short_help: str


#: The lazily imported sub-apps by command name, in the order ``advisor --help`` lists them
#: (after the commands).
LAZY_APPS: dict[str, LazyApp] = {}


def add_lazy_typer(name: str, target: str, short_help: str) -> None:
    """Register the typer app at ``target`` (``"module:attribute"``) as ``advisor NAME``,
    imported only when ``advisor NAME ...`` runs (``advisor --help`` shows ``short_help``)."""
    if ":" not in target:
        raise ValueError(f"target {target!r}: give it as 'module:attribute'")
    LAZY_APPS[name] = LazyApp(target, short_help)


def _load_lazy(name: str) -> typer.core.TyperGroup | typer.core.TyperCommand:
    """The click command of the lazy sub-app ``name``, its module imported now."""
    import importlib

    module, _, attribute = LAZY_APPS[name].target.partition(":")
    sub = getattr(importlib.import_module(module), attribute)
    command = typer.main.get_command(sub)
    command.name = name
    return command


class _Group(typer.core.TyperGroup):
    """The ``advisor`` group: its commands, then the sub-apps of :data:`LAZY_APPS`, each
    imported when resolved by name (running it or its ``--help``), never to list it."""

    def list_commands(self, ctx: typer.Context) -> list[str]:
        names = super().list_commands(ctx)
        return names + [n for n in LAZY_APPS if n not in names]

    def get_command(self, ctx: typer.Context, cmd_name: str) -> Any:
        if cmd_name not in self.commands and cmd_name in LAZY_APPS:
            self.commands[cmd_name] = _load_lazy(cmd_name)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: typer.Context, formatter: Any) -> None:
        """typer's list of commands, with a lazy sub-app's given line in place of its help."""
        rows = []
        for name in self.list_commands(ctx):
            if name not in self.commands:  # lazy, not imported: its own line
                rows.append((name, LAZY_APPS[name].short_help))
                continue
            command = self.commands[name]
            if not command.hidden:
                rows.append((name, command))
        if rows:
            limit = formatter.width - 6 - max(len(name) for name, _ in rows)
            with formatter.section("Commands"):
                formatter.write_dl(
                    [(n, c if isinstance(c, str) else c.get_short_help_str(limit)) for n, c in rows]
                )


app = typer.Typer(
    cls=_Group,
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


#: Exit code of bad input (a :class:`~advisor.errors.CaseError`).
EXIT_BAD_INPUT = 2
#: The packaged case a command screens, simulates or draws without a CASE.
DEFAULT_CASE = "ieee39"
#: The packaged case ``advisor optimize`` plans without a CASE.
DEFAULT_FLEET = "fleet"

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


#: The CASE argument of the commands that read a case (each gives its own default).
CaseArgument = Annotated[
    str, typer.Argument(metavar="CASE", help="Case file (YAML) or packaged case name.")
]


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


class OptFormat(str, enum.Enum):
    table = "table"
    json = "json"


#: The ``--format`` option of the commands that print a table or JSON.
FormatOption = Annotated[
    OptFormat, typer.Option("--format", "-f", metavar="[table|json]", help="Output format.")
]


def _fmt(value: float, digits: int = 1, thousands: bool = False) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:,.{digits}f}" if thousands else f"{value:.{digits}f}"


def _whole_gpus(value: float) -> str:
    """A size limit as whole GPUs: the floor, the largest whole cluster within it ("—" when
    there is no bound). The JSON keeps the real number."""
    if value is None or not math.isfinite(value):
        return "—"
    return f"{math.floor(value):,d}"


def _range_text(values_mhz) -> str:
    """Margins as text: one value, or the least and the most [mHz]."""
    lo, hi = float(min(values_mhz)), float(max(values_mhz))
    return f"{lo:.3g}" if math.isclose(lo, hi, rel_tol=1e-9) else f"{lo:.3g}-{hi:.3g}"


def _windows_text(windows: list[list[float]]) -> str:
    return ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in windows) or "none"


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


def _print_capacity_table(con: Console, title: str, rows: list[dict[str, Any]]) -> None:
    """Each site's GPUs and grid-side peak MW against its capacities
    (:func:`advisor.optimizer.placement.capacity_use` rows)."""
    from ..screen import use_text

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


def _print_time_domain(con: Console, what: str, check: dict[str, Any]) -> None:
    """The time-domain verdict (:func:`advisor.simulate.time_domain_check`, JSON form), red
    where the run exceeds the limit."""
    if check["exceeds"]:
        con.print(f"[bold red]TIME DOMAIN[/]: {escape(what)}, {escape(check['sentence'])}.")
    else:
        con.print(f"time domain: {what}, {check['sentence']}.", style="dim", markup=False)


def _check_figure_path(flag: str, out: str) -> None:
    """A figure file to write: ending .png or .svg, in a folder that exists (before any work)."""
    from pathlib import Path

    if not out or Path(out).suffix.lower() not in (".png", ".svg"):
        raise CaseError.single(flag, "", "give the figure file, ending .png or .svg", out)
    folder = Path(out).parent
    if not folder.is_dir():
        raise CaseError.single(flag, "", "no such folder to write into", str(folder))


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
