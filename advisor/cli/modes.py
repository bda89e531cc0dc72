"""``advisor modes``: the electromechanical modes of a dynamic network case."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer
from rich.table import Table

from ..errors import CaseError
from .common import FormatOption, OptFormat, _console, handles_bad_input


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
    fmt: FormatOption = OptFormat.table,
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

    from ..files import write_text_atomic
    from ..network import electromechanical_modes, load_network
    from ..network.casefile import case_fragment
    from ..network.modes import modes_record

    for name, value in (("--template", template), ("--local", local or None)):
        if value is not None and write_case is None:
            raise CaseError.single(name, "", "applies to --write-case only", value)
    model = load_network(case, dyr)
    modes = electromechanical_modes(model)
    record = modes_record(model, modes)
    if write_case is not None:
        chosen = [m for m in modes if local or m.kind == "inter-area"]
        if not chosen:
            raise CaseError.single(model.source, "", "no inter-area mode to write (try --local)")
        data = case_fragment(model, chosen)
        if template is not None:
            from ..network.casefile import merge_template

            data = merge_template(model, chosen, template, data)
        write_text_atomic(write_case, yaml.safe_dump(data, sort_keys=False))
    if fmt is OptFormat.json:
        sys.stdout.write(json.dumps(record, indent=2) + "\n")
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
    for r in record["modes"]:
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
