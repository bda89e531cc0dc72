"""Facts about the machine a benchmark ran on, written beside its numbers."""

from __future__ import annotations

import os
import platform
from importlib import metadata
from typing import Any

import advisor


def machine_facts() -> dict[str, Any]:
    """What the numbers were measured on."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = None
    versions = {}
    for dist in ("numpy", "scipy", "cvxpy", "highspy", "clarabel", "casadi"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "python": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "advisor": advisor.__version__,
        **versions,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "cpu_usable": usable,
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
