"""``advisor serve --workers 2`` on PostgreSQL (a throwaway server from ``.ci/postgres.sh``, or
``ADVISOR_PG_URL``): 50 identical fixed requests racing for a margin that holds exactly k of them
admit exactly k, across both of uvicorn's worker processes; retries of one key racing over both
make one decision. The crash test runs on PostgreSQL too (``test_service_crash.py``).

Without a PostgreSQL server these tests skip, and under ``ADVISOR_NO_SKIP=1`` (CI) fail.
Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import threading
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("psycopg")
httpx = pytest.importorskip("httpx")

from prometheus_client.parser import text_string_to_metric_families  # noqa: E402

from tests import service_helpers as sh  # noqa: E402
from tests import service_procs as sp  # noqa: E402

pytestmark = pytest.mark.service

#: Racing requests.
RACERS = 50
#: Kept-alive connections held to each worker for a race.
PER_WORKER = 8
#: New connections opened, at most, to find :data:`PER_WORKER` on each worker.
CONNECT_ATTEMPTS = 400


@pytest.fixture
def two_workers(tmp_path: Path):
    db_url = sp.database_url("postgresql", tmp_path)
    tokens = sp.prepare_database(db_url)
    # idle connections kept a minute, so that the pinned ones below outlive any pause
    server = sp.Server(
        db_url, tokens, tmp_path / "server.log", workers=2, extra_args=("--keep-alive", "60")
    ).start()
    yield server
    server.stop()


def scrape(client: httpx.Client) -> tuple[str, int]:
    """The pid of the worker that answered ``/metrics`` on ``client``'s connection, and the
    admissions that worker decided (its own latency histogram's count)."""
    pid, count = "", 0
    for family in text_string_to_metric_families(client.get("/metrics").text):
        for sample in family.samples:
            if sample.name == "advisor_process_info":
                pid = sample.labels["pid"]
            if (
                sample.name == "advisor_decision_latency_seconds_count"
                and sample.labels.get("kind") == "admission"
            ):
                count = int(sample.value)
    assert pid, "no advisor_process_info in /metrics"
    return pid, count


def pinned_clients(server: sp.Server, workers: int = 2) -> dict[str, list[httpx.Client]]:
    """:data:`PER_WORKER` clients per worker process, each holding one kept-alive connection
    that the worker accepted, keyed by the worker's pid.

    Which worker accepts a new connection is the kernel's and the event loops' choice (one
    woken loop accepts every pending connection at once), so a burst of new connections may all
    land on one worker. Connections are therefore opened one at a time, each asked which
    process holds it, and kept while that process still needs some.
    """
    by_pid: dict[str, list[httpx.Client]] = defaultdict(list)
    limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
    for _ in range(CONNECT_ATTEMPTS):
        client = server.client(limits=limits)
        pid, _ = scrape(client)
        if len(by_pid[pid]) < PER_WORKER:
            by_pid[pid].append(client)
        else:
            client.close()
        if len(by_pid) == workers and all(len(c) == PER_WORKER for c in by_pid.values()):
            return dict(by_pid)
    held = {pid: len(c) for pid, c in by_pid.items()}
    for clients in by_pid.values():
        for client in clients:
            client.close()
    pytest.fail(f"{CONNECT_ATTEMPTS} new connections did not reach {workers} workers: {held}")


def fire(servers: list[sp.Server], bodies: list[dict]) -> list[httpx.Response]:
    """POST every body at once, each from its own thread on its own new connection (to the
    servers in turn), released together by a barrier."""
    barrier = threading.Barrier(len(bodies))

    def one(i: int) -> httpx.Response:
        server = servers[i % len(servers)]
        with server.client() as c:
            barrier.wait()
            return c.post("/v1/admissions", json=bodies[i])

    with ThreadPoolExecutor(max_workers=len(bodies)) as pool:
        return list(pool.map(one, range(len(bodies))))


def fire_pinned(
    by_pid: dict[str, list[httpx.Client]], bodies: list[dict]
) -> tuple[list[httpx.Response], Counter]:
    """POST the bodies over the pinned connections, body i on connection i mod their number,
    every connection's thread released together by a barrier; the responses in the bodies'
    order, and how many bodies each worker (pid) was sent."""
    lanes = [(pid, c) for pid, clients in by_pid.items() for c in clients]
    barrier = threading.Barrier(len(lanes))
    responses: list[httpx.Response | None] = [None] * len(bodies)

    def lane(j: int) -> None:
        client = lanes[j][1]
        barrier.wait()
        for i in range(j, len(bodies), len(lanes)):
            responses[i] = client.post("/v1/admissions", json=bodies[i])

    with ThreadPoolExecutor(max_workers=len(lanes)) as pool:
        list(pool.map(lane, range(len(lanes))))
    sent = Counter(lanes[i % len(lanes)][0] for i in range(len(bodies)))
    return responses, sent


def racing_request() -> tuple[dict, int]:
    """The racers' job and k, how many of it fit.

    40 000 H100 at ohio, T = 2 s, d = 0.8, fixed, ``min_gpus = gpus``: one such job deviates
    d₁ on each (mode, area) row (the screen of a case holding it alone); under the served case's
    ``envelope`` rule every line of every job adds, so n copies deviate n·d₁ and fit while
    n·d₁ ≤ 36 mHz (the case's limit, no planning margin) on every row: k = min over rows of
    ⌊36 mHz / d₁⌋ (``service_helpers.envelope_fit``), with 36 mHz / d₁ clear of a whole number
    so that rounding cannot move k.
    """
    request = sh.job("x", gpus=40_000, min_gpus=40_000)
    k, tie = sh.envelope_fit(request)
    assert 1 <= k < RACERS
    assert tie > 1e-3
    return request, k


def check_exactly_k(responses: list[httpx.Response], k: int, server: sp.Server) -> None:
    assert [r.status_code for r in responses] == [200] * len(responses)
    outcomes = Counter(r.json()["outcome"] for r in responses)
    assert outcomes == {"admit": k, "defer": len(responses) - k}
    admitted = {r.json()["job_id"] for r in responses if r.json()["outcome"] == "admit"}
    with server.client("viewer") as c:
        jobs = c.get("/v1/jobs").json()
        assert {j["job_id"] for j in jobs} == admitted
        margins = c.get("/v1/fleet").json()["margins"]
        assert min(m["margin_mhz"] for m in margins) >= 0
        assert len(c.get("/v1/decisions").json()) == len(responses)
    implied, table = sp.reservations_balance(sp.database_state(server.db_url))
    assert implied == table == sorted(admitted)


def test_over_two_workers_fifty_racers_admit_exactly_k_and_racing_retries_decide_once(two_workers):
    request, k = racing_request()
    bodies = [
        {"idempotency_key": f"race-{i}", "job": {**request, "name": f"race-{i}"}}
        for i in range(RACERS)
    ]
    assert len(two_workers.pids()) >= 3  # uvicorn's parent and its two workers
    by_pid = pinned_clients(two_workers)
    try:
        responses, sent = fire_pinned(by_pid, bodies)
        check_exactly_k(responses, k, two_workers)
        # both workers decided: each one's own count is what its connections were sent
        assert min(sent.values()) >= RACERS // 3
        for pid, clients in by_pid.items():
            assert scrape(clients[0]) == (pid, sent[pid])

        # then 20 racing retries of one key over both workers: one decision, 19 replays
        before = sp.database_state(two_workers.db_url)
        body = sh.body("retry-1", name="retried", gpus=10, min_gpus=10)
        responses, sent = fire_pinned(by_pid, [body] * 20)
        assert len(sent) == 2
    finally:
        for clients in by_pid.values():
            for client in clients:
                client.close()
    assert [r.status_code for r in responses] == [200] * 20
    assert len({r.json()["decision_id"] for r in responses}) == 1
    assert sum(not r.json()["replayed"] for r in responses) == 1
    after = sp.database_state(two_workers.db_url)
    assert len(after["decisions"]) == len(before["decisions"]) + 1
    admitted = responses[0].json()["outcome"] != "defer"
    assert sorted(after["jobs"]) == sorted(before["jobs"] + ["retried"] * admitted)
