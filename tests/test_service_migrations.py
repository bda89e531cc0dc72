"""The schema migrations' lock (issue 19): processes that start at once on one empty database
(replicas, ``advisor serve token create`` beside them) migrate one after the other, the first
migrating and the others finding the head; a wait for a held lock is bounded.

Each start-up runs in a process of its own (multiprocessing, spawn), released together by a
barrier; what each did is read from a log the children append to (which revision each found,
when each finished), so the checks are of order, not of time. Without the lock (patched out in
the children) the race is shown to be real: every child reads an unmigrated database before any
migrates, and all but one fail.

The SQLite cases run in the default suite; the PostgreSQL ones (a throwaway server from
``.ci/postgres.sh``, or ``ADVISOR_PG_URL``) and the two ``advisor serve`` processes are marked
``service`` (``ADVISOR_NO_SKIP=1 pytest -q -n 0 -m service tests/test_service_migrations.py``).
"""

from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import os
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("alembic")
pytest.importorskip("fastapi")
httpx = pytest.importorskip("httpx")

from sqlalchemy import create_engine, text  # noqa: E402
from sqlalchemy.pool import NullPool  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from advisor.service import cli, migrations  # noqa: E402
from advisor.service.db import Database  # noqa: E402
from tests import service_helpers as sh  # noqa: E402
from tests import service_procs as sp  # noqa: E402

#: The databases; PostgreSQL's cases are a run of their own (``-m service``).
BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.service)]
#: Processes started at once on one empty database.
PROCESSES = 4
#: Most seconds any child, barrier or event is waited for (a bound, never a measurement).
WAIT_S = 120.0
#: The revision the first migration writes (``versions/0001_initial.py``).
FIRST = "0001"

runner = CliRunner()


# ---- the children ----------------------------------------------------------------------------
def _append(path: str, line: str) -> None:
    """One line appended to ``path`` in one write (``O_APPEND``: lines of several processes do
    not mix)."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (line + "\n").encode())
    finally:
        os.close(fd)


def _child(
    db_url: str,
    log_path: str,
    lock: bool,
    start: Any,
    race: Any,
    blocked: Any,
    done: Any,
    results: Any,
) -> None:
    """``migrations.upgrade`` of ``db_url`` in a process of its own.

    The child logs ``read PID HEADS`` when Alembic has read the revision the database is at
    (``-``: none) and ``done PID`` when its migrations have run. ``lock=False`` replaces the
    migration lock by no lock; ``start`` (a barrier) releases the children together; ``race``
    (a barrier) holds each child after its read until every child has read; ``blocked`` is set
    when an attempt at the lock finds it held; ``done`` when ``upgrade`` has returned. The
    outcome (``ok`` or the error) goes to ``results``.
    """
    from alembic.runtime.migration import MigrationContext

    pid = os.getpid()
    read_heads = MigrationContext.get_current_heads
    run_migrations = MigrationContext.run_migrations
    raced: list[bool] = []

    def get_current_heads(self) -> tuple[str, ...]:
        heads = read_heads(self)
        _append(log_path, f"read {pid} {','.join(heads) or '-'}")
        if race is not None and not raced:
            raced.append(True)
            race.wait(WAIT_S)
        return heads

    def run(self, **kw: Any) -> None:
        run_migrations(self, **kw)
        _append(log_path, f"done {pid}")

    MigrationContext.get_current_heads = get_current_heads  # type: ignore[method-assign]
    MigrationContext.run_migrations = run  # type: ignore[method-assign]
    if not lock:
        migrations.migration_lock = lambda engine, timeout_s=0.0: contextlib.nullcontext()
    if blocked is not None:
        for name in ("_try_file_lock", "_try_advisory_lock"):
            attempt = getattr(migrations, name)

            def noting(arg: Any, attempt: Any = attempt) -> bool:
                had = attempt(arg)
                if not had:
                    blocked.set()
                return had

            setattr(migrations, name, noting)

    db = Database(db_url)
    try:
        if start is not None:
            start.wait(WAIT_S)
        migrations.upgrade(db.engine)
        results.put((pid, "ok"))
    except Exception as err:
        results.put((pid, f"{type(err).__name__}: {str(err).splitlines()[0]}"))
    finally:
        if done is not None:
            done.set()
        db.dispose()


class Children:
    """Child processes running :func:`_child`, reaped (killed if still running) on leaving."""

    def __init__(self) -> None:
        self.ctx = multiprocessing.get_context("spawn")
        self.results = self.ctx.Queue()
        self.procs: list[Any] = []

    def start(self, db_url: str, log_path: Path, lock: bool = True, **events: Any) -> None:
        kw = {"start": None, "race": None, "blocked": None, "done": None, **events}
        args = (db_url, str(log_path), lock, kw["start"], kw["race"], kw["blocked"], kw["done"])
        proc = self.ctx.Process(target=_child, args=(*args, self.results), daemon=True)
        proc.start()
        self.procs.append(proc)

    def outcomes(self) -> dict[int, str]:
        """Each child's outcome, by pid (waiting for all, at most :data:`WAIT_S`)."""
        out = dict(self.results.get(timeout=WAIT_S) for _ in self.procs)
        for proc in self.procs:
            proc.join(WAIT_S)
        return out

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc: object) -> None:
        for proc in self.procs:
            if proc.is_alive():
                proc.kill()
            proc.join(WAIT_S)


def _log(log_path: Path) -> list[list[str]]:
    return [line.split() for line in log_path.read_text().splitlines()] if log_path.exists() else []


def _rows(db_url: str) -> dict[str, list]:
    """The version table's rows and the fleet's ids (what the first migration writes)."""
    db = Database(db_url)
    try:
        with db.engine.connect() as conn:
            return {
                "versions": conn.execute(text("SELECT version_num FROM alembic_version"))
                .scalars()
                .all(),
                "fleet": conn.execute(text("SELECT id FROM fleet")).scalars().all(),
            }
    finally:
        db.dispose()


def _wait_for(*events: Any) -> None:
    """Until one of ``events`` is set (at most :data:`WAIT_S`)."""
    deadline = time.monotonic() + WAIT_S
    while not any(e.is_set() for e in events):
        assert time.monotonic() < deadline, f"no event in {WAIT_S} s"
        time.sleep(0.01)


# ---- start-ups at once -----------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_processes_started_at_once_migrate_one_after_the_other(backend, tmp_path):
    db_url = sp.database_url(backend, tmp_path)
    log_path = tmp_path / "children.log"
    with Children() as children:
        start = children.ctx.Barrier(PROCESSES)
        for _ in range(PROCESSES):
            children.start(db_url, log_path, start=start)
        outcomes = children.outcomes()
    assert sorted(outcomes.values()) == ["ok"] * PROCESSES, outcomes
    assert _rows(db_url) == {"versions": [FIRST], "fleet": [1]}
    # one child found the database empty and migrated it; each other found the head; no two
    # were between their read and the end of their migrations at once
    log = _log(log_path)
    assert len(log) == 2 * PROCESSES, log
    reads = [entry for entry in log if entry[0] == "read"]
    assert sorted(heads for _, _, heads in reads) == ["-"] + [FIRST] * (PROCESSES - 1)
    for read, finished in zip(log[::2], log[1::2], strict=True):
        assert (read[0], finished[0], read[1]) == ("read", "done", finished[1]), log


@pytest.mark.parametrize("backend", BACKENDS)
def test_without_the_lock_the_start_up_race_is_real(backend, tmp_path):
    # the mutation: the same start-ups with the lock patched out in the children, each held
    # after reading the database's revision until all have read it
    db_url = sp.database_url(backend, tmp_path)
    log_path = tmp_path / "children.log"
    with Children() as children:
        race = children.ctx.Barrier(PROCESSES)
        for _ in range(PROCESSES):
            children.start(db_url, log_path, lock=False, race=race)
        outcomes = children.outcomes()
    reads = [entry for entry in _log(log_path) if entry[0] == "read"]
    assert sorted(heads for _, _, heads in reads) == ["-"] * PROCESSES
    failed = {pid: why for pid, why in outcomes.items() if why != "ok"}
    # all read an empty database; the first to create the tables wins, the others fail on them
    assert len(failed) == PROCESSES - 1, outcomes


@pytest.mark.parametrize("lock", [True, False], ids=["locked", "mutation-unlocked"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_an_upgrade_waits_while_another_holds_the_lock(backend, lock, tmp_path):
    db_url = sp.database_url(backend, tmp_path)
    db = Database(db_url)
    try:
        with Children() as children:
            blocked, done = children.ctx.Event(), children.ctx.Event()
            with migrations.migration_lock(db.engine):
                children.start(db_url, tmp_path / "child.log", lock, blocked=blocked, done=done)
                _wait_for(blocked, done)
                during = migrations.current_revision(db.engine)
                if lock:  # it found the lock held, and cannot finish while it is
                    assert blocked.is_set()
                    assert not done.is_set()
                    assert during is None
                else:  # the mutation: unlocked, it migrated while the test held the lock
                    assert done.is_set()
                    assert not blocked.is_set()
                    assert during == FIRST
                finished_while_held = done.is_set()
            (outcome,) = children.outcomes().values()
        assert outcome == "ok"
        assert finished_while_held is not lock
        assert migrations.current_revision(db.engine) == FIRST
    finally:
        db.dispose()


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_wait_for_a_held_lock_is_bounded_and_named(backend, tmp_path):
    db_url = sp.database_url(backend, tmp_path)
    db = Database(db_url)
    try:
        with migrations.migration_lock(db.engine):
            with pytest.raises(migrations.MigrationLockTimeout) as err:
                migrations.upgrade(db.engine, timeout_s=0.5)
            assert migrations.current_revision(db.engine) is None  # nothing migrated
        message = str(err.value)
        database = db.engine.url.database
        assert database
        assert Path(database).name in message
        assert "waited 0.5 s" in message
        assert isinstance(err.value, ValueError)  # reported as a bad --db by the commands
        # once released, the same call migrates
        migrations.upgrade(db.engine, timeout_s=0.5)
        assert migrations.current_revision(db.engine) == FIRST
        # and, at the head, holds and releases the lock without changing anything
        migrations.upgrade(db.engine, timeout_s=0.5)
        assert _rows(db_url) == {"versions": [FIRST], "fleet": [1]}
    finally:
        db.dispose()


def test_a_command_waiting_too_long_is_one_message_and_exit_2(tmp_path, monkeypatch):
    monkeypatch.setattr(migrations, "LOCK_TIMEOUT_S", 0.3)
    db_url = f"sqlite:///{tmp_path / 't.db'}"
    db = Database(db_url)
    try:
        with migrations.migration_lock(db.engine):
            res = runner.invoke(
                cli.serve_app, ["token", "create", "--role", "admin", "--db", db_url]
            )
    finally:
        db.dispose()
    assert res.exit_code == 2
    assert f"--db: the schema migration of {tmp_path / 't.db'} waited 0.3 s" in res.stderr
    assert "Traceback" not in res.output


# ---- the lock itself -------------------------------------------------------------------------
def test_the_advisory_lock_key_is_derived_from_its_name():
    digest = hashlib.sha256(b"advisor serve migrations").digest()
    assert migrations.LOCK_NAME == "advisor serve migrations"
    assert int.from_bytes(digest[:8], "big", signed=True) == migrations.LOCK_KEY
    assert -(2**63) <= migrations.LOCK_KEY < 2**63  # PostgreSQL's bigint


def test_the_lock_file_is_beside_the_database_file(tmp_path, monkeypatch):
    def engine(url: str):
        return create_engine(url, poolclass=NullPool)  # never connected: its URL is read

    monkeypatch.chdir(tmp_path)
    expected = tmp_path / "serve.db.migrate.lock"
    for url in ("sqlite:///serve.db", f"sqlite:///{tmp_path / 'serve.db'}"):
        assert migrations.lock_file(engine(url)) == expected
    uri = f"sqlite:///file:{tmp_path / 'serve.db'}?mode=rwc&uri=true"
    assert migrations.lock_file(engine(uri)) == expected
    for url in ("sqlite://", "sqlite:///:memory:", "sqlite:///file:m?mode=memory&uri=true"):
        assert migrations.lock_file(engine(url)) is None
    assert migrations.lock_file(engine("postgresql+psycopg://u@h/db")) is None


def test_an_in_memory_database_migrates_without_a_lock_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    engine = create_engine("sqlite://")
    migrations.upgrade(engine, timeout_s=0.5)
    assert migrations.current_revision(engine) == FIRST
    assert list(tmp_path.iterdir()) == []
    engine.dispose()


@pytest.mark.parametrize("timeout_s", [0.0, -1.0, float("inf"), float("nan")])
def test_a_wait_that_is_not_finite_and_positive_is_refused(tmp_path, timeout_s):
    engine = create_engine(f"sqlite:///{tmp_path / 'x.db'}")
    with pytest.raises(ValueError, match="timeout_s must be finite and positive"):
        migrations.upgrade(engine, timeout_s=timeout_s)
    engine.dispose()


def test_a_lock_file_that_cannot_be_opened_is_named(tmp_path):
    engine = create_engine(f"sqlite:///{tmp_path / 'no-such-folder' / 'x.db'}")
    lock = tmp_path / "no-such-folder" / "x.db.migrate.lock"
    with pytest.raises(ValueError, match=f"cannot open the migration lock file {lock}"):
        migrations.upgrade(engine, timeout_s=0.5)
    engine.dispose()


# ---- two advisor serve at once -----------------------------------------------------------------
@pytest.mark.service
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_two_servers_started_at_once_on_an_empty_database_both_become_ready(backend, tmp_path):
    db_url = sp.database_url(backend, tmp_path)
    no_tokens = sh.Tokens(viewer="", scheduler="", admin="")  # /readyz asks for none
    servers = [sp.Server(db_url, no_tokens, tmp_path / f"server-{i}.log") for i in range(2)]
    try:
        for server in servers:
            server.launch()
        for server in servers:
            server.wait_ready()
        for server in servers:
            r = httpx.get(f"{server.base}/readyz", timeout=sp.REQUEST_TIMEOUT_S)
            assert r.status_code == 200, (r.text, server.log_tail())
            assert r.json()["revision"] == FIRST
    finally:
        for server in servers:
            server.stop()
    assert _rows(db_url) == {"versions": [FIRST], "fleet": [1]}
