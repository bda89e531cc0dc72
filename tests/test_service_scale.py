"""Two ``advisor serve`` processes at once on one PostgreSQL database, as replicas behind a load
balancer run (docs/deployment.md), the requests spread over both: the service holds no state
outside the database, so the guarantees of one process hold across two. Racing requests for the
last margin admit exactly k over both; a key retried on the other replica returns the decision
the first made; a job admitted on one is seen, resized and released on the other; one replica
killed in a burst leaves the other deciding and nothing reserved twice.

Without a PostgreSQL server these tests skip, and under ``ADVISOR_NO_SKIP=1`` (CI) fail.
Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("psycopg")
httpx = pytest.importorskip("httpx")

from tests import service_helpers as sh  # noqa: E402
from tests import service_procs as sp  # noqa: E402
from tests.test_service_postgres import RACERS, fire, racing_request  # noqa: E402

pytestmark = pytest.mark.service


@pytest.fixture
def replicas(tmp_path: Path):
    """Two servers (one process each) on one fresh PostgreSQL database, started together."""
    db_url = sp.database_url("postgresql", tmp_path)
    tokens = sp.prepare_database(db_url)
    servers = [sp.Server(db_url, tokens, tmp_path / f"replica-{i}.log") for i in range(2)]
    try:
        for s in servers:
            s.launch()
        for s in servers:
            s.wait_ready()
        yield servers
    finally:
        for s in servers:
            s.stop()


def test_two_replicas_share_one_fleet(replicas):
    a, b = replicas
    racer, k = racing_request()
    bodies = [
        {"idempotency_key": f"race-{i}", "job": {**racer, "name": f"race-{i}"}}
        for i in range(RACERS)
    ]
    # the race for the last margin, every other request to the other replica
    responses = fire([a, b], bodies)
    assert [r.status_code for r in responses] == [200] * RACERS
    outcomes = Counter(r.json()["outcome"] for r in responses)
    assert outcomes == {"admit": k, "defer": RACERS - k}
    by_replica = Counter((i % 2, r.json()["outcome"]) for i, r in enumerate(responses))
    assert by_replica[0, "admit"] + by_replica[0, "defer"] == RACERS // 2
    admitted = sorted(r.json()["job_id"] for r in responses if r.json()["outcome"] == "admit")
    implied, table = sp.reservations_balance(sp.database_state(a.db_url))
    assert implied == table == admitted

    with a.client() as ca, b.client() as cb:
        # a key decided on one replica, retried on the other: the same decision
        for i in (0, 1):
            again = (cb if i % 2 == 0 else ca).post("/v1/admissions", json=bodies[i])
            assert again.json()["decision_id"] == responses[i].json()["decision_id"]
            assert again.json()["replayed"] is True
        # the fleet each replica shows is the database's
        fleet_a, fleet_b = ca.get("/v1/fleet").json(), cb.get("/v1/fleet").json()
        assert fleet_a["margins"] == fleet_b["margins"]
        assert sorted(j["job_id"] for j in fleet_b["jobs"]) == admitted
        # resized on one, released on the other
        job_id = admitted[0]
        r = cb.patch(f"/v1/jobs/{job_id}", json={"gpus": 1000})
        assert r.status_code == 200
        assert r.json()["outcome"] == "admit", r.text
        assert ca.get(f"/v1/jobs/{job_id}").json()["job"]["gpus"] == 1000
        assert ca.delete(f"/v1/jobs/{job_id}").status_code == 200
        assert cb.get(f"/v1/jobs/{job_id}").status_code == 404
        assert cb.delete(f"/v1/jobs/{job_id}").status_code == 404
    implied, table = sp.reservations_balance(sp.database_state(a.db_url))
    assert implied == table == admitted[1:]


def test_a_killed_replica_leaves_the_other_deciding(replicas):
    a, b = replicas
    answered: list[tuple[int, dict]] = []
    lost: list[dict] = []
    lock = threading.Lock()
    counter = iter(range(120))

    def worker(server: sp.Server) -> None:
        with server.client() as c:
            while (i := next(counter, None)) is not None:
                body = sh.body(f"burst-{i}", name=f"burst-{i}", gpus=100, min_gpus=100)
                try:
                    r = c.post("/v1/admissions", json=body)
                except httpx.TransportError:
                    with lock:
                        lost.append(body)
                    return
                with lock:
                    answered.append((i, r.json()))

    threads = [threading.Thread(target=worker, args=(s,)) for s in (a, a, b, b)]
    for t in threads:
        t.start()
    while len(answered) < 10 and any(t.is_alive() for t in threads):
        threading.Event().wait(0.01)
    a.kill()
    for t in threads:
        t.join(timeout=sp.REQUEST_TIMEOUT_S * 2)
        assert not t.is_alive()
    # b went on to the end of the burst; what a lost is retried on b
    assert len(answered) + len(lost) == 120
    assert len(lost) <= 2
    state = sp.database_state(b.db_url)
    committed = {d["key"]: d for d in state["decisions"].values()}
    with b.client() as cb:
        for body in lost:
            r = cb.post("/v1/admissions", json=body).json()
            was = committed.get(body["idempotency_key"])
            assert r["replayed"] is (was is not None)
            if was is not None:
                assert r["decision_id"] == was["response"]["decision_id"]
    after = sp.database_state(b.db_url)
    assert all(a["decision_id"] in after["decisions"] for _, a in answered)
    assert all(d["outcome"] == "admit" for d in after["decisions"].values())
    implied, table = sp.reservations_balance(after)
    assert implied == table
    assert len(table) == 120
