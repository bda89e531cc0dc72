"""``advisor plot``: the resonance map, the floor chart, the response."""

from __future__ import annotations

import enum
from typing import Annotated

import typer

from .common import DEFAULT_CASE, CaseArgument, _check_figure_path, handles_bad_input


class PlotKind(str, enum.Enum):
    map = "map"
    floor = "floor"
    response = "response"


@handles_bad_input
def plot_command(
    kind: Annotated[PlotKind, typer.Argument(metavar="KIND", help="map, floor or response.")],
    case: CaseArgument = DEFAULT_CASE,
    out: Annotated[
        str, typer.Option("--out", "-o", metavar="FILE", help="Figure file, .png or .svg.")
    ] = "",
    plan: Annotated[
        bool, typer.Option("--plan", help="map: mark the optimiser's plan too.")
    ] = False,
) -> None:
    """Draw the resonance map (Fig. 3), the floor chart (Fig. 5) or the response (Fig. 4)."""

    from .. import plots

    _check_figure_path("--out", out)
    if kind is PlotKind.map:
        from ..optimizer import optimize

        fig = plots.resonance_map(case, plan=optimize(case) if plan else None)
    elif kind is PlotKind.floor:
        fig = plots.floor_chart(case)
    else:
        fig = plots.response(case)
    print(plots.save(fig, out))
