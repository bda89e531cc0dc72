"""The status page at ``/``: the running fleet's margin per mode and area, its jobs and the last
decisions, from the database (no state in the process)."""

from __future__ import annotations

import datetime as dt
import math
from functools import cache
from importlib import resources
from typing import Any

import jinja2

from .. import __version__
from . import audit
from .db import Database, fleet_row

__all__ = ["LAST_DECISIONS", "render_status", "status_data"]

#: Decisions shown on the page, newest last.
LAST_DECISIONS = 20


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.4g}"
    return str(value)


def _short(when: str) -> str:
    """An ISO 8601 UTC time to the second, for the page (``2026-12-25 06:53:48``)."""
    return when[:19].replace("T", " ")


@cache
def _template() -> jinja2.Template:
    text = (resources.files(__package__) / "templates" / "status.html").read_text("utf-8")
    env = jinja2.Environment(autoescape=True, keep_trailing_newline=True)
    env.globals["fmt"] = _fmt
    env.globals["short"] = _short
    return env.from_string(text)


def status_data(db: Database, case_name: str, case_hash: str) -> dict[str, Any]:
    """What the page shows, as plain data."""
    from .admit import running_rows

    with db.read() as s:
        fleet = fleet_row(s)
        jobs = [
            {"job_id": row.job_id, "job": row.job, "admitted_at": audit.iso(row.admitted_at)}
            for row in running_rows(s)
        ]
        last = audit.decisions(s, limit=LAST_DECISIONS)
        margins = list(fleet.margins)
        scenario = dict(fleet.scenario or {})
        version = fleet.version
    finite = [i for i, r in enumerate(margins) if r.get("margin_mhz") is not None]
    binding = min(finite, key=lambda i: margins[i]["margin_mhz"]) if finite else -1
    return {
        "case_name": case_name,
        "case_hash": case_hash,
        "version": __version__,
        "fleet_version": version,
        "scenario_hour": scenario.get("hour"),
        "scenario_values": scenario.get("values") or {},
        "margins": margins,
        "binding_index": binding,
        "jobs": jobs,
        "decisions": last,
        "now": audit.iso(dt.datetime.now(dt.timezone.utc)),
    }


def render_status(data: dict[str, Any]) -> str:
    """The page's HTML (every value escaped)."""
    return _template().render(**data)
