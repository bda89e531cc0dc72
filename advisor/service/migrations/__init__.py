"""The service's schema migrations (Alembic), run by :func:`upgrade` at start-up.

They live inside the package, so an installed wheel migrates its database without an
``alembic.ini``: the configuration is built here, in code.

Several processes may start on one empty database at once (replicas, ``--workers``, a
``token create`` beside them): :func:`upgrade` holds a database-wide lock for the whole migration
(:func:`migration_lock`), so the first migrates and the others wait, then find the head and do
nothing. Alembic takes no lock of its own. On PostgreSQL the lock is a session-level advisory
lock (:data:`LOCK_KEY`) held by a connection of its own, beside the one Alembic migrates on (a
lock of the migration's own transaction would be dropped by a migration that commits part-way,
``autocommit_block``); it goes with that connection's session should the process die. On SQLite
it is an exclusive ``flock`` of a file beside the database (:func:`lock_file`), which the kernel
drops when the process dies. Either is waited for at most a bounded time
(:data:`LOCK_TIMEOUT_S`), then :class:`MigrationLockTimeout`.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import text
from sqlalchemy.engine import Connection, Engine

__all__ = [
    "LOCK_KEY",
    "LOCK_NAME",
    "LOCK_TIMEOUT_S",
    "MigrationLockTimeout",
    "config",
    "current_revision",
    "head_revision",
    "lock_file",
    "migration_lock",
    "upgrade",
]

HERE = Path(__file__).resolve().parent

#: What the migration lock is named after.
LOCK_NAME = "advisor serve migrations"
#: The PostgreSQL advisory lock's key (a signed 64-bit integer, one per database): the first
#: eight bytes of SHA-256(:data:`LOCK_NAME`) read big-endian and signed
#: (``int.from_bytes(hashlib.sha256(LOCK_NAME.encode()).digest()[:8], "big", signed=True)``,
#: which the tests check), so that it names the service's migrations in ``pg_locks``.
LOCK_KEY = 8221630247505829289
#: Most seconds :func:`upgrade` waits for another process's migration, by default.
LOCK_TIMEOUT_S = 600.0
#: Seconds between two attempts at a lock another process holds.
LOCK_POLL_S = 0.05
#: The suffix of the lock file beside an SQLite database file.
LOCK_FILE_SUFFIX = ".migrate.lock"

log = logging.getLogger(__name__)


class MigrationLockTimeout(TimeoutError, ValueError):
    """Another process held the migration lock of the database longer than the wait allowed.

    A :class:`ValueError` too, so that the commands report it as they report a ``--db`` that
    cannot be used (its message, exit code 2).
    """


def config(engine: Engine) -> Config:
    """An Alembic configuration of these migrations on ``engine`` (no ini file)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(HERE))
    cfg.attributes["engine"] = engine
    return cfg


def upgrade(engine: Engine, timeout_s: float | None = None) -> None:
    """Migrate the database of ``engine`` to the head revision (nothing to do when there),
    holding the database's migration lock throughout (:func:`migration_lock`).

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
        The database (SQLite file or PostgreSQL).
    timeout_s : float, optional
        Most seconds to wait for the lock while another process migrates [s];
        :data:`LOCK_TIMEOUT_S` when not given.

    Raises
    ------
    MigrationLockTimeout
        When the lock is not had within ``timeout_s``; nothing was migrated by this call.
    """
    with migration_lock(engine, LOCK_TIMEOUT_S if timeout_s is None else timeout_s):
        command.upgrade(config(engine), "head")


def head_revision(engine: Engine) -> str | None:
    """The newest revision of these migrations."""
    return ScriptDirectory.from_config(config(engine)).get_current_head()


def current_revision(engine: Engine) -> str | None:
    """The revision the database is at (None: never migrated)."""
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def lock_file(engine: Engine) -> Path | None:
    """The lock file of an SQLite database (``<database file>.migrate.lock``, beside it), or
    None for an in-memory database (one connection's own: nothing to serialise) and for other
    databases."""
    url = engine.url
    if url.get_backend_name() != "sqlite":
        return None
    database = url.database or ""
    if database.startswith("file:"):  # a URI filename (``?uri=true``), its query in url.query
        if url.query.get("mode") == "memory":
            return None
        database = database.removeprefix("file:").split("?", 1)[0]
    if database in ("", ":memory:"):
        return None
    return Path(database).resolve().with_name(Path(database).name + LOCK_FILE_SUFFIX)


@contextlib.contextmanager
def migration_lock(engine: Engine, timeout_s: float = LOCK_TIMEOUT_S) -> Iterator[None]:
    """Hold the database's migration lock (one holder at a time across processes and hosts)
    for the ``with`` block, waiting at most ``timeout_s`` for it.

    PostgreSQL: ``pg_try_advisory_lock(LOCK_KEY)`` on a connection of its own (autocommit), tried
    every :data:`LOCK_POLL_S` until had, released by ``pg_advisory_unlock`` on leaving (or by the
    end of that session). SQLite file: ``flock(LOCK_EX | LOCK_NB)`` of :func:`lock_file`, tried
    the same way. In-memory SQLite and other databases: no lock.

    Parameters
    ----------
    engine : sqlalchemy.engine.Engine
        The database.
    timeout_s : float
        Most seconds to wait [s]; finite and positive.

    Raises
    ------
    ValueError
        For a ``timeout_s`` that is not finite and positive, or a lock file that cannot be
        opened.
    MigrationLockTimeout
        When the lock is not had within ``timeout_s``.
    """
    if not 0 < timeout_s < float("inf"):
        msg = f"the migration lock's timeout_s must be finite and positive, not {timeout_s!r}"
        raise ValueError(msg)
    if engine.url.get_backend_name() == "postgresql":
        with _advisory_lock(engine, timeout_s):
            yield
        return
    path = lock_file(engine)
    if path is None:
        yield
        return
    with _file_lock(path, timeout_s):
        yield


def _wait_for(attempt: Callable[[], bool], timeout_s: float, database: str, lock: str) -> None:
    """Call ``attempt`` until it returns True (the lock had), at most ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    waited = False
    while not attempt():
        left = deadline - time.monotonic()
        if left <= 0:
            msg = (
                f"the schema migration of {database} waited {timeout_s:g} s for {lock}, which "
                "another process holds while it migrates; start again once that process has "
                "finished (or ended)"
            )
            raise MigrationLockTimeout(msg)
        if not waited:
            log.info("waiting up to %g s for %s of %s", timeout_s, lock, database)
            waited = True
        time.sleep(min(LOCK_POLL_S, left))


@contextlib.contextmanager
def _advisory_lock(engine: Engine, timeout_s: float) -> Iterator[None]:
    """PostgreSQL's session-level advisory lock :data:`LOCK_KEY` on a connection of its own."""
    database = engine.url.render_as_string(hide_password=True)
    lock = f"the advisory lock {LOCK_KEY} ({LOCK_NAME!r})"
    conn = engine.connect().execution_options(isolation_level="AUTOCOMMIT")
    try:
        _wait_for(lambda: _try_advisory_lock(conn), timeout_s, database, lock)
    except BaseException:
        conn.close()
        raise
    try:
        yield
    finally:
        try:
            conn.execute(text("SELECT pg_advisory_unlock(:key)"), {"key": LOCK_KEY})
        except Exception:  # the session is gone, and its lock with it
            conn.invalidate()
        conn.close()


def _try_advisory_lock(conn: Connection) -> bool:
    """One attempt at the advisory lock (True: had)."""
    query = text("SELECT pg_try_advisory_lock(:key)")
    return bool(conn.execute(query, {"key": LOCK_KEY}).scalar())


@contextlib.contextmanager
def _file_lock(path: Path, timeout_s: float) -> Iterator[None]:
    """An exclusive ``flock`` of ``path`` (created if missing, never removed: removing it would
    let a waiter lock a file the next process no longer opens)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as err:
        msg = f"cannot open the migration lock file {path}: {err.strerror}"
        raise ValueError(msg) from None
    try:
        database = str(path.with_name(path.name.removesuffix(LOCK_FILE_SUFFIX)))
        _wait_for(lambda: _try_file_lock(fd), timeout_s, database, f"the lock file {path}")
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _try_file_lock(fd: int) -> bool:
    """One attempt at the exclusive ``flock`` of ``fd`` (True: had)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True
