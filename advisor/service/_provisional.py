"""PROVISIONAL stand-in for ``advisor.admission`` (the lead's module, landing on main), with the
contract's signatures, so the service is built and tested before it lands. Admit as requested
or defer; no ``admit_changed``. Removed when ``advisor.admission`` is merged."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

from ..case import Case, Job, case_from_dict
from ..errors import CaseError
from ..screen import screen


def fixed_job(job: Job) -> Job:
    """The job pinned at its requested schedule, size and site."""
    return job.model_copy(
        update={
            "iteration_period_s": job.requested_period_s,
            "duty": job.requested_duty,
            "schedule": None,
            "sites": None,
            "min_gpus": None,
        }
    )


def case_hash(case: Case) -> str:
    """SHA-256 of the case's canonical JSON."""
    return hashlib.sha256(case.model_dump_json().encode()).hexdigest()


def _with_jobs(case: Case, jobs: list[Job]) -> Case:
    data = case.model_dump(mode="json", exclude_none=True)
    data["jobs"] = [j.model_dump(mode="json", exclude_none=True) for j in jobs]
    return case_from_dict(data, case.source)


def fleet_margins(case: Case, running: list[Job]) -> list[dict[str, Any]]:
    """Per (mode, area) the running fleet's deviation, limit and margin [mHz]."""
    if not running:
        return [
            {
                "mode": m.name,
                "area": a,
                "deviation_mhz": 0.0,
                "limit_mhz": case.max_deviation_mhz,
                "margin_mhz": case.max_deviation_mhz,
            }
            for m in case.modes
            for a in case.observed_areas
        ]
    fleet = screen(_with_jobs(case, list(running))).fleet
    return [
        {k: r[k] for k in ("mode", "area", "deviation_mhz", "limit_mhz", "margin_mhz")}
        for r in fleet.to_dict("records")
    ]


@dataclass
class Decision:
    outcome: str
    job: Job | None
    reason: str
    margins: list[dict[str, Any]]
    binding: dict[str, Any] | None
    instruction: str | None = None
    safe_windows_s: list[list[float]] = field(default_factory=list)
    change: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "job": None
            if self.job is None
            else self.job.model_dump(mode="json", exclude_none=True),
            "instruction": self.instruction,
            "reason": self.reason,
            "margins": self.margins,
            "binding": self.binding,
            "safe_windows_s": self.safe_windows_s,
            "change": self.change,
        }


def decide(case: Case, running: list[Job], request: Job) -> Decision:
    """Admit the request as asked if the fleet with it stays within every limit, else defer."""
    job = fixed_job(request)
    margins = fleet_margins(case, [*running, job])
    worst = min(margins, key=lambda r: r["margin_mhz"])
    binding = {k: worst[k] for k in ("mode", "area", "margin_mhz")}
    if worst["margin_mhz"] >= 0:
        return Decision("admit", job, "within every limit", margins, binding)
    return Decision("defer", None, "over the limit", margins, binding)


def with_scenario(case: Case, scenario: dict[str, float]) -> Case:
    """The case with its modes and areas at a scenario hour's values."""
    data = case.model_dump(mode="json", exclude_none=True)
    modes = {m["name"]: m for m in data["modes"]}
    for col, value in scenario.items():
        name, _, what = col.rpartition(".")
        if what in ("frequency_hz", "damping_ratio") and name in modes:
            modes[name][what] = value
        elif what == "kinetic_energy_gws" and name in data["areas"]:
            data["areas"][name][what] = value
        else:
            raise CaseError.single("scenario", col, "no such mode or area column", value)
    return case_from_dict(data, case.source)
