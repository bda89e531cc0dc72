"""The service's group commit (:meth:`advisor.service.db.Database.batched`) and its token cache.

A batch is built here by hand (the writes :meth:`Database.batched` would have found pending),
so that what one transaction holds does not depend on the threads' timing.
"""

from __future__ import annotations

from collections import Counter

import pytest

pytest.importorskip("fastapi")

from sqlalchemy import func, select

from advisor.service import admit as admission
from advisor.service.app import create_app
from advisor.service.auth import Actor, TokenCache
from advisor.service.db import DecisionRow, JobRow, _Pending
from tests import service_helpers as sh

ACTOR = Actor("slurm-1", "scheduler")


@pytest.fixture
def service(tmp_path):
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'serve.db'}")
    yield app.state.db, app.state.case
    app.state.db.dispose()


def _admission(case, body):
    job = admission.checked_job(case, body["job"])
    return _Pending(lambda s: admission.admit(s, case, body, ACTOR, job=job))


def _outcomes(batch):
    out = []
    for entry in batch:
        assert entry.done
        try:
            out.append(entry.outcome().get("outcome", "released"))
        except admission.AdmitError as err:
            out.append(err.status)
    return out


def _count(db, what):
    with db.read() as s:
        return s.execute(select(func.count()).select_from(what)).scalar_one()


def test_fifty_racing_requests_in_one_batch_admit_exactly_k(service):
    # the race of tests/test_service_live.py inside one transaction: each write is decided
    # against the fleet as the earlier ones of its batch left it (kept in memory), so exactly
    # k = floor(limit / d1) of the 40 000-GPU jobs fit (service_helpers.envelope_fit)
    db, case = service
    request = sh.job("x", gpus=40_000, min_gpus=40_000)
    k, tie = sh.envelope_fit(request)
    assert 1 <= k < 50
    assert tie > 1e-3
    batch = [
        _admission(case, {"idempotency_key": f"race-{i}", "job": {**request, "name": f"r{i}"}})
        for i in range(50)
    ]
    before = db.batches
    db._commit(batch)
    assert db.batches == before  # _commit itself is one transaction; batched() counts
    assert Counter(_outcomes(batch)) == {"admit": k, "defer": 50 - k}
    assert _outcomes(batch)[:k] == ["admit"] * k  # the first k in the batch's order
    assert _count(db, JobRow) == k
    assert _count(db, DecisionRow) == 50
    ids = [e.outcome()["decision_id"] for e in batch]
    assert ids == sorted(ids)
    assert len(set(ids)) == 50


def test_a_refusal_in_a_batch_leaves_the_others(service):
    db, case = service
    batch = [
        _admission(case, sh.body("a", name="a")),
        _admission(case, sh.body("b", name="a")),  # the name the first one just took: 409
        _admission(case, sh.body("a", name="a")),  # the first one's key again: replayed
        _Pending(lambda s: admission.release(s, case, "nobody", ACTOR)),  # 404
        _admission(case, sh.body("c", name="c")),
        _Pending(lambda s: admission.release(s, case, "c", ACTOR)),  # admitted above
    ]
    db._commit(batch)
    assert _outcomes(batch) == ["admit", 409, "admit", 404, "admit", "released"]
    assert batch[2].outcome()["replayed"] is True
    assert batch[2].outcome()["decision_id"] == batch[0].outcome()["decision_id"]
    assert batch[5].outcome() == {"job_id": "c", "released": True}
    with db.read() as s:
        assert [r.job_id for r in s.execute(select(JobRow)).scalars()] == ["a"]
        kinds = [r.kind for r in s.execute(select(DecisionRow).order_by(DecisionRow.id)).scalars()]
    assert kinds == ["admission", "admission", "release"]  # a, c, c released


def test_a_fault_in_a_batch_fails_only_its_own_write(service):
    db, case = service

    def broken(session):
        admission.admit(session, case, sh.body("x", name="x"), ACTOR)  # written, then a fault
        raise RuntimeError("disk on fire")

    batch = [
        _admission(case, sh.body("a", name="a")),
        _Pending(broken),
        _admission(case, sh.body("b", name="b")),
    ]
    db._commit(batch)
    assert batch[0].outcome()["outcome"] == "admit"
    assert batch[2].outcome()["outcome"] == "admit"
    with pytest.raises(RuntimeError, match="disk on fire"):
        batch[1].outcome()
    with db.read() as s:
        assert sorted(r.job_id for r in s.execute(select(JobRow)).scalars()) == ["a", "b"]
        keys = {r.idempotency_key for r in s.execute(select(DecisionRow)).scalars()}
    assert keys == {"a", "b"}  # nothing of the faulty write was committed


def test_batched_counts_its_transactions_and_writes(service):
    db, case = service
    batches, writes = db.batches, db.batched_writes
    body = sh.body("one", name="one")
    job = admission.checked_job(case, body["job"])
    out = db.batched(lambda s: admission.admit(s, case, body, ACTOR, job=job))
    assert out["outcome"] == "admit"
    assert out["replayed"] is False
    assert (db.batches, db.batched_writes) == (batches + 1, writes + 1)
    with db.read() as s:
        row = s.get(DecisionRow, out["decision_id"])
        assert admission._response(row, replayed=True) == {**out, "replayed": True}


def test_a_token_found_is_kept_for_its_time_and_one_not_found_never():
    now = [0.0]
    asked = []
    known = {"good": Actor("slurm-1", "scheduler")}

    def lookup(token):
        asked.append(token)
        return known.get(token)

    cache = TokenCache(lookup, ttl_s=10.0, clock=lambda: now[0])
    assert cache.actor("good") == known["good"]
    now[0] = 9.9
    assert cache.kept("good") == known["good"]
    assert cache.actor("good") == known["good"]
    assert asked == ["good"]  # kept: not read again within 10 s
    del known["good"]  # its row deleted
    now[0] = 10.1
    assert cache.kept("good") is None
    assert cache.actor("good") is None  # read again past 10 s: gone
    assert cache.actor("bad") is None
    known["bad"] = Actor("late", "viewer")  # created after a miss: works at once
    assert cache.actor("bad") == known["bad"]
    assert asked == ["good", "good", "bad", "bad"]
