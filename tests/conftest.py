"""Shared fixtures: the packaged cases, and small cases built from plain data."""

from __future__ import annotations

import copy
import math
import os
from typing import Any

import pytest
from hypothesis import settings

from advisor.case import case_from_dict

pytest_plugins = ["pytester"]  # tests/test_suite_guards.py runs the suite's own hooks

# CI runs the same examples every time (a failure there is reproducible); elsewhere hypothesis
# explores new ones on every run
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _no_inherited_terminal_size(monkeypatch):
    """The command line's tables are as wide as ``COLUMNS`` says where the output is no terminal
    (200 without it); pytest-xdist's workers inherit COLUMNS=80 from their launcher, which would
    wrap every table differently from a serial run. A test that wants a width sets its own."""
    monkeypatch.delenv("COLUMNS", raising=False)
    monkeypatch.delenv("LINES", raising=False)


#: Set by .ci/run, which installs every extra: a test that skips (a missing import, mostly) is
#: then a failure, so a silently missing extra cannot pass CI as a row of skips.
NO_SKIP = os.environ.get("ADVISOR_NO_SKIP", "") not in ("", "0")


def _fail_a_skip(report) -> None:
    if NO_SKIP and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped, and ADVISOR_NO_SKIP forbids skips: {reason}"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    _fail_a_skip(report)
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector):
    report = yield
    _fail_a_skip(report)  # a module-level importorskip skips the whole file at collection
    return report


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


#: Tolerances for comparing fresh output with a committed file (a snapshot). A snapshot written
#: on one machine is read on another whose BLAS, libm or CPU may differ in the last bits of a
#: float (seen: a danger-band edge 3.8916324882447237 here, 3.891632488244746 on a fresh machine),
#: so numbers compare within these, never exactly:
#: - ``SNAPSHOT_RTOL``: a value computed in closed form or by a direct solve, carried through a
#:   few dozen floating-point operations, agrees to far better than 1e-9 relative;
#: - ``SNAPSHOT_ATOL``: absolute floor for values that should be 0 and for bisected quantities
#:   (danger-band and window edges are bisected to 1e-9 s, so two machines may stop a bisection
#:   step apart; a plan's margin on its binding row is 0 up to rounding).
SNAPSHOT_RTOL = 1e-9
SNAPSHOT_ATOL = 1e-8


def assert_close_tree(
    new: Any, old: Any, rtol: float = SNAPSHOT_RTOL, atol: float = SNAPSHOT_ATOL, path: str = ""
) -> None:
    """Assert two JSON-like trees are equal, floats within ``rtol``/``atol``, all else exactly.

    Dicts must have the same keys, lists the same length; ints, strings, booleans and None compare
    exactly (a count of GPUs or a verdict must not move), a float compares with
    ``math.isclose(new, old, rel_tol=rtol, abs_tol=atol)``. The failure names the path of the
    first difference (``screen.jobs[3].danger_bands[0][1]``).
    """
    where = path or "<root>"
    if isinstance(old, dict):
        assert isinstance(new, dict), f"{where}: {new!r} is not a mapping"
        assert new.keys() == old.keys(), f"{where}: keys {sorted(new)} != {sorted(old)}"
        for key in old:
            assert_close_tree(new[key], old[key], rtol, atol, f"{path}.{key}" if path else key)
    elif isinstance(old, list):
        assert isinstance(new, list), f"{where}: {new!r} is not a list"
        assert len(new) == len(old), f"{where}: length {len(new)} != {len(old)}"
        for i, (a, b) in enumerate(zip(new, old, strict=True)):
            assert_close_tree(a, b, rtol, atol, f"{path}[{i}]")
    elif isinstance(old, float) and not isinstance(new, bool) and isinstance(new, (int, float)):
        assert math.isclose(new, old, rel_tol=rtol, abs_tol=atol), f"{where}: {new!r} != {old!r}"
    else:
        assert type(new) is type(old), f"{where}: {new!r} is not a {type(old).__name__}"
        assert new == old, f"{where}: {new!r} != {old!r}"


@pytest.fixture
def close_tree():
    """:func:`assert_close_tree`, for comparisons against committed files."""
    return assert_close_tree
