"""Shared by the service's tests: an app on a fresh SQLite file, tokens of every role, jobs."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from advisor.case import case_from_dict, load_case
from advisor.screen import screen

#: The case every service test serves: the fleet case's grid and sites (its jobs are not the
#: running fleet). Envelope rule, 36 mHz limit, no planning margin.
CASE = "fleet"


def job(name: str = "j1", **fields: Any) -> dict[str, Any]:
    """A fixed-schedule job request at ohio (a case file's job)."""
    out = {
        "name": name,
        "site": "ohio",
        "gpu_model": "H100",
        "gpus": 5000,
        "iteration_period_s": 2.0,
        "duty": 0.8,
    }
    out.update(fields)
    return out


def body(key: str, **fields: Any) -> dict[str, Any]:
    """An admission request with its idempotency key."""
    return {"idempotency_key": key, "job": job(**fields)}


@dataclass
class Tokens:
    viewer: str
    scheduler: str
    admin: str

    def header(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {getattr(self, role)}"}


def make_tokens(db) -> Tokens:
    """A token of each role, named after it (``viewer-1`` ...)."""
    from advisor.service.auth import create_token

    with db.write() as s:
        return Tokens(
            viewer=create_token(s, "viewer", "viewer-1"),
            scheduler=create_token(s, "scheduler", "slurm-1"),
            admin=create_token(s, "admin", "ops-1"),
        )


def one_job_deviation_mhz(request_job: dict[str, Any]) -> dict[tuple[str, str], float]:
    """One job's deviation per (mode, area) on the served case, from the screen of a case that
    holds only it (its own row of the job table) [mHz]."""
    data = copy.deepcopy(load_case(CASE).model_dump(mode="json", exclude_none=True))
    data["jobs"] = [request_job]
    rows = screen(case_from_dict(data)).jobs
    return {(r.mode, r.area): float(r.deviation_mhz) for r in rows.itertuples()}


def envelope_fit(request_job: dict[str, Any]) -> tuple[int, float]:
    """How many identical copies of a fixed job fit under the envelope rule, written out:
    the fleet's deviation on a row is the sum of every job's (criterion.fleet_deviation_hz,
    ``envelope``: every line of every job adds), so n copies deviate n·d₁ and fit while
    n·d₁ ≤ limit on every row: k = min over rows of ⌊limit / d₁⌋. Also the smallest distance
    of limit / d₁ to a whole number on the binding row (the test's guard against a tie)."""
    limit = load_case(CASE).max_deviation_mhz
    ratios = [limit / d for d in one_job_deviation_mhz(request_job).values() if d > 0]
    ratio = min(ratios)
    return math.floor(ratio), abs(ratio - round(ratio))


def case_path() -> Path:
    """The served case's file."""
    from advisor.case import packaged_cases

    return packaged_cases()[CASE]
