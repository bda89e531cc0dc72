"""Synthetic power traces with known parameters, for testing :mod:`advisor.telemetry`.

The ideal BSP square wave (floor plus swing during the compute phase of every period), made
less ideal on request: period jitter (each period drawn around the mean), transition ramps,
communication-phase power above the floor, meter noise and missing samples.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["synthesize"]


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
) -> pd.DataFrame:
    """A trace ``time_s, power_w`` of a square wave with the given defects.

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
    """
    rng = np.random.default_rng(seed)
    n_periods = int(duration_s / period_s) + 2
    periods = period_s * (1.0 + jitter * rng.standard_normal(n_periods))
    starts = np.concatenate([[0.0], np.cumsum(periods)])
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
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
    power = floor_w + swing_w * level + noise_w * rng.standard_normal(t.size)
    keep = rng.random(t.size) >= missing
    return pd.DataFrame({"time_s": t[keep], "power_w": power[keep]})
