"""Synthetic power traces with known parameters, for testing :mod:`advisor.telemetry`.

The ideal BSP square wave (floor plus swing during the compute phase of every period), made
less ideal on request: period jitter (each period drawn around the mean), transition ramps,
communication-phase power above the floor, meter noise and missing samples.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.signal import lfilter

__all__ = ["nvidia_smi_csv", "synthesize"]


def synthesize(
    period_s: float,
    duty: float,
    swing_w: float,
    floor_w: float = 0.0,
    duration_s: float = 600.0,
    rate_hz: float = 20.0,
    jitter: float = 0.0,
    ramp_s: float = 0.0,
    comm_fraction: float = 0.0,
    noise_w: float = 0.0,
    missing: float = 0.0,
    seed: int = 0,
    smooth_s: float = 0.0,
) -> pd.DataFrame:
    r"""A trace ``time_s, power_w`` of a square wave with the given defects.

    Parameters
    ----------
    period_s, duty : float
        Mean iteration period [s] and compute duty [-].
    swing_w, floor_w : float
        Compute-phase power above the floor, and the floor [W].
    duration_s, rate_hz : float
        Length of the record [s] and meter sample rate [Hz].
    jitter : float
        Standard deviation of each period relative to the mean [-].
    ramp_s : float
        Linear transition time of every edge [s].
    comm_fraction : float
        Communication-phase power above the floor as a share of the swing [-].
    noise_w : float
        Standard deviation of white meter noise [W].
    missing : float
        Share of samples dropped at random [-].
    seed : int
        Random seed.
    smooth_s : float
        Time constant of a first-order lag on the power (the smoothing of a power-capping
        controller or of the site's power chain) [s]; it scales line n by
        :math:`1/|1 + j 2\pi n \tau / T|`. Computed on a grid 16 times finer than the meter's.
    """
    rng = np.random.default_rng(seed)
    n_periods = int(duration_s / period_s) + 2
    periods = period_s * (1.0 + jitter * rng.standard_normal(n_periods))
    starts = np.concatenate([[0.0], np.cumsum(periods)])
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    level = _level(t, starts, periods, duty, ramp_s, comm_fraction)
    if smooth_s > 0:
        fine = 16
        tf = np.arange(0.0, duration_s, 1.0 / (rate_hz * fine))
        u = _level(tf, starts, periods, duty, ramp_s, comm_fraction)
        # the exact response of a first-order lag to an input held over each fine step
        a = np.exp(-1.0 / (rate_hz * fine * smooth_s))
        y = lfilter([1 - a], [1, -a], u, zi=[a * u[0]])[0]
        level = np.interp(t, tf, y)
    power = floor_w + swing_w * level + noise_w * rng.standard_normal(t.size)
    keep = rng.random(t.size) >= missing
    return pd.DataFrame({"time_s": t[keep], "power_w": power[keep]})


def _level(t, starts, periods, duty, ramp_s, comm_fraction):
    """The wave's level in [comm_fraction, 1] at instants ``t``."""
    n_periods = periods.size
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, n_periods - 1)
    into = t - starts[k]
    on = duty * periods[k]
    level = np.where(into < on, 1.0, comm_fraction)
    if ramp_s > 0:
        rise = np.clip(into / ramp_s, 0.0, 1.0)
        fall = np.clip((into - on) / ramp_s, 0.0, 1.0)
        level = np.where(
            into < on, comm_fraction + (1 - comm_fraction) * rise, 1 - (1 - comm_fraction) * fall
        )
    return level


def nvidia_smi_csv(
    trace: pd.DataFrame,
    gpus: int,
    start: str = "2026/12/01 00:00:00",
    spread_w: float = 0.0,
    seed: int = 0,
    averaged: bool = False,
) -> str:
    """The text ``nvidia-smi --query-gpu=timestamp,index,power.draw... --format=csv`` writes.

    Parameters
    ----------
    trace : pandas.DataFrame
        ``time_s, power_w`` of *one* GPU's board power (:func:`synthesize`).
    gpus : int
        GPUs on the node; each query writes one row per GPU, in index order.
    start : str
        Time stamp of the first query (nvidia-smi's ``%Y/%m/%d %H:%M:%S.%f`` format).
    spread_w : float
        Standard deviation of each GPU's own reading about the trace [W] (per-board noise).
    seed : int
        Random seed.
    averaged : bool
        Write ``power.draw`` as Ampere and newer GPUs report it, the mean over the last second
        (NVML), instead of ``power.draw.instant``.
    """
    rng = np.random.default_rng(seed)
    t0 = pd.Timestamp(start.replace("/", "-"))
    header = "power.draw [W]" if averaged else "power.draw.instant [W]"
    if averaged:
        t = trace["time_s"].to_numpy()
        w = trace["power_w"].to_numpy()
        # the trailing 1 s mean of the (piecewise-linear) power at each query instant
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
        back = np.interp(t - 1.0, t, cum, left=0.0)
        span = np.minimum(t - t[0], 1.0)
        mean = np.where(span > 0, (cum - back) / np.where(span > 0, span, 1.0), w)
        trace = pd.DataFrame({"time_s": t, "power_w": mean})
    stamps = t0 + pd.to_timedelta(trace["time_s"].to_numpy(), unit="s")
    text = stamps.strftime("%Y/%m/%d %H:%M:%S.%f").str[:-3]
    power = trace["power_w"].to_numpy()[:, None] + spread_w * rng.standard_normal(
        (len(trace), gpus)
    )
    lines = [f"timestamp, index, {header}"]
    for stamp, row in zip(text, power, strict=True):
        lines.extend(f"{stamp}, {g}, {w:.2f} W" for g, w in enumerate(row))
    return "\n".join(lines) + "\n"
