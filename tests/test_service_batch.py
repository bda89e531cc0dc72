"""The service's group commit (:meth:`advisor.service.db.Database.batched`) and its token cache.

A batch is built here by hand (the writes :meth:`Database.batched` would have found pending),
so that what one transaction holds does not depend on the threads' timing.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import Counter

import pytest

pytest.importorskip("fastapi")

from sqlalchemy import event, func, select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from advisor.service import admit as admission
from advisor.service import db as dbmod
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


def _racers(n: int = 50) -> tuple[list[dict], int]:
    """``n`` identical 40 000-GPU fixed requests (own keys and names) and k, how many of them
    fit: k = floor(limit / d1) under the envelope rule (service_helpers.envelope_fit), with the
    ratio clear of a whole number so that rounding cannot move k."""
    request = sh.job("x", gpus=40_000, min_gpus=40_000)
    k, tie = sh.envelope_fit(request)
    assert 1 <= k < n
    assert tie > 1e-3
    bodies = [
        {"idempotency_key": f"race-{i}", "job": {**request, "name": f"r{i}"}} for i in range(n)
    ]
    return bodies, k


def test_fifty_racing_requests_in_one_batch_admit_exactly_k(service):
    # the race of tests/test_service_live.py inside one transaction: each write is decided
    # against the fleet as the earlier ones of its batch left it (kept in memory), so exactly
    # k of the 50 fit
    db, case = service
    bodies, k = _racers()
    batch = [_admission(case, body) for body in bodies]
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


# ---- Database.abatched: the coroutines' group commit ------------------------------------------
def _admit_op(case, body):
    job = admission.checked_job(case, body["job"])
    return lambda s: admission.admit(s, case, body, ACTOR, job=job)


async def _queued(db, n, timeout_polls=500):
    """Wait (by polling the queue, not the clock) until ``n`` writes are pending."""
    for _ in range(timeout_polls):
        if len(db._pending) >= n:
            return
        await asyncio.sleep(0.01)
    raise AssertionError(f"only {len(db._pending)} of {n} writes queued")


def test_coroutines_queued_together_share_one_transaction_and_answer_after_its_commit(service):
    db, case = service
    events: list[str] = []

    @event.listens_for(Session, "after_commit")
    def _committed(session):
        events.append("commit")

    async def one(i):
        out = await db.abatched(_admit_op(case, sh.body(f"k{i}", name=f"j{i}", gpus=10)))
        events.append("answer")
        return out

    async def main():
        db._local_writer.acquire()  # a batch under way: the 30 queue behind it
        try:
            tasks = [asyncio.create_task(one(i)) for i in range(30)]
            await _queued(db, 30)
        finally:
            db._local_writer.release()
        return await asyncio.gather(*tasks)

    before = (db.batches, db.batched_writes)
    try:
        outs = asyncio.run(main())
    finally:
        event.remove(Session, "after_commit", _committed)
    assert [o["outcome"] for o in outs] == ["admit"] * 30
    assert (db.batches, db.batched_writes) == (before[0] + 1, before[1] + 30)
    assert events == ["commit"] + ["answer"] * 30  # no answer before the commit that holds it
    ids = [o["decision_id"] for o in outs]
    assert ids == sorted(ids)  # decided in the order they came
    assert _count(db, JobRow) == 30


def test_threads_and_coroutines_racing_for_the_last_margin_admit_exactly_k(service):
    # the exact-k race of test_fifty_racing_requests_in_one_batch_admit_exactly_k, half of it
    # through batched() from threads and half through abatched() from coroutines, on one queue
    db, case = service
    bodies, k = _racers()
    results: list = []
    lock = threading.Lock()

    def thread(body):
        out = db.batched(_admit_op(case, body))
        with lock:
            results.append(out["outcome"])

    async def main():
        db._local_writer.acquire()  # a batch under way: all 50 queue behind it, then one batch
        try:
            threads = [threading.Thread(target=thread, args=(b,)) for b in bodies[:25]]
            for t in threads:
                t.start()
            tasks = [asyncio.create_task(db.abatched(_admit_op(case, b))) for b in bodies[25:]]
            await _queued(db, 50)
        finally:
            db._local_writer.release()
        outs = await asyncio.gather(*tasks)
        for t in threads:
            t.join()
        return [o["outcome"] for o in outs]

    before = (db.batches, db.batched_writes)
    results += asyncio.run(main())
    # one transaction held the threads' and the coroutines' writes together
    assert (db.batches, db.batched_writes) == (before[0] + 1, before[1] + 50)
    assert Counter(results) == {"admit": k, "defer": 50 - k}
    assert _count(db, JobRow) == k
    assert _count(db, DecisionRow) == 50


def test_a_coroutine_without_a_turn_gets_the_busy_error_and_writes_nothing(service, monkeypatch):
    db, case = service
    monkeypatch.setattr(dbmod, "SQLITE_BUSY_TIMEOUT_MS", 50)

    async def main():
        db._local_writer.acquire()  # held by a batch that does not end in time
        try:
            with pytest.raises(OperationalError, match="no turn to write"):
                await db.abatched(_admit_op(case, sh.body("late", name="late")))
        finally:
            db._local_writer.release()

    asyncio.run(main())
    assert db._pending == []
    assert _count(db, DecisionRow) == 0


def test_json_columns_round_trip_and_read_rows_with_the_old_encoders_nan(tmp_path):
    # the JSON columns are written by orjson; a value the standard library wrote with NaN (as
    # an older version could) is still read back, as NaN
    import math

    from sqlalchemy import text

    from advisor.service import migrations
    from advisor.service.db import Database

    db = Database(f"sqlite:///{tmp_path / 'j.db'}")
    migrations.upgrade(db.engine)
    value = {"a": [1, 2.5, None, "x"], "b": {"c": True}}
    assert dbmod._json_value(dbmod._json_text(value)) == value
    with db.write() as s:
        s.execute(text("UPDATE fleet SET margins = :m WHERE id = 1"), {"m": '[{"x": NaN}]'})
    with db.read() as s:
        (row,) = s.execute(select(dbmod.FleetRow)).scalars()
        assert math.isnan(row.margins[0]["x"])
    db.dispose()


def test_an_abandoned_coroutine_withdraws_its_write_unless_a_batch_has_taken_it(service, caplog):
    db, case = service
    caplog.set_level(logging.INFO, logger="advisor.service")

    async def main():
        db._local_writer.acquire()
        try:
            early = asyncio.create_task(db.abatched(_admit_op(case, sh.body("w", name="w"))))
            await _queued(db, 1)
            early.cancel()  # still queued: withdrawn, nothing written
            with pytest.raises(asyncio.CancelledError):
                await early
            assert db._pending == []
        finally:
            db._local_writer.release()
        # taken by a batch, then abandoned: the batch commits it and says so in the log
        started = threading.Event()
        go_on = threading.Event()

        def slow(s):
            started.set()
            go_on.wait(10)
            return admission.admit(s, case, sh.body("t", name="t"), ACTOR)

        late = asyncio.create_task(db.abatched(slow))
        while not started.is_set():
            await asyncio.sleep(0.01)
        late.cancel()
        with pytest.raises(asyncio.CancelledError):
            await late
        go_on.set()
        for _ in range(500):  # the batch ends in the writer thread; its log line follows
            if "after its request was abandoned" in caplog.text:
                break
            await asyncio.sleep(0.01)

    asyncio.run(main())
    with db.read() as s:
        assert [r.job_id for r in s.execute(select(JobRow)).scalars()] == ["t"]
        assert [r.idempotency_key for r in s.execute(select(DecisionRow)).scalars()] == ["t"]
    assert "admit t, committed after its request was abandoned" in caplog.text


def test_a_waker_that_fails_does_not_strand_the_rest_of_its_batch(service, caplog):
    db, case = service
    woken: list[int] = []

    def broken():
        raise RuntimeError("event loop is closed")

    batch = [_admission(case, sh.body(f"k{i}", name=f"j{i}")) for i in range(3)]
    batch[0].on_done = broken
    batch[1].on_done = lambda: woken.append(1)
    batch[2].on_done = lambda: woken.append(2)
    db._commit(batch)
    assert all(e.done for e in batch)
    assert woken == [1, 2]
    assert "could not wake the request of a finished write" in caplog.text
    assert _count(db, JobRow) == 3


def test_no_write_is_taken_once_the_database_is_disposed(tmp_path):
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'd.db'}")
    db, case = app.state.db, app.state.case

    async def main():
        out = await db.abatched(_admit_op(case, sh.body("a", name="a")))
        db.dispose()
        with pytest.raises(RuntimeError, match="disposed"):
            await db.abatched(_admit_op(case, sh.body("b", name="b")))
        return out

    assert asyncio.run(main())["outcome"] == "admit"
    assert db._pending == []


def test_a_row_written_the_old_way_replays_the_same_answer(service):
    # rows written before the decision row was written once kept decision_id and created_at
    # inside the stored response too; a replay of such a row gives the answer first given
    db, case = service
    body = sh.body("old", name="old")
    first = db.batched(_admit_op(case, body))
    with db.write() as s:
        row = s.get(DecisionRow, first["decision_id"])
        row.response = {k: v for k, v in first.items() if k != "replayed"}  # the old layout
    again = db.batched(_admit_op(case, body))
    assert again == {**first, "replayed": True}


def test_json_text_takes_what_the_standard_library_took():
    import numpy as np

    value = {"f": np.float64(1.5), "i": np.int64(3), "b": np.bool_(True), 7: "seven"}
    assert json.loads(dbmod._json_text(value)) == {"f": 1.5, "i": 3, "b": True, "7": "seven"}
    big = {"n": 2**70}  # beyond orjson's 64 bits: the standard library's encoder
    assert json.loads(dbmod._json_text(big)) == big
    assert json.loads(dbmod._json_text({"x": float("nan")})) == {"x": None}


def test_a_fleet_changed_by_another_process_is_read_again_reusing_unchanged_jobs(service):
    # another process (simulated by SQL on the same file) resizes one running job and bumps
    # the fleet's version: this process reads the fleet again; the changed job is validated
    # anew from its new data, the unchanged ones are the very Jobs it had
    from sqlalchemy import text

    from advisor.service.db import lock_fleet

    db, case = service
    for name in ("a", "b", "c"):
        db.batched(_admit_op(case, sh.body(name, name=name, gpus=10)))
    bump = text("UPDATE fleet SET version = version + 1 WHERE id = 1")
    with db.write() as s:
        s.execute(bump)  # another process wrote: this one reads the fleet (and keeps its data)
    with db.write() as s:
        before = admission.fleet_jobs(s, lock_fleet(s))
    with db.write() as s:
        row = s.get(JobRow, "b")
        s.execute(
            text("UPDATE jobs SET job = :j WHERE job_id = 'b'"),
            {"j": json.dumps({**row.job, "gpus": 7, "min_gpus": 7})},
        )
        s.execute(bump)
    with db.write() as s:
        after = admission.fleet_jobs(s, lock_fleet(s))
    assert [j.name for j in after] == ["a", "b", "c"]
    assert [j.gpus for j in after] == [10, 7, 10]
    assert after[0] is before[0]
    assert after[2] is before[2]
    assert after[1] is not before[1]
