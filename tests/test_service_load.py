"""The bounded load test of ``advisor serve`` (issue 19, item 7), in the ``service`` run.

The benchmark's own burst (``benchmarks/bench_serve.py``: a running fleet, then admissions from
several threads on keep-alive connections, each admitted job followed by the release of the
oldest, every fifth request too large and deferred) on a live server, small enough for CI. The
rate and the latencies are the benchmark's business (its results file; machine load moves them);
this test asserts what load must not change: every answer the expected one (the burst stops at
the first unexpected answer), every request one decision in the database, the running jobs the
admitted less the released decision by decision, and the fleet the size the burst left it.

Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

import sys
from collections import deque
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from tests import service_procs as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_serve

pytestmark = pytest.mark.service

FLEET = 40
ADMISSIONS = 150
THREADS = 8
DEFER_EVERY = 5


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_burst_under_load_keeps_every_books(backend, tmp_path):
    db_url = sp.database_url(backend, tmp_path)
    tokens = sp.prepare_database(db_url)
    server = sp.Server(db_url, tokens, tmp_path / "serve.log").start()
    try:
        fleet = deque(bench_serve.fill_fleet(server, FLEET))
        got = bench_serve.burst(server, fleet, ADMISSIONS, THREADS, DEFER_EVERY)
    finally:
        server.stop()
    deferred = ADMISSIONS // DEFER_EVERY  # requests i with i % 5 == 4
    assert got["admissions"] == ADMISSIONS
    assert got["releases"] == ADMISSIONS - deferred  # one release per admitted job
    assert got["fleet_after"] == FLEET
    by = got["admission_latency_by_outcome"]
    assert by["defer"]["count"] == deferred
    assert by["admit"]["count"] == ADMISSIONS - deferred
    state = sp.database_state(db_url)
    kinds = [d["kind"] for d in state["decisions"].values()]
    assert kinds.count("admission") == FLEET + ADMISSIONS
    assert kinds.count("release") == ADMISSIONS - deferred
    implied, table = sp.reservations_balance(state)
    assert implied == table
    assert len(table) == FLEET
