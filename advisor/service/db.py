"""The service's tables, its engine and the lock every reservation takes on the fleet.

One ``fleet`` row (id 1) holds what the whole fleet shares: the grid scenario of "now" and the
margins of the running fleet as last screened; ``jobs`` the running fleet (each job as it runs,
fixed); ``decisions`` the audit, one row per decision with its idempotency key; ``tokens`` the
bearer tokens by their SHA-256.

Reservations serialise on the fleet: on SQLite every writing transaction starts with
``BEGIN IMMEDIATE`` (the database's one write lock, taken before anything is read, so the screen
inside it sees the fleet no one else is changing); on PostgreSQL :func:`lock_fleet` takes
``SELECT ... FOR UPDATE`` on the fleet row. Either way two requests racing for the last margin
are screened one after the other.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    DateTime,
    ForeignKey,
    Integer,
    String,
    create_engine,
    event,
    select,
)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker
from sqlalchemy.types import TypeDecorator

__all__ = [
    "DEFAULT_DB_URL",
    "Base",
    "Database",
    "DecisionRow",
    "FleetRow",
    "JobRow",
    "TokenRow",
    "fleet_row",
    "lock_fleet",
    "utc_now",
]

#: The database when ``--db`` is not given: an SQLite file in the working directory.
DEFAULT_DB_URL = "sqlite:///advisor-serve.db"

#: How long a writer waits for SQLite's write lock before failing [ms].
SQLITE_BUSY_TIMEOUT_MS = 30_000


def utc_now() -> dt.datetime:
    """The time now, in UTC, to the microsecond."""
    return dt.datetime.now(dt.timezone.utc)


class UtcDateTime(TypeDecorator):
    """A timestamp stored as UTC and read back timezone-aware (SQLite keeps no zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            msg = "naive datetime given to a UTC column"
            raise ValueError(msg)
        return value.astimezone(dt.timezone.utc)

    def process_result_value(self, value: dt.datetime | None, dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=dt.timezone.utc)
        return value.astimezone(dt.timezone.utc)


class Base(DeclarativeBase):
    """The declarative base of the service's tables."""


class FleetRow(Base):
    """The one row the fleet's reservations lock; the scenario and the margins of now."""

    __tablename__ = "fleet"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    #: ``{"hour": str|None, "values": {column: float}}``: the grid's current hour (the sweep's
    #: scenario columns), or empty for the case's own modes.
    scenario: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    #: The running fleet's margins per (mode, area) as last screened (``fleet_margins``).
    margins: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    #: Bumped by every change of the fleet or the scenario.
    version: Mapped[int] = mapped_column(Integer, default=0)
    updated_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=utc_now)


class JobRow(Base):
    """A running job: as it runs (fixed) and as it was requested (with its knob)."""

    __tablename__ = "jobs"

    job_id: Mapped[str] = mapped_column(String(255), primary_key=True)
    #: The fixed job as it runs (``Decision.job``, resized by PATCH), case-file fields.
    job: Mapped[dict[str, Any]] = mapped_column(JSON)
    #: The request as posted (the owner's knob, for the optimiser's re-plan).
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    decision_id: Mapped[int] = mapped_column(ForeignKey("decisions.id"))
    admitted_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=utc_now)


class DecisionRow(Base):
    """One decision, for the compliance file: inputs, case hash, version, margins, actor."""

    __tablename__ = "decisions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    #: ``admission``, ``resize`` or ``release``.
    kind: Mapped[str] = mapped_column(String(16))
    #: The client's key (admissions); unique, so a retry finds the decision it made.
    idempotency_key: Mapped[str | None] = mapped_column(String(255), unique=True, nullable=True)
    #: SHA-256 of the request body's canonical JSON: the same key with another body is refused.
    request_sha256: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    job_id: Mapped[str | None] = mapped_column(String(255), nullable=True, index=True)
    outcome: Mapped[str] = mapped_column(String(16), index=True)
    #: The response body as first given (``replayed`` false).
    response: Mapped[dict[str, Any]] = mapped_column(JSON)
    margins: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    case_hash: Mapped[str] = mapped_column(String(64))
    advisor_version: Mapped[str] = mapped_column(String(32))
    actor: Mapped[str] = mapped_column(String(255))
    created_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=utc_now, index=True)


class TokenRow(Base):
    """A bearer token, by the SHA-256 of its text (the text itself is never stored)."""

    __tablename__ = "tokens"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime] = mapped_column(UtcDateTime, default=utc_now)


def _sqlite_pragmas(engine: Engine) -> None:
    """SQLite: WAL (readers do not wait for the writer), a busy timeout, and ``BEGIN IMMEDIATE``
    on every transaction of a connection asked ``immediate`` (the writers')."""

    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn, record) -> None:
        dbapi_conn.isolation_level = None  # pysqlite's own BEGIN off: we emit ours
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn) -> None:
        immediate = conn.get_execution_options().get("immediate", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


class Database:
    """The engine of a database URL and its sessions.

    Parameters
    ----------
    url : str
        A SQLAlchemy URL: ``sqlite:///FILE`` (the default, :data:`DEFAULT_DB_URL`) or
        ``postgresql+psycopg://USER@HOST/DB``.
    """

    def __init__(self, url: str = DEFAULT_DB_URL) -> None:
        self.url = url
        parsed = make_url(url)
        self.dialect = parsed.get_backend_name()
        if self.dialect == "sqlite":
            database = parsed.database or ""
            if database in ("", ":memory:"):
                msg = "an in-memory SQLite database is not shared between connections; give a file"
                raise ValueError(msg)
            folder = Path(database).resolve().parent
            if not folder.is_dir():
                msg = f"no such folder for the database file: {folder}"
                raise ValueError(msg)
            self.engine = create_engine(url, connect_args={"check_same_thread": False})
            _sqlite_pragmas(self.engine)
        else:
            self.engine = create_engine(url, pool_pre_ping=True)
        self._reader = sessionmaker(self.engine, expire_on_commit=False)
        self._writer = sessionmaker(
            self.engine.execution_options(immediate=True), expire_on_commit=False
        )
        # SQLite: this process's writers wait on a lock of their own (woken when it is
        # released) before asking SQLite's write lock, whose busy handler makes a waiting writer
        # sleep and poll (up to 100 ms a try), so that under a burst some wait seconds
        # while others go by. Other processes on the same file still wait on SQLite's lock.
        # The wait is bounded as SQLite's is (:data:`SQLITE_BUSY_TIMEOUT_MS`).
        self._local_writer = threading.Lock() if self.dialect == "sqlite" else None

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        """A session for reading (no lock taken), closed on leaving."""
        with self._reader() as session:
            yield session

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        """A transaction that changes the fleet: committed on leaving without error, rolled
        back on an error. On SQLite it holds the write lock from its first statement."""
        with self._local_write_turn(), self._writer() as session, session.begin():
            yield session

    @contextlib.contextmanager
    def _local_write_turn(self) -> Iterator[None]:
        """This process's turn to write (SQLite), waited for at most the busy timeout.

        Raises
        ------
        sqlalchemy.exc.OperationalError
            When the turn does not come in time (the service answers 503, as for SQLite's own
            "database is locked").
        """
        lock = self._local_writer
        if lock is None:
            yield
            return
        if not lock.acquire(timeout=SQLITE_BUSY_TIMEOUT_MS / 1000):
            raise OperationalError(
                "BEGIN IMMEDIATE",
                None,
                sqlite3.OperationalError(
                    f"database is locked: no turn to write in {SQLITE_BUSY_TIMEOUT_MS} ms"
                ),
            )
        try:
            yield
        finally:
            lock.release()

    def dispose(self) -> None:
        """Close the engine's connections."""
        self.engine.dispose()


def lock_fleet(session: Session) -> FleetRow:
    """The fleet row, locked for this transaction (the first migration inserts it).

    PostgreSQL: ``SELECT ... FOR UPDATE`` (a racing reservation waits here until this one
    commits). SQLite: the transaction already holds the write lock (``BEGIN IMMEDIATE``).
    """
    return session.execute(select(FleetRow).where(FleetRow.id == 1).with_for_update()).scalar_one()


def fleet_row(session: Session) -> FleetRow:
    """The fleet row, read without a lock."""
    return session.execute(select(FleetRow).where(FleetRow.id == 1)).scalar_one()
