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

Group commit (:meth:`Database.batched`): the writes of one process queue; whichever request
thread holds the process's writer lock takes every write pending, locks the fleet once, runs
them one after the other in one transaction, commits once and only then hands each its answer.
One commit (one ``fsync``) is shared by the batch; no answer is given before the commit that
holds it. :meth:`Database.abatched` is the same for a coroutine: its write joins the same
queue, and one writer thread of the process commits the batches while the event loop goes on
reading requests (no thread per waiting request).
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import json
import logging
import sqlite3
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import orjson
from sqlalchemy import (
    JSON,
    DateTime,
    ForeignKey,
    Integer,
    String,
    bindparam,
    create_engine,
    event,
    select,
    update,
)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker
from sqlalchemy.types import TypeDecorator

T = TypeVar("T")

log = logging.getLogger("advisor.service")

__all__ = [
    "DEFAULT_DB_URL",
    "Base",
    "Database",
    "DecisionRow",
    "FleetRow",
    "FleetState",
    "JobRow",
    "Refusal",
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
    #: The client's key (admissions, and resizes given one); unique, so a retry finds the
    #: decision it made.
    idempotency_key: Mapped[str | None] = mapped_column(String(255), unique=True, nullable=True)
    #: SHA-256 of the request body's canonical JSON: the same key with another body is refused.
    request_sha256: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    job_id: Mapped[str | None] = mapped_column(String(255), nullable=True, index=True)
    outcome: Mapped[str] = mapped_column(String(16), index=True)
    #: The response body as first given (``replayed`` false), less its ``decision_id`` and
    #: ``created_at``: this row's ``id`` and ``created_at`` (``admit._response`` joins them).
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


#: orjson's options for the columns and answers: numpy values and non-str keys as the
#: standard library's encoder took them.
ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def json_bytes(value: Any) -> bytes:
    """``value`` as JSON (orjson, compact). Non-finite numbers are written as null (JSON has
    none; the values here have been through ``jsonable``, which does the same); a value orjson
    does not take (an integer beyond 64 bits, an unknown type) goes through ``jsonable`` and
    the standard library's encoder, so nothing it wrote before is refused now."""
    try:
        return orjson.dumps(value, option=ORJSON_OPTIONS)
    except TypeError:
        from ..jsonable import jsonable

        return json.dumps(jsonable(value), default=str).encode("utf-8")


def _json_text(value: Any) -> str:
    """A JSON column's text (:func:`json_bytes`)."""
    return json_bytes(value).decode("utf-8")


def _json_value(text: str) -> Any:
    """A JSON column's value; a row an older version wrote with a ``NaN`` token (the standard
    library's encoder allows it, JSON does not) is still read, by the standard library."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


#: The JSON columns' encoder and decoder (every row of the audit holds several).
_JSON_CODEC = {"json_serializer": _json_text, "json_deserializer": _json_value}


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
            self.engine = create_engine(
                url, connect_args={"check_same_thread": False}, **_JSON_CODEC
            )
            _sqlite_pragmas(self.engine)
        else:
            self.engine = create_engine(url, pool_pre_ping=True, **_JSON_CODEC)
        self._reader = sessionmaker(self.engine, expire_on_commit=False)
        self._writer = sessionmaker(
            self.engine.execution_options(immediate=True), expire_on_commit=False
        )
        # This process's writers queue on a lock of their own before asking the database's
        # (SQLite's write lock, whose busy handler makes a waiting writer sleep and poll up to
        # 100 ms a try; PostgreSQL's lock of the fleet row): one transaction of this process
        # at a time, which :meth:`batched` fills with every write pending. Other processes on
        # the same database still wait on the database's lock. The wait is bounded as
        # SQLite's is (:data:`SQLITE_BUSY_TIMEOUT_MS`).
        self._local_writer = threading.Lock()
        self._pending_lock = threading.Lock()
        self._pending: list[_Pending] = []
        #: Transactions :meth:`batched` committed or rolled back, and the writes they held
        #: (their ratio is the mean batch; ``/metrics`` shows both).
        self.batches = 0
        self.batched_writes = 0
        # abatched's one writer thread (made on first use) and whether a drain is queued on it
        self._drainer: ThreadPoolExecutor | None = None
        self._drain_queued = False
        self._closed = False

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
        """This process's turn to write, waited for at most the busy timeout.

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
            raise _no_turn()
        try:
            yield
        finally:
            lock.release()

    def batched(self, op: Callable[[Session], T]) -> T:
        """Run ``op(session)`` in a writing transaction shared with the other writes pending in
        this process (group commit), and return its value once that transaction is committed.

        The writes of a batch run one after the other, in the order they came, each seeing the
        database (and the fleet kept in memory) as the earlier ones left it. A write that
        refuses raises :class:`Refusal` before it has written anything, so the others stand;
        any other error rolls the batch back and each of its writes is run again alone, so a
        fault fails only the request that met it.

        Raises
        ------
        Exception
            What ``op`` raised (a :class:`Refusal`: 404, 409, 422), or what its transaction's
            commit raised (then nothing of it was made).
        """
        mine = _Pending(op)
        with self._pending_lock:
            self._pending.append(mine)
        lock = self._local_writer
        if not lock.acquire(timeout=SQLITE_BUSY_TIMEOUT_MS / 1000):
            with self._pending_lock:
                if any(entry is mine for entry in self._pending):  # not taken: withdrawn
                    self._pending = [entry for entry in self._pending if entry is not mine]
                    raise _no_turn()
            lock.acquire()  # a batch under way holds it: its answer comes as that batch ends
        try:
            if not mine.done:  # no other thread took it: this one commits what is pending
                self._commit_pending()
        finally:
            lock.release()
        return mine.outcome()

    async def abatched(self, op: Callable[[Session], T]) -> T:
        """:meth:`batched` for a coroutine: ``op(session)`` joins the pending writes, and this
        coroutine waits for the commit that holds it without holding a thread.

        The batches are committed by one writer thread of this process (or by a request
        thread of :meth:`batched` that takes its turn first: both take every write pending,
        in the order they came), so the event loop reads further requests meanwhile, and the
        writes that arrive during one batch's transaction form the next.

        A waiter cancelled (its request abandoned, a shutdown) withdraws its write if no batch
        has taken it yet, so nothing is written; a write a batch has taken is committed or
        fails as its batch does, and its outcome is logged then (the audit has it, and a retry
        with its idempotency key returns it).

        Raises
        ------
        Exception
            As :meth:`batched`; an ``OperationalError`` when the writer's turn does not come
            within the busy timeout; ``RuntimeError`` once the database is disposed.
        """
        loop = asyncio.get_running_loop()
        done = loop.create_future()

        def wake() -> None:
            loop.call_soon_threadsafe(_resolve, done)

        mine = _Pending(op, on_done=wake)
        with self._pending_lock:
            if self._closed:
                msg = "the database is disposed: no more writes"
                raise RuntimeError(msg)
            self._pending.append(mine)
            queue = not self._drain_queued
            self._drain_queued = True
            if self._drainer is None:
                self._drainer = ThreadPoolExecutor(1, thread_name_prefix="advisor-writer")
            drainer = self._drainer
        if queue:
            try:
                drainer.submit(self._drain).add_done_callback(_log_failure)
            except RuntimeError:  # shut down meanwhile: withdrawn, the queue left drainable
                with self._pending_lock:
                    self._pending = [e for e in self._pending if e is not mine]
                    self._drain_queued = False
                raise
        try:
            await asyncio.shield(done)
        except asyncio.CancelledError:
            with self._pending_lock:
                if any(e is mine for e in self._pending):  # not taken: withdrawn
                    self._pending = [e for e in self._pending if e is not mine]
                    raise
            done.add_done_callback(lambda _: _log_orphan(mine))
            raise
        return mine.outcome()

    def _drain(self) -> None:
        """The writer thread's turn: commit every write pending, in one transaction.

        When the turn does not come within the busy timeout, every coroutine's write pending
        then fails with the busy error (503, retry with the same key), also one queued a moment
        before; the threads' writes wait on their own timeouts."""
        lock = self._local_writer
        if not lock.acquire(timeout=SQLITE_BUSY_TIMEOUT_MS / 1000):
            with self._pending_lock:
                waiting = [e for e in self._pending if e.on_done is not None]
                self._pending = [e for e in self._pending if e.on_done is None]
                self._drain_queued = False
            for entry in waiting:
                entry.error, entry.done = _no_turn(), True
            _notify(waiting)
            return
        try:
            self._commit_pending()
        finally:
            lock.release()

    def _commit_pending(self) -> None:
        """Holding the writer's turn: every write pending, in one transaction (counted for
        ``/metrics``); a drain queued meanwhile then finds nothing."""
        with self._pending_lock:
            batch, self._pending = self._pending, []
            self._drain_queued = False
        if batch:
            self.batches += 1
            self.batched_writes += len(batch)
            self._commit(batch)

    def _commit(self, batch: list[_Pending]) -> None:
        """One transaction for ``batch``, one commit; every entry marked done (with its value
        or its error) whatever happens."""
        try:
            with self._writer() as session, session.begin():
                lock_fleet(session)  # once for the batch
                for entry in batch:
                    try:
                        entry.value = entry.op(session)
                    except Refusal as err:  # nothing written: the others go on
                        entry.error = err
        except Exception as err:
            if len(batch) == 1:
                batch[0].value, batch[0].error = None, err
            else:  # rolled back: each again in a transaction of its own
                for entry in batch:
                    entry.value, entry.error = None, None
                    self._commit([entry])
        finally:
            for entry in batch:
                entry.done = True
            _notify(batch)  # every entry done first: a failing waker cannot strand the rest

    def dispose(self) -> None:
        """Close the engine's connections, after the writer thread's last batch (no write is
        taken after this: :meth:`abatched` raises)."""
        with self._pending_lock:
            self._closed = True
            drainer, self._drainer = self._drainer, None
        if drainer is not None:
            drainer.shutdown(wait=True)
        self.engine.dispose()


def _no_turn() -> OperationalError:
    """The error of a writer whose turn did not come within the busy timeout (the service
    answers 503, as for SQLite's own "database is locked")."""
    return OperationalError(
        "BEGIN IMMEDIATE",
        None,
        sqlite3.OperationalError(
            f"database is locked: no turn to write in {SQLITE_BUSY_TIMEOUT_MS} ms"
        ),
    )


def _notify(entries: list[_Pending]) -> None:
    """Call each done entry's waker; one that fails (its event loop closed) is logged and the
    others still called."""
    for entry in entries:
        if entry.on_done is None:
            continue
        try:
            entry.on_done()
        except Exception:
            log.exception("could not wake the request of a finished write")


def _log_failure(future) -> None:
    """The writer thread's run, if it raised (else nothing): logged, never lost."""
    if not future.cancelled() and future.exception() is not None:
        log.error("the writer thread failed", exc_info=future.exception())


def _log_orphan(entry: _Pending) -> None:
    """A write whose request was abandoned after a batch took it: what became of it."""
    if entry.error is not None:
        log.warning("an abandoned request's write failed: %s", type(entry.error).__name__)
        return
    value = entry.value if isinstance(entry.value, dict) else {}
    log.info(
        "decision %s: %s %s, committed after its request was abandoned",
        value.get("decision_id", "-"),
        value.get("outcome", "released" if value.get("released") else "-"),
        value.get("job_id") or "-",
    )


def _resolve(done: asyncio.Future) -> None:
    """Wake the coroutine waiting on ``done`` (unless it was cancelled meanwhile)."""
    if not done.done():
        done.set_result(None)


class Refusal(Exception):
    """A write that refuses its request, raised before it has written anything (so a batch's
    other writes stand: :meth:`Database.batched`)."""


class _Pending:
    """A write waiting for its batch: the operation, then its value or its error; ``on_done``
    (a coroutine's waiter) is called once it is done."""

    __slots__ = ("done", "error", "on_done", "op", "value")

    def __init__(
        self, op: Callable[[Session], Any], on_done: Callable[[], None] | None = None
    ) -> None:
        self.op = op
        self.value: Any = None
        self.error: BaseException | None = None
        self.done = False
        self.on_done = on_done

    def outcome(self) -> Any:
        if self.error is not None:
            raise self.error
        return self.value


@dataclass
class FleetState:
    """The fleet row as a writing transaction holds it (:func:`lock_fleet`): read once with
    Core, changed in memory by each write of a batch, written back once before the commit
    (one ``UPDATE``, only if its version moved)."""

    scenario: dict[str, Any]
    margins: list[dict[str, Any]]
    version: int
    updated_at: dt.datetime
    read_version: int = -1


_FLEET = FleetRow.__table__
# built once (neither the statement nor its cache key per transaction)
_LOCK_FLEET = (
    select(_FLEET.c.scenario, _FLEET.c.margins, _FLEET.c.version, _FLEET.c.updated_at)
    .where(_FLEET.c.id == 1)
    .with_for_update()
)
_SAVE_FLEET = (
    update(_FLEET)
    .where(_FLEET.c.id == 1)
    .values(
        scenario=bindparam("b_scenario"),
        margins=bindparam("b_margins"),
        version=bindparam("b_version"),
        updated_at=bindparam("b_updated_at"),
    )
)


def lock_fleet(session: Session) -> FleetState:
    """The fleet row, locked for this transaction (the first migration inserts it); read once
    per transaction (a batch of writes locks it once), written back before its commit.

    PostgreSQL: ``SELECT ... FOR UPDATE`` (a racing reservation waits here until this one
    commits). SQLite: the transaction already holds the write lock (``BEGIN IMMEDIATE``).
    """
    transaction = session.get_transaction()
    kept = session.info.get("locked_fleet")
    if kept is not None and kept[0] is transaction:
        return kept[1]
    row = session.connection().execute(_LOCK_FLEET).one()
    state = FleetState(
        scenario=row.scenario or {},
        margins=row.margins or [],
        version=row.version,
        updated_at=row.updated_at,
        read_version=row.version,
    )
    session.info["locked_fleet"] = (transaction, state)
    return state


@event.listens_for(Session, "before_commit")
def _save_fleet(session: Session) -> None:
    """Write the locked fleet back (once per transaction) if a write changed it."""
    kept = session.info.get("locked_fleet")
    if kept is None or kept[0] is not session.get_transaction():
        return
    state = kept[1]
    if state.version != state.read_version:
        session.connection().execute(
            _SAVE_FLEET,
            {
                "b_scenario": state.scenario,
                "b_margins": state.margins,
                "b_version": state.version,
                "b_updated_at": state.updated_at,
            },
        )
        state.read_version = state.version


@event.listens_for(Session, "after_soft_rollback")
def _forget_fleet(session: Session, previous_transaction) -> None:
    """A rolled-back transaction's fleet is not kept."""
    if not session.in_transaction():
        session.info.pop("locked_fleet", None)


def fleet_row(session: Session) -> FleetRow:
    """The fleet row, read without a lock."""
    return session.execute(select(FleetRow).where(FleetRow.id == 1)).scalar_one()
