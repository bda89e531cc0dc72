"""``advisor serve`` killed (SIGKILL, no shutdown of any kind) during a burst of admissions and
releases, then restarted on the same database (SQLite file, and PostgreSQL): every acknowledged
decision is in the database as it was answered; a decision committed but never acknowledged is
returned, not made again, when its idempotency key is retried; nothing is reserved twice (the
running jobs are the admitted less the released, decision by decision).

Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

import httpx

from tests import service_helpers as sh
from tests import service_procs as sp

pytestmark = pytest.mark.service

#: The fleet running before the burst (jobs of 100 GPUs: 100 of them fit, ``envelope_fit``).
FLEET_JOBS = 6
#: Client threads of the burst.
THREADS = 6
#: The burst's requests at most (bounded whatever happens).
MAX_REQUESTS = 200
#: Acknowledged admissions of the burst before the server is killed.
ACKS_BEFORE_KILL = 12
#: Most seconds for any wait of the test.
WAIT_S = 120.0


def _request(key: str, name: str, gpus: int = 100) -> dict:
    return sh.body(key, name=name, gpus=gpus, min_gpus=gpus)


def _send_unread(server: sp.Server, body: dict) -> socket.socket:
    """POST an admission on a raw connection and never read the answer: a decision the server
    may commit whose acknowledgement the client never gets (the socket is returned open)."""
    payload = httpx.Request("POST", f"{server.base}/v1/admissions", json=body).content
    head = (
        f"POST /v1/admissions HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
        f"Authorization: Bearer {server.tokens.scheduler}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(payload)}\r\n\r\n"
    ).encode()
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=WAIT_S)
    sock.sendall(head + payload)
    return sock


def _wait_for_key(db_url: str, key: str) -> dict:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        state = sp.database_state(db_url)
        for d in state["decisions"].values():
            if d["key"] == key:
                return d
        time.sleep(0.05)
    pytest.fail(f"the decision of {key!r} was not committed in {WAIT_S} s")


class Burst:
    """Admissions (each admitted one followed by the release of an older job) from several
    threads until the server dies or :data:`MAX_REQUESTS` are sent; what was acknowledged and
    what was not."""

    def __init__(self, server: sp.Server, fleet: list[str]) -> None:
        self.server = server
        self.running = list(fleet)
        self.lock = threading.Lock()
        self.counter = iter(range(MAX_REQUESTS))
        self.acked: dict[str, dict] = {}  # key -> answer
        self.unacked: dict[str, dict] = {}  # key -> body
        self.released_acked: list[str] = []
        self.release_unacked: list[str] = []
        self.errors: list[BaseException] = []
        self.threads = [threading.Thread(target=self._guarded) for _ in range(THREADS)]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def join(self) -> None:
        for t in self.threads:
            t.join(timeout=WAIT_S)
            assert not t.is_alive(), "a client thread did not finish"

    def _guarded(self) -> None:
        try:
            self._worker()
        except BaseException as err:  # reported by the test, not lost in the thread
            self.errors.append(err)

    def _worker(self) -> None:
        with self.server.client(timeout=WAIT_S) as c:
            while True:
                with self.lock:
                    i = next(self.counter, None)
                if i is None:
                    return
                key, name = f"burst-{i}", f"burst-job-{i}"
                body = _request(key, name)
                try:
                    r = c.post("/v1/admissions", json=body)
                except httpx.TransportError:
                    with self.lock:
                        self.unacked[key] = body
                    return
                assert r.status_code == 200, r.text
                answer = r.json()
                with self.lock:
                    self.acked[key] = answer
                    old = self.running.pop(0) if answer["outcome"] == "admit" else None
                    if answer["outcome"] == "admit":
                        self.running.append(name)
                if old is None:
                    continue
                try:
                    r = c.delete(f"/v1/jobs/{old}")
                except httpx.TransportError:
                    with self.lock:
                        self.release_unacked.append(old)
                    return
                assert r.status_code == 200, r.text
                with self.lock:
                    self.released_acked.append(old)


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_killed_server_keeps_every_acknowledged_decision_and_replays_the_unacknowledged(
    backend, tmp_path: Path
):
    db_url = sp.database_url(backend, tmp_path)
    tokens = sp.prepare_database(db_url)
    server = sp.Server(db_url, tokens, tmp_path / "server.log").start()
    unread = None
    try:
        with server.client() as c:
            fleet = []
            for i in range(FLEET_JOBS):
                r = c.post("/v1/admissions", json=_request(f"fleet-{i}", f"fleet-{i}"))
                assert r.status_code == 200
                assert r.json()["outcome"] == "admit", r.text
                fleet.append(f"fleet-{i}")
        # one decision surely committed and surely not acknowledged: its answer is never read
        lost = _request("lost-ack", "lost-ack-job")
        unread = _send_unread(server, lost)
        lost_row = _wait_for_key(db_url, "lost-ack")
        burst = Burst(server, fleet)
        burst.start()
        deadline = time.monotonic() + WAIT_S
        while len(burst.acked) < ACKS_BEFORE_KILL:
            assert time.monotonic() < deadline, f"only {len(burst.acked)} answers in {WAIT_S} s"
            assert not burst.errors, burst.errors
            assert any(t.is_alive() for t in burst.threads), "the burst ended before the kill"
            time.sleep(0.01)
        server.kill()
        burst.join()
        assert not burst.errors, burst.errors
    finally:
        server.kill()
        if unread is not None:
            unread.close()

    # ---- what survived, before anything is retried
    state = sp.database_state(db_url)
    by_key = {d["key"]: d for d in state["decisions"].values() if d["key"]}
    assert len(burst.acked) >= ACKS_BEFORE_KILL
    for key, answer in burst.acked.items():
        row = by_key.get(key)
        assert row is not None, f"acknowledged decision {key} is not in the database"
        assert row["response"]["decision_id"] == answer["decision_id"]
        assert row["outcome"] == answer["outcome"]
        assert {**row["response"], "replayed": False} == answer
    for job_id in burst.released_acked:
        assert job_id not in state["jobs"], f"acknowledged release of {job_id} was lost"
    implied, table = sp.reservations_balance(state)
    assert implied == table

    # ---- restarted on the same database: retries return what was committed
    server = sp.Server(db_url, tokens, tmp_path / "server.log").start()
    try:
        with server.client() as c:
            r = c.post("/v1/admissions", json=lost)
            assert r.status_code == 200
            again = r.json()
            assert again["replayed"] is True
            assert again["decision_id"] == lost_row["response"]["decision_id"]
            assert {**again, "replayed": False} == {**lost_row["response"], "replayed": False}
            replayed = fresh = 0
            for key, body in burst.unacked.items():
                committed = by_key.get(key)
                r = c.post("/v1/admissions", json=body)
                assert r.status_code == 200, r.text
                answer = r.json()
                if committed is not None:
                    replayed += 1
                    assert answer["replayed"] is True
                    assert answer["decision_id"] == committed["response"]["decision_id"]
                else:
                    fresh += 1
                    assert answer["replayed"] is False
                    assert answer["decision_id"] not in state["decisions"]
            # a retried release: released now, or already (404) if its commit survived
            for job_id in burst.release_unacked:
                r = c.delete(f"/v1/jobs/{job_id}")
                assert r.status_code == (404 if job_id not in state["jobs"] else 200), r.text
            # every acknowledged key, retried once more: the same decision, nothing new
            for key, answer in list(burst.acked.items())[:5]:
                r = c.post("/v1/admissions", json=_request(key, key.replace("-", "-job-", 1)))
                assert r.json()["decision_id"] == answer["decision_id"]
                assert r.json()["replayed"] is True
    finally:
        server.stop()
    after = sp.database_state(db_url)
    assert replayed + fresh == len(burst.unacked)
    new_ids = set(after["decisions"]) - set(state["decisions"])
    # the only new decisions: the fresh admissions and the retried releases that released
    released_now = [j for j in burst.release_unacked if j in state["jobs"]]
    assert len(new_ids) == fresh + len(released_now)
    implied, table = sp.reservations_balance(after)
    assert implied == table
    admitted_keys = [d["key"] for d in after["decisions"].values() if d["kind"] == "admission"]
    assert len(admitted_keys) == len(set(admitted_keys))


def test_a_writer_that_gets_no_turn_is_answered_503_not_held_forever(tmp_path: Path, monkeypatch):
    # SQLite: a process's writers wait for their turn on a lock of their own before SQLite's;
    # that wait is bounded as SQLite's busy timeout is, and ends as a 503 ("retry with the same
    # key"), never a request held without end
    from fastapi.testclient import TestClient

    from advisor.service import db as service_db
    from advisor.service.app import create_app

    monkeypatch.setattr(service_db, "SQLITE_BUSY_TIMEOUT_MS", 200)
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'serve.db'}")
    tokens = sh.make_tokens(app.state.db)
    turn = app.state.db._local_writer
    with TestClient(app) as client:
        answers: list = []

        def ask() -> None:
            answers.append(
                client.post("/v1/admissions", json=sh.body("k1"), headers=tokens.header("admin"))
            )

        assert turn.acquire(timeout=5)  # another writer of this process holds the turn
        asking = threading.Thread(target=ask)
        try:
            asking.start()
            asking.join(timeout=WAIT_S)
            answered_while_held = bool(answers)
        finally:
            turn.release()
            asking.join(timeout=WAIT_S)
        assert answered_while_held, f"the request was still held after {WAIT_S} s"
        r = answers[0]
        assert r.status_code == 503
        assert "retry with the same key" in r.json()["detail"]
        r = client.post("/v1/admissions", json=sh.body("k1"), headers=tokens.header("admin"))
        assert r.status_code == 200
        assert r.json()["replayed"] is False  # the refused request had decided nothing
    app.state.db.dispose()
