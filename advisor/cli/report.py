"""``advisor report``: the compliance report folder."""

from __future__ import annotations

from typing import Annotated

import typer

from ..errors import CaseError
from .common import DEFAULT_CASE, CaseArgument, handles_bad_input


@handles_bad_input
def report_command(
    case: CaseArgument = DEFAULT_CASE,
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
    from ..report import report

    if not out:
        raise CaseError.single("--out", "", "give the folder to write the report into")
    if negotiate and not plan:
        raise CaseError.single("--negotiate", "", "needs --plan (it negotiates over the plan)")
    table = None
    if scenarios is not None:
        from ..case import load_case
        from ..scenarios import read_scenarios

        if not plan or negotiate:
            why = "needs --plan" if not plan else "does not apply with --negotiate"
            raise CaseError.single("--scenarios", "", why, scenarios)
        table = read_scenarios(scenarios, load_case(case))
    print(report(case, out, plan=plan, negotiate=negotiate, scenarios=table,
                 scenarios_file=scenarios))  # fmt: skip
