"""The record of every decision, for the compliance file.

Each decision row holds its inputs (the request's JSON), the case's hash, the advisor's version,
the margin per mode and area after it, who asked (the token's name), the outcome and the time
(UTC). :func:`decisions` lists them (``GET /v1/decisions?since=``), :func:`export_csv` writes them
as one CSV file, whole or not at all (:mod:`advisor.files`).
"""

from __future__ import annotations

import datetime as dt
import io
import json
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..errors import CaseError
from ..files import write_csv, write_text_atomic
from .db import DecisionRow

__all__ = ["CSV_COLUMNS", "decision_json", "decisions", "export_csv", "iso", "parse_since"]

#: Columns of the exported CSV, in order.
CSV_COLUMNS = [
    "decision_id",
    "created_at",
    "kind",
    "outcome",
    "job_id",
    "actor",
    "case_hash",
    "advisor_version",
    "idempotency_key",
    "scenario_json",
    "binding_mode",
    "binding_area",
    "binding_margin_mhz",
    "request_json",
    "margins_json",
]


def iso(when: dt.datetime) -> str:
    """ISO 8601 in UTC, to the microsecond (``2026-12-25T06:30:00.123456+00:00``)."""
    return when.astimezone(dt.timezone.utc).isoformat(timespec="microseconds")


def parse_since(text: str | None, source: str = "since") -> dt.datetime | None:
    """An ISO 8601 time (a date, or a time with or without a zone; no zone means UTC).

    Raises
    ------
    CaseError
        Naming ``source`` and the text, when it is no ISO 8601 time.
    """
    if text is None or text == "":
        return None
    try:
        when = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise CaseError.single(
            source, "", "not an ISO 8601 time (e.g. 2026-12-25T06:00:00Z)", text
        ) from None
    return when if when.tzinfo else when.replace(tzinfo=dt.timezone.utc)


def decision_json(row: DecisionRow) -> dict[str, Any]:
    """A decision row as the API lists it."""
    return {
        "decision_id": row.id,
        "created_at": iso(row.created_at),
        "kind": row.kind,
        "outcome": row.outcome,
        "job_id": row.job_id,
        "actor": row.actor,
        "case_hash": row.case_hash,
        "advisor_version": row.advisor_version,
        "idempotency_key": row.idempotency_key,
        "request": row.request,
        "margins": row.margins,
        "binding": row.response.get("binding"),
        "scenario": row.response.get("scenario") or {},
        "reason": row.response.get("reason"),
    }


def decisions(
    session: Session, since: dt.datetime | None = None, limit: int | None = None
) -> list[dict[str, Any]]:
    """Decisions at or after ``since``, oldest first (the last ``limit`` of them if given)."""
    query = select(DecisionRow)
    if since is not None:
        query = query.where(DecisionRow.created_at >= since)
    if limit is not None:
        query = query.order_by(DecisionRow.id.desc()).limit(limit)
        rows = list(session.execute(query).scalars())[::-1]
    else:
        rows = list(session.execute(query.order_by(DecisionRow.id)).scalars())
    return [decision_json(r) for r in rows]


def _csv_row(d: dict[str, Any]) -> dict[str, Any]:
    binding = d.get("binding") or {}
    return {
        **{k: d[k] for k in CSV_COLUMNS if k in d},
        "binding_mode": binding.get("mode", ""),
        "binding_area": binding.get("area", ""),
        "binding_margin_mhz": binding.get("margin_mhz", float("nan")),
        "request_json": json.dumps(d["request"], sort_keys=True),
        "margins_json": json.dumps(d["margins"], sort_keys=True),
        "scenario_json": json.dumps(d["scenario"], sort_keys=True),
        "job_id": d["job_id"] or "",
        "idempotency_key": d["idempotency_key"] or "",
    }


def export_csv(session: Session, path: str | Path, since: dt.datetime | None = None) -> int:
    """Write the decisions at or after ``since`` to ``path`` as CSV, whole or not at all.

    Returns
    -------
    int
        The number of decisions written.
    """
    rows = [_csv_row(d) for d in decisions(session, since)]
    table = pd.DataFrame(rows, columns=CSV_COLUMNS)
    table["binding_margin_mhz"] = table["binding_margin_mhz"].astype(float)
    buf = io.StringIO()
    write_csv(table, buf)
    write_text_atomic(path, buf.getvalue())
    return len(rows)
