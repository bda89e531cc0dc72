"""Shared by the service's load, crash, fuzz, PostgreSQL and scale tests (and
``benchmarks/bench_serve.py``): ``advisor serve`` started as its own process on a free local port,
killed and restarted on the same database; a throwaway PostgreSQL (``.ci/postgres.sh``) with a
fresh database per test; what the database holds after a crash.

Only loopback addresses are used; every wait is bounded.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import fcntl
import functools
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import httpx

from tests import service_helpers as sh

#: The repository the tests run from (put first on the servers' ``PYTHONPATH``).
ROOT = Path(__file__).resolve().parents[1]
#: Most seconds to wait for a started server's ``/healthz``.
START_TIMEOUT_S = 90.0
#: Each request's timeout [s]: writers queue on the fleet's one lock.
REQUEST_TIMEOUT_S = 60.0
#: The environment variable that names a PostgreSQL server to use instead of starting one.
ENV_PG_URL = "ADVISOR_PG_URL"
#: Linux's prctl option: the signal a process gets when its parent (thread) ends.
PR_SET_PDEATHSIG = 1
#: The lock file that lets one test process at a time start a PostgreSQL server.
PG_START_LOCK = "/tmp/advisor-pg-start.lock"


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def prepare_database(db_url: str) -> sh.Tokens:
    """Migrate ``db_url`` to the head revision and create a token of each role in it."""
    from advisor.service import migrations
    from advisor.service.db import Database

    db = Database(db_url)
    try:
        migrations.upgrade(db.engine)
        return sh.make_tokens(db)
    finally:
        db.dispose()


class Server:
    """``advisor serve CASE --db URL --port P [--workers N]`` in its own process group on
    127.0.0.1 (so that :meth:`kill` reaches uvicorn's worker processes too).

    Parameters
    ----------
    db_url : str
        The database (already migrated, with tokens: :func:`prepare_database`).
    tokens : Tokens
        The tokens the clients present.
    log_path : pathlib.Path
        Where the server's output goes (appended across restarts).
    workers : int
        uvicorn's worker processes.
    case : str
        The served case (packaged name or file).
    extra_args : tuple of str
        More options of ``advisor serve`` (``--keep-alive``, ...).
    """

    def __init__(
        self,
        db_url: str,
        tokens: sh.Tokens,
        log_path: Path,
        workers: int = 1,
        case: str = sh.CASE,
        extra_args: tuple[str, ...] = (),
    ) -> None:
        self.db_url = db_url
        self.tokens = tokens
        self.log_path = log_path
        self.workers = workers
        self.case = case
        self.extra_args = extra_args
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.watchdog: subprocess.Popen | None = None

    def start(self) -> Server:
        """Start the server and wait for its ``/healthz`` (at most :data:`START_TIMEOUT_S`)."""
        return self.launch().wait_ready()

    def launch(self) -> Server:
        """Start the server's process (not waiting for it: :meth:`wait_ready`)."""
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        }
        code = "from advisor.service.cli import serve_app; serve_app(prog_name='advisor serve')"
        args = [sys.executable, "-c", code, self.case, "--db", self.db_url]
        args += ["--port", str(self.port), "--workers", str(self.workers), *self.extra_args]
        with self.log_path.open("a") as log:
            self.proc = subprocess.Popen(
                args,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                preexec_fn=_own_group_dying_with_parent,
                cwd=self.log_path.parent,
            )
        # uvicorn's workers outlive their parent: a watchdog ends the whole group when this
        # (test) process ends without stopping the server
        self.watchdog = subprocess.Popen(
            [sys.executable, "-c", _WATCHDOG, str(self.proc.pid)],
            stdin=subprocess.DEVNULL,
            preexec_fn=_term_with_parent,
        )
        return self

    def wait_ready(self) -> Server:
        """Wait for the started server's ``/healthz`` (at most :data:`START_TIMEOUT_S`)."""
        assert self.proc is not None, "not launched"
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.proc.poll() is not None:
                msg = f"the server exited with {self.proc.returncode}: {self.log_tail()}"
                raise RuntimeError(msg)
            try:
                if httpx.get(f"{self.base}/healthz", timeout=1.0).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                self.kill()
                msg = f"the server did not answer in {START_TIMEOUT_S} s: {self.log_tail()}"
                raise RuntimeError(msg)
            time.sleep(0.1)

    def log_tail(self, chars: int = 3000) -> str:
        """The end of the server's output."""
        return self.log_path.read_text(errors="replace")[-chars:]

    def client(self, role: str = "scheduler", **kwargs: Any) -> httpx.Client:
        """An HTTP client of the server with the token of ``role``."""
        kwargs.setdefault("timeout", REQUEST_TIMEOUT_S)
        return httpx.Client(base_url=self.base, headers=self.tokens.header(role), **kwargs)

    def _signal_group(self, sig: int) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, sig)

    def kill(self) -> None:
        """SIGKILL the server and its workers (no shutdown of any kind), and reap it."""
        if self.proc is None:
            return
        self._signal_group(signal.SIGKILL)
        self.proc.wait(timeout=30)
        # uvicorn's workers are in the same group; wait until none is left
        deadline = time.monotonic() + 30
        while _group_alive(self.proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        self._end_watchdog()

    def _end_watchdog(self) -> None:
        if self.watchdog is not None and self.watchdog.poll() is None:
            self.watchdog.kill()
        if self.watchdog is not None:
            self.watchdog.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM the server (uvicorn's graceful shutdown), SIGKILL after 20 s."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self._signal_group(signal.SIGTERM)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.kill()
        if _group_alive(self.proc.pid):
            self.kill()
        self._end_watchdog()

    def pids(self) -> list[int]:
        """The server's processes (its group): the parent and uvicorn's workers."""
        if self.proc is None:
            return []
        out = subprocess.run(
            ["ps", "-o", "pid=", "-g", str(self.proc.pid)],
            capture_output=True,
            text=True,
            check=False,
        )
        return [int(p) for p in out.stdout.split()]


def _own_group_dying_with_parent() -> None:
    """In the server's process before it runs: a process group of its own (so that
    :meth:`Server.kill` reaches uvicorn's workers), and SIGKILL when the thread that started it
    ends (Linux's ``PR_SET_PDEATHSIG``), so that a test process killed by a time-out leaves no
    server behind. Servers are started from the test's main thread for that reason."""
    os.setsid()
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _term_with_parent() -> None:
    """In a watchdog before it runs: SIGTERM when the thread that started it ends, blocked
    until the watchdog waits for it (so that one sent while its interpreter starts is kept
    pending, not lost)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


#: The watchdog of a server's process group (its id the one argument): SIGKILL to the group on
#: SIGTERM (its parent, the test process, ended); it ends by itself once the group is gone.
_WATCHDOG = """
import os, signal, sys, time
group = int(sys.argv[1])
def end(*_):
    try:
        os.killpg(group, signal.SIGKILL)
    except ProcessLookupError:
        pass
    os._exit(0)
signal.signal(signal.SIGTERM, end)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
while True:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        os._exit(0)
    time.sleep(0.5)
"""


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---- PostgreSQL --------------------------------------------------------------------------------
def _stop_postgres(port: int, watchdog: subprocess.Popen | None = None) -> None:
    """Stop the PostgreSQL server started here on ``port`` (and remove its folder), and its
    watchdog."""
    for pid_file in Path("/tmp").glob("advisor-pg.*/data/postmaster.pid"):
        lines = pid_file.read_text().splitlines()
        if len(lines) > 3 and lines[3].strip() == str(port):
            subprocess.run(
                ["bash", str(ROOT / ".ci" / "postgres.sh"), "stop", str(pid_file.parent)],
                check=False,
                capture_output=True,
            )
            shutil.rmtree(pid_file.parent.parent, ignore_errors=True)
    if watchdog is not None and watchdog.poll() is None:
        watchdog.kill()
        watchdog.wait(timeout=30)


@functools.lru_cache(maxsize=1)
def postgres_server() -> tuple[str | None, str]:
    """The URL of a PostgreSQL server for the tests, or None and why there is none.

    ``ADVISOR_PG_URL`` if set; else a throwaway server started once per test process by
    ``.ci/postgres.sh`` on a free port (stopped when the process exits).
    """
    given = os.environ.get(ENV_PG_URL)
    if given:
        return given, ""
    script = ROOT / ".ci" / "postgres.sh"
    if not script.is_file():
        return None, f"no {script}"
    # one start at a time on this machine: pytest-xdist's workers each start their own server,
    # and the first may be installing Debian's package (dpkg takes one installer at a time)
    with open(PG_START_LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        port = free_port()
        try:
            done = subprocess.run(
                ["bash", str(script)],
                env={**os.environ, "ADVISOR_PG_PORT": str(port)},
                capture_output=True,
                text=True,
                timeout=600,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return None, ".ci/postgres.sh did not finish in 600 s"
    if done.returncode != 0:
        return None, f".ci/postgres.sh failed ({done.returncode}): {done.stderr[-500:]}"
    # stopped when this process exits; should it be killed before its exit handlers run, a
    # watchdog stops it
    watchdog = subprocess.Popen(
        [sys.executable, "-c", _PG_WATCHDOG, str(port), str(ROOT / ".ci" / "postgres.sh")],
        stdin=subprocess.DEVNULL,
        preexec_fn=_term_with_parent,
    )
    atexit.register(_stop_postgres, port, watchdog)
    return done.stdout.strip().splitlines()[-1], ""


#: The watchdog of a PostgreSQL server started here (its port the one argument): stops it on
#: SIGTERM (the test process ended, :func:`_term_with_parent`).
_PG_WATCHDOG = """
import signal
signal.sigwait({signal.SIGTERM})  # blocked since before this started (_term_with_parent)
import glob, os, shutil, subprocess, sys
for pid_file in glob.glob("/tmp/advisor-pg.*/data/postmaster.pid"):
    lines = open(pid_file).read().splitlines()
    if len(lines) > 3 and lines[3].strip() == sys.argv[1]:
        data = os.path.dirname(pid_file)
        subprocess.run(["bash", sys.argv[2], "stop", data], capture_output=True, check=False)
        shutil.rmtree(os.path.dirname(data), ignore_errors=True)
"""


def fresh_postgres_database(server_url: str) -> str:
    """A new, empty database on the server of ``server_url``, as a URL of the same form."""
    import psycopg
    from sqlalchemy.engine import make_url

    url = make_url(server_url)
    name = f"advisor_test_{uuid.uuid4().hex[:12]}"
    admin = url.set(drivername="postgresql", database="postgres")
    conninfo = admin.render_as_string(hide_password=False)
    with psycopg.connect(conninfo, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return url.set(database=name).render_as_string(hide_password=False)


# ---- what the database holds ---------------------------------------------------------------------
def database_state(db_url: str) -> dict[str, Any]:
    """The decisions (by id: kind, key, job, outcome, response) and the running jobs' names.

    A decision's ``response`` is the body as first given: the stored response with the row's
    ``id`` and ``created_at`` columns as its ``decision_id`` and ``created_at`` (the row keeps
    them once, in those columns)."""
    from sqlalchemy import select

    from advisor.service.audit import iso
    from advisor.service.db import Database, DecisionRow, JobRow

    db = Database(db_url)
    try:
        with db.read() as s:
            decisions = {
                row.id: {
                    "kind": row.kind,
                    "key": row.idempotency_key,
                    "job_id": row.job_id,
                    "outcome": row.outcome,
                    "response": {
                        "decision_id": row.id,
                        **row.response,
                        "created_at": iso(row.created_at),
                    },
                }
                for row in s.execute(select(DecisionRow)).scalars()
            }
            jobs = [row.job_id for row in s.execute(select(JobRow)).scalars()]
    finally:
        db.dispose()
    return {"decisions": decisions, "jobs": jobs}


def reservations_balance(state: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The running jobs the decisions imply (admitted less released, in decision order) and
    the jobs table's, both sorted: equal when nothing was reserved twice or lost.

    Raises
    ------
    AssertionError
        When one name is admitted twice without a release between (a double reservation).
    """
    running: set[str] = set()
    for _, d in sorted(state["decisions"].items()):
        if d["kind"] == "admission" and d["outcome"] in ("admit", "admit_changed"):
            assert d["job_id"] not in running, f"{d['job_id']} admitted twice"
            running.add(d["job_id"])
        elif d["kind"] == "release":
            assert d["job_id"] in running, f"{d['job_id']} released while not running"
            running.discard(d["job_id"])
    return sorted(running), sorted(state["jobs"])


def database_url(backend: str, folder: Path) -> str:
    """A fresh database of ``backend`` (``sqlite``: a file in ``folder``; ``postgresql``: a new
    database on :func:`postgres_server`, skipped when there is none, which
    ``ADVISOR_NO_SKIP=1`` turns into a failure)."""
    import pytest

    if backend == "sqlite":
        return f"sqlite:///{folder / 'serve.db'}"
    url, why = postgres_server()
    if url is None:
        pytest.skip(f"no PostgreSQL server: {why}")
    return fresh_postgres_database(url)
