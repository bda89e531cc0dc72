"""Write a synthetic fleet case for the benchmarks: many jobs on a four-area, three-mode grid.

The grid is fixed (four areas, three modes with two-group splits, one mode not reaching one
area); the jobs are drawn with a fixed seed, so the file is the same on every machine::

    python benchmarks/make_fleet.py 100 > benchmarks/cases/fleet100.yaml
"""

from __future__ import annotations

import sys

import numpy as np
import yaml

GPUS = ["H100", "H200", "A100", "B200"]


def fleet_case(n_jobs: int, seed: int = 0) -> dict:
    """A case as plain data: the fixed grid and ``n_jobs`` random jobs."""
    rng = np.random.default_rng(seed)
    areas = {
        "west": {"kinetic_energy_gws": 60.0},
        "east": {"kinetic_energy_gws": 90.0},
        "south": {"kinetic_energy_gws": 40.0},
        "hydro": {"kinetic_energy_gws": 15.0},
    }
    modes = [
        {
            "name": "east-west",
            "frequency_hz": 0.22,
            "damping_ratio": 0.05,
            "between": [["west"], ["east", "south"]],
        },
        {
            "name": "south",
            "frequency_hz": 0.41,
            "damping_ratio": 0.07,
            "between": [["south"], ["east"]],
        },
        {
            "name": "hydro",
            "frequency_hz": 0.63,
            "damping_ratio": 0.04,
            "between": [["hydro"], ["west", "east"]],
        },
    ]
    sites = {f"site{i}": {"area": a, "efficiency": 0.9} for i, a in enumerate(areas)}
    jobs = []
    for j in range(n_jobs):
        jobs.append(
            {
                "name": f"job{j:03d}",
                "site": f"site{rng.integers(len(sites))}",
                "gpu_model": GPUS[rng.integers(len(GPUS))],
                "gpus": int(rng.integers(1, 41) * 1000),
                "iteration_period_s": round(float(rng.uniform(1.0, 10.0)), 3),
                "duty": round(float(rng.uniform(0.3, 0.9)), 2),
            }
        )
    return {
        "name": f"synthetic fleet of {n_jobs} jobs (seed {seed})",
        "max_deviation_mhz": 50.0,
        "rule": "envelope",
        "harmonics": 10,
        "areas": areas,
        "modes": modes,
        "observe": list(areas),
        "sites": sites,
        "jobs": jobs,
    }


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    sys.stdout.write(yaml.safe_dump(fleet_case(n), sort_keys=False, width=100))
