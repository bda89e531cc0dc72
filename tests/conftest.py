"""Shared fixtures: the packaged cases, and small cases built from plain data."""

from __future__ import annotations

import copy
import os
from typing import Any

import pytest
from hypothesis import settings

from advisor.case import case_from_dict

# CI runs the same examples every time (a failure there is reproducible); elsewhere hypothesis
# explores new ones on every run
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

#: The paper's two-area data (Table II): kinetic energies of generators 2-10 and generator 1.
E1_GWS = 28.27
E2_GWS = 50.0


def two_area_data(**overrides: Any) -> dict[str, Any]:
    """The paper's IEEE 39-bus two-area case as plain data, with top-level overrides."""
    data: dict[str, Any] = {
        "name": "two-area",
        "max_deviation_mhz": 50.0,
        "rule": "line",
        "harmonics": 10,
        "areas": {
            "area1": {"kinetic_energy_gws": E1_GWS},
            "area2": {"kinetic_energy_gws": E2_GWS},
        },
        "modes": [
            {
                "name": "inter-area",
                "frequency_hz": 0.6,
                "damping_ratio": 0.03,
                "between": [["area1"], ["area2"]],
            }
        ],
        "observe": ["area1"],
        "sites": {"bus12": {"area": "area1", "efficiency": 0.9}},
        "jobs": [
            {
                "name": "job",
                "site": "bus12",
                "gpu_model": "H100",
                "gpus": 100_000,
                "iteration_period_s": 1 / 0.6,
                "duty": 0.8,
            }
        ],
    }
    data.update(copy.deepcopy(overrides))
    return data


def make_case(**overrides: Any):
    """A validated case from :func:`two_area_data`."""
    return case_from_dict(two_area_data(**overrides))


@pytest.fixture
def two_area():
    return make_case()
