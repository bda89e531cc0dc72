"""``advisor synth``: synthetic power traces of known parameters."""

from __future__ import annotations

from typing import Annotated

import typer

from ..errors import CaseError
from .common import handles_bad_input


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
    from ..files import write_text_atomic
    from ..synth import nvidia_smi_csv, synthesize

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
