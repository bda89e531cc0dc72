"""``advisor sweep``: the screen (and plan) over many scenarios, where its tasks run."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from ..errors import CaseError
from .common import (
    CaseArgument,
    FormatOption,
    MarginShareOption,
    OptFormat,
    _console,
    _windows_text,
    handles_bad_input,
)

#: What ``advisor sweep --out`` writes.
SWEEP_TABLES = ("jobs", "fleet", "summary", "plans", "plan_jobs", "plan_summary")
SWEEP_FILES = (
    *(f"{t}.{ext}" for t in SWEEP_TABLES for ext in ("csv", "parquet")),
    "scenarios.csv",
    "windows.csv",
    "sweep.png",
)


@handles_bad_input
def sweep_command(
    case: CaseArgument,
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
    fmt: FormatOption = OptFormat.table,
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
    from ..case import load_case
    from ..scenarios import inertia_decline, read_scenarios
    from ..scenarios import monte_carlo as draw

    given = [x is not None for x in (scenarios, monte_carlo, inertia_steps)]
    if sum(given) != 1:
        raise CaseError.single(
            "--scenarios", "", "give exactly one of --scenarios, --monte-carlo, --inertia-decline"
        )
    from ..margin import with_margin_share

    loaded = with_margin_share(load_case(case), margin_share)
    if out is not None:
        from ..files import check_out_dir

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
    from ..sweep import blocks, request_fits, sweep_optimize, sweep_screen, sweep_windows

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
        from ..files import replaced_dir, write_csv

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
            from .. import plots
            from ..sweep import n_star_map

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
        from ..jsonable import jsonable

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
