"""``advisor optimize``: the plan, its instructions, remedies, windows and diagnosis."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from ..errors import CaseError
from .common import (
    DEFAULT_FLEET,
    CaseArgument,
    FormatOption,
    MarginShareOption,
    OptFormat,
    _console,
    _fmt,
    _print_capacity_table,
    _print_time_domain,
    _range_text,
    _windows_text,
    handles_bad_input,
)

#: Exit code when no plan fits.
EXIT_INFEASIBLE = 1
#: Exit code when the solvers fail.
EXIT_FAILED = 3


def _site_text(site: str, requested: str) -> Text:
    """A planned site, with the requested one where the plan moved the job."""
    return Text(site if site == requested else f"{site} (asked {requested})")


def _print_optimize_table(result) -> None:
    from ..remedies import priced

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
        from ..report import planned_capacity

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
        from ..smoothing import describe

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


@handles_bad_input
def optimize_command(
    case: CaseArgument = DEFAULT_FLEET,
    fmt: FormatOption = OptFormat.table,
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
    from ..margin import with_margin_share
    from ..optimizer import optimize

    loaded = case
    if margin_share is not None:
        from ..case import load_case

        loaded = with_margin_share(load_case(case), margin_share)
    if scenarios is not None:
        from ..case import load_case
        from ..optimizer.robust import optimize_robust
        from ..scenarios import read_scenarios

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
