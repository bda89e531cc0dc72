"""The first schema: fleet (its one row), jobs, decisions, tokens.

Revision ID: 0001
Revises:
Create Date: 2026-12-25
"""

from __future__ import annotations

import datetime as dt

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

TIME = sa.DateTime(timezone=True)


def upgrade() -> None:
    fleet = op.create_table(
        "fleet",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scenario", sa.JSON, nullable=False),
        sa.Column("margins", sa.JSON, nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("updated_at", TIME, nullable=False),
    )
    op.create_table(
        "decisions",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("idempotency_key", sa.String(255), nullable=True, unique=True),
        sa.Column("request_sha256", sa.String(64), nullable=False),
        sa.Column("request", sa.JSON, nullable=False),
        sa.Column("job_id", sa.String(255), nullable=True, index=True),
        sa.Column("outcome", sa.String(16), nullable=False, index=True),
        sa.Column("response", sa.JSON, nullable=False),
        sa.Column("margins", sa.JSON, nullable=False),
        sa.Column("case_hash", sa.String(64), nullable=False),
        sa.Column("advisor_version", sa.String(32), nullable=False),
        sa.Column("actor", sa.String(255), nullable=False),
        sa.Column("created_at", TIME, nullable=False, index=True),
    )
    op.create_table(
        "jobs",
        sa.Column("job_id", sa.String(255), primary_key=True),
        sa.Column("job", sa.JSON, nullable=False),
        sa.Column("request", sa.JSON, nullable=False),
        sa.Column("decision_id", sa.Integer, sa.ForeignKey("decisions.id"), nullable=False),
        sa.Column("admitted_at", TIME, nullable=False),
    )
    op.create_table(
        "tokens",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(255), nullable=False),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", TIME, nullable=False),
    )
    now = dt.datetime.now(dt.timezone.utc)
    op.bulk_insert(
        fleet, [{"id": 1, "scenario": {}, "margins": [], "version": 0, "updated_at": now}]
    )


def downgrade() -> None:
    op.drop_table("tokens")
    op.drop_table("jobs")
    op.drop_table("decisions")
    op.drop_table("fleet")
