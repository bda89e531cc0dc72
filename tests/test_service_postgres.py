"""``advisor serve --workers 2`` on PostgreSQL (a throwaway server from ``.ci/postgres.sh``, or
``ADVISOR_PG_URL``): 50 identical fixed requests racing for a margin that holds exactly k of them
admit exactly k, across both of uvicorn's worker processes; retries of one key racing over both
make one decision. The crash test runs on PostgreSQL too (``test_service_crash.py``).

Without a PostgreSQL server these tests skip, and under ``ADVISOR_NO_SKIP=1`` (CI) fail.
Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import threading
from collections import Counter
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
#: Scrapes of /metrics, each on a new connection, to see both workers' counts.
SCRAPES = 60


@pytest.fixture
def two_workers(tmp_path: Path):
    db_url = sp.database_url("postgresql", tmp_path)
    tokens = sp.prepare_database(db_url)
    server = sp.Server(db_url, tokens, tmp_path / "server.log", workers=2).start()
    yield server
    server.stop()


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


def admission_counts(server: sp.Server) -> Counter:
    """How many admissions each worker answered, as seen over :data:`SCRAPES` scrapes of
    ``/metrics`` (each worker keeps its own latency histogram; a scrape reaches one)."""
    seen: Counter = Counter()
    for _ in range(SCRAPES):
        text = httpx.get(f"{server.base}/metrics", timeout=30).text
        count = 0
        for family in text_string_to_metric_families(text):
            for sample in family.samples:
                if (
                    sample.name == "advisor_decision_latency_seconds_count"
                    and sample.labels.get("kind") == "admission"
                ):
                    count = int(sample.value)
        seen[count] += 1
    return seen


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
    responses = fire([two_workers], bodies)
    check_exactly_k(responses, k, two_workers)
    # both workers decided some: their own counts, seen by scrapes, add up to the 50
    counts = admission_counts(two_workers)
    assert any(a > 0 and b > 0 and a + b == RACERS for a in counts for b in counts), (
        f"one worker answered every admission (counts seen: {dict(counts)})"
    )

    # then 20 racing retries of one key over both workers: one decision, 19 replays
    before = sp.database_state(two_workers.db_url)
    body = sh.body("retry-1", name="retried", gpus=10, min_gpus=10)
    responses = fire([two_workers], [body] * 20)
    assert [r.status_code for r in responses] == [200] * 20
    assert len({r.json()["decision_id"] for r in responses}) == 1
    assert sum(not r.json()["replayed"] for r in responses) == 1
    after = sp.database_state(two_workers.db_url)
    assert len(after["decisions"]) == len(before["decisions"]) + 1
    admitted = responses[0].json()["outcome"] != "defer"
    assert sorted(after["jobs"]) == sorted(before["jobs"] + ["retried"] * admitted)
