"""``advisor serve``'s HTTP API through FastAPI's TestClient, on an SQLite file in tmp_path:
tokens and roles, validation by the case schema, idempotency, the audit, metrics, health, the
status page."""

from __future__ import annotations

import hashlib
import logging
import os

import pytest

pytest.importorskip("fastapi")

from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import select

from advisor import __version__
from advisor.service import migrations
from advisor.service.app import create_app
from advisor.service.db import DecisionRow, JobRow, TokenRow
from tests import service_helpers as sh


@pytest.fixture
def service(tmp_path):
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'serve.db'}")
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        yield app, client, tokens
    app.state.db.dispose()


def post(client, tokens, key="k1", role="scheduler", **fields):
    return client.post("/v1/admissions", json=sh.body(key, **fields), headers=tokens.header(role))


# ---- tokens and roles ----
def test_tokens_are_stored_as_their_sha256_only(service):
    app, _, tokens = service
    with app.state.db.read() as s:
        rows = s.execute(select(TokenRow)).scalars().all()
    stored = {r.role: r.sha256 for r in rows}
    for role in ("viewer", "scheduler", "admin"):
        text = getattr(tokens, role)
        assert len(text) >= 43  # token_urlsafe(32): 32 bytes in base64 without padding
        assert stored[role] == hashlib.sha256(text.encode()).hexdigest()
        assert all(text not in (r.sha256, r.name) for r in rows)


def test_no_token_or_a_wrong_one_is_401_and_a_role_outside_is_403(service):
    _, client, tokens = service
    r = client.post("/v1/admissions", json=sh.body("k"))
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    bad = {"Authorization": "Bearer " + tokens.scheduler[:-2] + "xx"}
    assert client.post("/v1/admissions", json=sh.body("k"), headers=bad).status_code == 401
    assert post(client, tokens, role="viewer").status_code == 403
    assert client.get("/v1/jobs").status_code == 401
    for role in ("viewer", "scheduler", "admin"):
        assert client.get("/v1/jobs", headers=tokens.header(role)).status_code == 200
    scenario = {"hour": "h0", "values": {}}
    for role, status in (("viewer", 403), ("scheduler", 403), ("admin", 200)):
        r = client.put("/v1/grid/scenario", json=scenario, headers=tokens.header(role))
        assert r.status_code == status, role
    # admin may do everything, scheduler admits
    assert post(client, tokens, key="a", role="admin", name="by-admin").status_code == 200
    assert post(client, tokens, key="s", role="scheduler", name="by-sched").status_code == 200


def test_the_token_is_never_logged(service, caplog):
    _, client, tokens = service
    caplog.set_level(logging.DEBUG)
    post(client, tokens, key="k1")
    post(client, tokens, key="k1")
    client.get("/v1/fleet", headers=tokens.header("viewer"))
    client.post("/v1/admissions", json=sh.body("k2"), headers={"Authorization": "Bearer nope"})
    client.get("/v1/decisions", headers=tokens.header("admin"))
    assert "decision 1: admit j1 by slurm-1" in caplog.text  # the decision is logged
    assert "decision 1 (replayed): admit j1 by slurm-1" in caplog.text
    for text in (tokens.viewer, tokens.scheduler, tokens.admin, "nope"):
        assert text not in caplog.text


# ---- validation by the case schema ----
def test_a_job_the_case_schema_refuses_is_422_with_its_field_path(service):
    _, client, tokens = service
    r = post(client, tokens, duty=1.2)
    assert r.status_code == 422
    assert ["body", "job", "duty"] in [e["loc"] for e in r.json()["detail"]]
    r = post(client, tokens, gpus=0)
    assert ["body", "job", "gpus"] in [e["loc"] for e in r.json()["detail"]]
    r = post(client, tokens, colour="blue")  # not a field of advisor.case.Job
    assert r.status_code == 422
    assert ["body", "job", "colour"] in [e["loc"] for e in r.json()["detail"]]
    # the case's own checks: the site, the GPU model, min_gpus against gpus
    r = post(client, tokens, site="atlantis")
    assert r.status_code == 422
    (entry,) = r.json()["detail"]
    assert entry["loc"] == ["body", "job", "site"]
    assert "no such site" in entry["msg"]
    assert entry["input"] == "atlantis"
    r = post(client, tokens, min_gpus=9000)
    assert [e["loc"] for e in r.json()["detail"]] == [["body", "job", "min_gpus"]]
    r = client.post("/v1/admissions", json={"job": sh.job()}, headers=tokens.header("scheduler"))
    assert ["body", "idempotency_key"] in [e["loc"] for e in r.json()["detail"]]


# ---- admissions, idempotency, the fleet ----
def test_an_admission_reserves_the_job_and_answers_the_contract(service):
    _, client, tokens = service
    r = post(client, tokens, key="k1", name="slurm-42")
    assert r.status_code == 200
    d = r.json()
    assert d["outcome"] == "admit"
    assert d["job_id"] == "slurm-42"
    assert d["job"]["gpus"] == 5000
    assert d["replayed"] is False
    assert d["advisor_version"] == __version__
    assert len(d["case_hash"]) == 64
    assert d["created_at"].endswith("+00:00")
    # 2 modes x 4 observed areas of cases/fleet.yaml
    assert {(m["mode"], m["area"]) for m in d["margins"]} == {
        (mode, area)
        for mode in ("north-south", "coastal")
        for area in ("north", "central", "south", "coastal")
    }
    for m in d["margins"]:
        assert m["margin_mhz"] == pytest.approx(m["limit_mhz"] - m["deviation_mhz"], abs=1e-9)
    jobs = client.get("/v1/jobs", headers=tokens.header("viewer")).json()
    assert [j["job_id"] for j in jobs] == ["slurm-42"]
    fleet = client.get("/v1/fleet", headers=tokens.header("viewer")).json()
    assert fleet["margins"] == d["margins"]
    # a second job of the same name while it runs
    r = post(client, tokens, key="k2", name="slurm-42")
    assert r.status_code == 409
    assert "already running" in r.json()["detail"]


def test_the_same_key_replays_the_decision_and_reserves_nothing_twice(service):
    app, client, tokens = service
    first = post(client, tokens, key="k1").json()
    again = post(client, tokens, key="k1")
    assert again.status_code == 200
    assert again.json() == {**first, "replayed": True}
    with app.state.db.read() as s:
        assert len(s.execute(select(JobRow)).scalars().all()) == 1
        assert len(s.execute(select(DecisionRow)).scalars().all()) == 1
    other = post(client, tokens, key="k1", gpus=4000)
    assert other.status_code == 409
    assert "another request body" in other.json()["detail"]


def test_a_deferred_request_reserves_nothing_and_replays_as_deferred(service):
    _, client, tokens = service
    # 10**6 GPUs: far over the 36 mHz limit (one 5 000-GPU job deviates 0.43 mHz on coastal)
    big = post(client, tokens, key="big", gpus=1_000_000).json()
    assert big["outcome"] == "defer"
    assert big["job"] is None
    assert big["binding"]["margin_mhz"] < 0
    assert (
        post(client, tokens, key="big", gpus=1_000_000).json()["decision_id"] == big["decision_id"]
    )
    assert client.get("/v1/jobs", headers=tokens.header("viewer")).json() == []


def test_an_admission_changed_reserves_the_job_as_it_will_run(service):
    _, client, tokens = service
    # 10**6 GPUs do not fit; the owner accepts as few as 1 000: the largest size that fits is
    # admitted (advisor.admission: exact largest size), and that is what the fleet holds
    d = post(client, tokens, key="k1", name="big", gpus=1_000_000, min_gpus=1000).json()
    assert d["outcome"] == "admit_changed"
    assert 1000 <= d["job"]["gpus"] < 1_000_000
    assert d["instruction"]
    assert d["binding"]["margin_mhz"] >= 0
    (running,) = client.get("/v1/jobs", headers=tokens.header("viewer")).json()
    assert running["job"]["gpus"] == d["job"]["gpus"]
    assert running["request"]["gpus"] == 1_000_000  # the request kept beside it, for re-plans
    # one GPU more than admitted would not have fitted: a fixed request of that size defers
    more = post(client, tokens, key="k2", name="more", gpus=1)
    assert more.json()["outcome"] == "defer"


def test_a_fleet_changed_by_another_process_is_screened_as_it_is(service):
    # the admission keeps the running jobs per state of the fleet row; another worker's change
    # (here written straight into the database, as another process would) moves the state,
    # so the next admission reads the fleet again
    app, client, tokens = service
    assert post(client, tokens, key="k1", name="small").json()["outcome"] == "admit"
    # 400 000 GPUs take about 34 of the 36 mHz on the binding row (one 40 000-GPU copy about
    # 3.4: service_helpers.envelope_fit gives k = 10 copies)
    big = sh.job("big", gpus=400_000, min_gpus=400_000)
    from advisor.service.db import DecisionRow, FleetRow, utc_now

    with app.state.db.write() as s:
        fleet = s.get(FleetRow, 1)
        row = DecisionRow(
            kind="admission", idempotency_key="other", request_sha256="0" * 64, request={},
            job_id="big", outcome="admit", response={}, margins=[], case_hash="x",
            advisor_version="x", actor="other-worker", created_at=utc_now(),
        )  # fmt: skip
        s.add(row)
        s.flush()
        s.add(JobRow(job_id="big", job=big, request=big, decision_id=row.id,
                     admitted_at=utc_now()))  # fmt: skip
        fleet.version += 1
        fleet.updated_at = utc_now()
    d = post(client, tokens, key="k2", name="x", gpus=40_000, min_gpus=40_000).json()
    assert d["outcome"] == "defer"
    # and alone beside the small job it would have fitted
    client.delete("/v1/jobs/big", headers=tokens.header("scheduler"))
    d = post(client, tokens, key="k3", name="x", gpus=40_000, min_gpus=40_000).json()
    assert d["outcome"] == "admit"


def test_release_and_resize(service):
    _, client, tokens = service
    post(client, tokens, key="k1", name="ns/pod-a")
    h = tokens.header("scheduler")
    r = client.patch("/v1/jobs/ns/pod-a", json={"gpus": 6000}, headers=h)
    assert r.status_code == 200
    assert r.json()["outcome"] == "admit"
    assert client.get("/v1/jobs/ns/pod-a", headers=h).json()["job"]["gpus"] == 6000
    r = client.patch("/v1/jobs/ns/pod-a", json={"gpus": 10**9}, headers=h)
    assert r.json()["outcome"] == "defer"
    assert client.get("/v1/jobs/ns/pod-a", headers=h).json()["job"]["gpus"] == 6000
    assert client.patch("/v1/jobs/nobody", json={"gpus": 1}, headers=h).status_code == 404
    assert client.patch("/v1/jobs/ns/pod-a", json={"gpus": 0}, headers=h).status_code == 422
    r = client.delete("/v1/jobs/ns/pod-a", headers=h)
    assert r.json() == {"job_id": "ns/pod-a", "released": True}
    assert client.delete("/v1/jobs/ns/pod-a", headers=h).status_code == 404
    fleet = client.get("/v1/fleet", headers=h).json()
    assert fleet["jobs"] == []
    assert all(m["deviation_mhz"] == 0 for m in fleet["margins"])


def test_a_scenario_hour_changes_the_screen(service):
    _, client, tokens = service
    post(client, tokens, key="k1")
    before = client.get("/v1/fleet", headers=tokens.header("viewer")).json()["margins"]
    # less inertia at coastal: the same job deviates more there (eq. 5: the gain falls with E)
    values = {"coastal.kinetic_energy_gws": 4.5}
    r = client.put(
        "/v1/grid/scenario", json={"hour": "h7", "values": values}, headers=tokens.header("admin")
    )
    assert r.status_code == 200
    after = client.get("/v1/fleet", headers=tokens.header("viewer")).json()
    assert after["scenario"] == {"hour": "h7", "values": values}
    d = post(client, tokens, key="k2", name="j2").json()
    assert d["scenario"] == {"hour": "h7", "values": values}  # recorded with the decision
    audit = client.get("/v1/decisions", headers=tokens.header("viewer")).json()
    assert [r["scenario"] for r in audit] == [{}, {"hour": "h7", "values": values}]
    key = ("coastal", "coastal")
    dev = {(m["mode"], m["area"]): m["deviation_mhz"] for m in before}
    dev_after = {(m["mode"], m["area"]): m["deviation_mhz"] for m in after["margins"]}
    assert dev_after[key] > dev[key]
    r = client.put(
        "/v1/grid/scenario",
        json={"values": {"atlantis.kinetic_energy_gws": 1.0}},
        headers=tokens.header("admin"),
    )
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "values", "atlantis.kinetic_energy_gws"]


# ---- the audit ----
def test_every_decision_is_recorded_with_its_inputs_and_who_asked(service):
    _, client, tokens = service
    d = post(client, tokens, key="k1", name="a").json()
    post(client, tokens, key="k2", name="b", role="admin")
    client.delete("/v1/jobs/a", headers=tokens.header("scheduler"))
    rows = client.get("/v1/decisions", headers=tokens.header("viewer")).json()
    assert [(r["kind"], r["outcome"], r["actor"]) for r in rows] == [
        ("admission", "admit", "slurm-1"),
        ("admission", "admit", "ops-1"),
        ("release", "released", "slurm-1"),
    ]
    first = rows[0]
    assert first["request"] == sh.body("k1", name="a")
    assert first["case_hash"] == d["case_hash"]
    assert first["advisor_version"] == __version__
    assert first["margins"] == d["margins"]
    assert first["idempotency_key"] == "k1"
    since = rows[1]["created_at"]
    later = client.get("/v1/decisions", params={"since": since}, headers=tokens.header("viewer"))
    assert [r["decision_id"] for r in later.json()] == [
        rows[1]["decision_id"],
        rows[2]["decision_id"],
    ]
    r = client.get("/v1/decisions", params={"since": "noon"}, headers=tokens.header("viewer"))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "since"]


# ---- operations ----
def _metrics(client) -> dict[str, list]:
    text = client.get("/metrics").text
    return {f.name: f.samples for f in text_string_to_metric_families(text)}


def test_metrics_count_decisions_by_outcome_and_gauge_the_margins(service):
    _, client, tokens = service
    post(client, tokens, key="k1", name="a")
    post(client, tokens, key="k2", name="b")
    post(client, tokens, key="k3", name="c", gpus=1_000_000)
    m = _metrics(client)
    counts = {
        (s.labels["kind"], s.labels["outcome"]): s.value
        for s in m["advisor_decisions"]
        if s.name == "advisor_decisions_total"
    }
    assert counts == {("admission", "admit"): 2, ("admission", "defer"): 1}
    hist = {
        s.labels["kind"]: s.value
        for s in m["advisor_decision_latency_seconds"]
        if s.name == "advisor_decision_latency_seconds_count"
    }
    assert hist == {"admission": 3}
    fleet = client.get("/v1/fleet", headers=tokens.header("viewer")).json()["margins"]
    gauges = {(s.labels["mode"], s.labels["area"]): s.value for s in m["advisor_fleet_margin_mhz"]}
    assert gauges == {(r["mode"], r["area"]): pytest.approx(r["margin_mhz"]) for r in fleet}
    assert m["advisor_running_jobs"][0].value == 2
    assert [(s.labels, s.value) for s in m["advisor_process_info"]] == [
        ({"pid": str(os.getpid())}, 1)  # the app runs in this process
    ]


def test_health_and_readiness(service, tmp_path):
    app, client, _ = service
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200
    assert r.json()["revision"] == r.json()["head"] == migrations.head_revision(app.state.db.engine)
    # a database behind the migrations' head is not ready
    from alembic import command

    command.downgrade(migrations.config(app.state.db.engine), "base")
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["revision"] is None


def test_readiness_says_when_the_database_does_not_answer(service, monkeypatch):
    app, client, _ = service
    from sqlalchemy.exc import OperationalError

    def down():
        raise OperationalError("SELECT 1", {}, ConnectionRefusedError("refused"))

    monkeypatch.setattr(app.state.db, "read", down)
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["status"] == "unavailable"
    assert client.get("/healthz").status_code == 200  # the process still answers


def test_the_status_page_shows_margins_jobs_and_decisions(service):
    _, client, tokens = service
    post(client, tokens, key="k1", name="slurm-<7>")
    page = client.get("/")
    assert page.status_code == 200
    html = page.text
    assert "slurm-&lt;7&gt;" in html  # escaped
    assert "<7>" not in html
    assert html.count("<tr class=") == 8  # one row per mode and observed area
    assert "north-south" in html
    assert "coastal" in html
    assert "grid: the case's modes" in html
    r = client.put(
        "/v1/grid/scenario",
        json={"hour": "2026-07-01T14", "values": {"coastal.kinetic_energy_gws": 8.0}},
        headers=tokens.header("admin"),
    )
    assert r.status_code == 200
    assert "grid: hour 2026-07-01T14 (1 value set)" in client.get("/").text


def test_a_private_status_page_asks_for_a_token(tmp_path):
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'p.db'}", private=True)
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        assert client.get("/").status_code == 401
        assert client.get("/", headers=tokens.header("viewer")).status_code == 200
    app.state.db.dispose()


def test_openapi_is_served_with_the_case_schema(service):
    _, client, _ = service
    spec = client.get("/openapi.json").json()
    assert "/v1/admissions" in spec["paths"]
    assert "Job" in spec["components"]["schemas"]
    assert "iteration_period_s" in spec["components"]["schemas"]["Job"]["properties"]
    assert client.get("/docs").status_code == 200


def test_the_fleet_survives_a_restart_in_the_database(tmp_path):
    url = f"sqlite:///{tmp_path / 'serve.db'}"
    app = create_app(sh.CASE, url)
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        first = post(client, tokens, key="k1").json()
    app.state.db.dispose()
    again = create_app(sh.CASE, url)
    with TestClient(again) as client:
        replay = post(client, tokens, key="k1").json()
        assert replay == {**first, "replayed": True}
        fleet = client.get("/v1/fleet", headers=tokens.header("viewer")).json()
        assert [j["job_id"] for j in fleet["jobs"]] == ["j1"]
    again.state.db.dispose()


def test_a_restart_on_a_case_without_a_running_jobs_site_is_refused(tmp_path):
    from advisor.case import case_from_dict, load_case
    from advisor.errors import CaseError

    url = f"sqlite:///{tmp_path / 'serve.db'}"
    app = create_app(sh.CASE, url)
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        assert post(client, tokens, key="k1", name="at-harbor", site="harbor").status_code == 200
    app.state.db.dispose()
    data = load_case(sh.CASE).model_dump(mode="json", exclude_none=True)
    del data["sites"]["harbor"]
    data["jobs"] = [j for j in data["jobs"] if j["site"] != "harbor"]
    other = case_from_dict(data, "other.yaml")
    with pytest.raises(CaseError, match=r"running job 'at-harbor': job\.site: no such site"):
        create_app(other, url)


def _pod_review(uid: str) -> dict:
    """An AdmissionReview v1 of a pod's CREATE declaring its job (advisor.integrations'
    annotations), 8 GPUs at ohio."""
    annotations = {
        "advisor.grid/iteration-period-s": "2.0",
        "advisor.grid/duty": "0.8",
        "advisor.grid/site": "ohio",
        "advisor.grid/gpu-model": "H100",
    }
    pod = {
        "apiVersion": "v1",
        "kind": "Pod",
        "metadata": {"name": "trainer-0", "namespace": "ml", "annotations": annotations},
        "spec": {
            "containers": [
                {"name": "train", "image": "t", "resources": {"limits": {"nvidia.com/gpu": "8"}}}
            ]
        },
    }
    request = {
        "uid": uid,
        "kind": {"group": "", "version": "v1", "kind": "Pod"},
        "resource": {"group": "", "version": "v1", "resource": "pods"},
        "name": "trainer-0",
        "namespace": "ml",
        "operation": "CREATE",
        "userInfo": {"username": "alice"},
        "object": pod,
        "oldObject": None,
        "dryRun": False,
    }
    return {"apiVersion": "admission.k8s.io/v1", "kind": "AdmissionReview", "request": request}


@pytest.mark.parametrize("open_", [False, True], ids=["token", "open"])
def test_the_kubernetes_webhooks_ask_a_token_unless_open(tmp_path, open_):
    pytest.importorskip("advisor.integrations.kubernetes")
    app = create_app(sh.CASE, f"sqlite:///{tmp_path / 'k.db'}", k8s_webhook_open=open_)
    tokens = sh.make_tokens(app.state.db)
    with TestClient(app) as client:
        r = client.post("/k8s/validate", json=_pod_review("u1"))
        assert r.status_code == (200 if open_ else 401)
        r = client.post("/k8s/validate", json=_pod_review("u2"), headers=tokens.header("scheduler"))
        assert r.status_code == 200
        assert r.json()["response"]["allowed"] is True
        assert client.post(
            "/k8s/validate", json=_pod_review("u3"), headers=tokens.header("viewer")
        ).status_code == (200 if open_ else 403)
        (job,) = client.get("/v1/jobs", headers=tokens.header("viewer")).json()
        assert job["job_id"] == "ml/trainer-0"
        assert job["job"]["gpus"] == 8
        audit = client.get("/v1/decisions", headers=tokens.header("viewer")).json()
        assert audit[0]["actor"] == "k8s-webhook:alice"
    app.state.db.dispose()


# ---- PATCH with an idempotency key ----
def _decisions(app) -> list[DecisionRow]:
    with app.state.db.read() as s:
        return s.execute(select(DecisionRow).order_by(DecisionRow.id)).scalars().all()


def test_a_keyed_resize_replays_its_decision_and_changes_nothing(service):
    app, client, tokens = service
    h = tokens.header("scheduler")
    assert post(client, tokens, key="k1", name="a").json()["outcome"] == "admit"
    first = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "r1"}, headers=h)
    assert first.status_code == 200
    assert first.json()["outcome"] == "admit"
    assert first.json()["replayed"] is False
    # the job moves on (a resize without a key), then the first resize is retried
    assert client.patch("/v1/jobs/a", json={"gpus": 7000}, headers=h).json()["outcome"] == "admit"
    again = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "r1"}, headers=h)
    assert again.status_code == 200
    assert again.json() == {**first.json(), "replayed": True}
    assert client.get("/v1/jobs/a", headers=h).json()["job"]["gpus"] == 7000  # unchanged
    rows = _decisions(app)
    assert [(r.kind, r.idempotency_key) for r in rows] == [
        ("admission", "k1"),
        ("resize", "r1"),
        ("resize", None),
    ]
    assert rows[1].request == {"job_id": "a", "gpus": 6000, "idempotency_key": "r1"}
    # released since: the retry still gets the decision it made
    client.delete("/v1/jobs/a", headers=h)
    late = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "r1"}, headers=h)
    assert late.status_code == 200
    assert late.json()["decision_id"] == first.json()["decision_id"]
    assert len(_decisions(app)) == 4  # the release only


def test_a_resize_key_with_another_request_is_409_naming_the_decision(service):
    app, client, tokens = service
    h = tokens.header("scheduler")
    post(client, tokens, key="k1", name="a")
    post(client, tokens, key="k2", name="b")
    d = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "r1"}, headers=h).json()
    n = len(_decisions(app))
    other_size = client.patch("/v1/jobs/a", json={"gpus": 6500, "idempotency_key": "r1"}, headers=h)
    other_job = client.patch("/v1/jobs/b", json={"gpus": 6000, "idempotency_key": "r1"}, headers=h)
    for r in (other_size, other_job):
        assert r.status_code == 409
        assert f"decision {d['decision_id']}, a resize of job 'a'" in r.json()["detail"]
    # keys are shared with the admissions, both ways
    admitted = _decisions(app)[0]
    r = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "k1"}, headers=h)
    assert r.status_code == 409
    assert f"decision {admitted.id}, an admission of job 'a'" in r.json()["detail"]
    r = post(client, tokens, key="r1", name="c")
    assert r.status_code == 409
    assert f"decision {d['decision_id']}" in r.json()["detail"]
    assert len(_decisions(app)) == n  # nothing recorded by a refusal
    assert client.get("/v1/jobs/b", headers=h).json()["job"]["gpus"] == 5000


def test_a_resize_without_a_key_is_decided_each_time_and_a_bad_key_is_422(service):
    app, client, tokens = service
    h = tokens.header("scheduler")
    post(client, tokens, key="k1", name="a")
    ids = [
        client.patch("/v1/jobs/a", json={"gpus": 6000}, headers=h).json()["decision_id"]
        for _ in range(2)
    ]
    assert ids[0] != ids[1]
    assert [r.kind for r in _decisions(app)] == ["admission", "resize", "resize"]
    for key in ("", "x" * 256, 12):
        r = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": key}, headers=h)
        assert r.status_code == 422, key
        assert [e["loc"] for e in r.json()["detail"]] == [["body", "idempotency_key"]]
    ok = client.patch("/v1/jobs/a", json={"gpus": 6000, "idempotency_key": "x" * 255}, headers=h)
    assert ok.status_code == 200
    spec = client.get("/openapi.json").json()["components"]["schemas"]
    assert spec["ResizeRequest"]["properties"]["idempotency_key"]["anyOf"][0]["maxLength"] == 255


# ---- 422 answers with the case loader's messages ----
def test_a_bad_job_gets_the_case_loaders_messages(service):
    # the messages advisor.case._pydantic_problems gives a case file's job, under body.job
    from advisor.service.admit import AdmitError, checked_job

    app, client, tokens = service
    cases = {
        "duty 80": ({"duty": 80}, ["body", "job", "duty"], "duty is a fraction, so 80 % is 0.8"),
        "unknown key": (
            {"colour": "blue"},
            ["body", "job", "colour"],
            "unknown key (not in the case schema)",
        ),
        # the key left out (None drops it below): case._missing_schedule_fields' message
        "no period": (
            {"iteration_period_s": None},
            ["body", "job", "iteration_period_s"],
            "required field is missing",
        ),
    }
    for what, (fields, loc, hint) in cases.items():
        job = {k: v for k, v in sh.job(**fields).items() if v is not None}
        r = client.post(
            "/v1/admissions",
            json={"idempotency_key": "k", "job": job},
            headers=tokens.header("scheduler"),
        )
        assert r.status_code == 422, what
        detail = r.json()["detail"]
        assert all(e["loc"][:2] == ["body", "job"] for e in detail), what
        with pytest.raises(AdmitError) as refused:
            checked_job(app.state.case, job)
        loader = refused.value.detail  # the loader's own entries
        assert [(e["loc"], e["msg"]) for e in detail] == [(e["loc"], e["msg"]) for e in loader]
        assert loc in [e["loc"] for e in detail], what
        assert any(hint in e["msg"] for e in detail), what
    # pydantic's error type kept where it names the same field
    r = post(client, tokens, duty=80)
    assert r.json()["detail"][0]["type"] == "less_than"
    assert r.json()["detail"][0]["input"] == 80


def test_the_loaders_messages_replace_only_the_jobs_errors(service):
    _, client, tokens = service
    h = tokens.header("scheduler")
    # a bad key beside a bad job: the key's error stays FastAPI's, the job's is the loader's
    r = client.post(
        "/v1/admissions", json={"idempotency_key": "", "job": sh.job(duty=80)}, headers=h
    )
    detail = {tuple(e["loc"]): e for e in r.json()["detail"]}
    assert set(detail) == {("body", "idempotency_key"), ("body", "job", "duty")}
    assert detail["body", "idempotency_key"]["type"] == "string_too_short"
    assert "80 % is 0.8" in detail["body", "job", "duty"]["msg"]
    # no job at all, a body that is no object: FastAPI's own
    r = client.post("/v1/admissions", json={"idempotency_key": "k"}, headers=h)
    assert r.json()["detail"][0]["loc"] == ["body", "job"]
    assert r.json()["detail"][0]["type"] == "missing"
    r = client.post("/v1/admissions", json=[1, 2], headers=h)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][0] == "body"
    # another route's 422 is FastAPI's (PATCH is strict: a string is not a size)
    post(client, tokens, key="k1", name="a")
    r = client.patch("/v1/jobs/a", json={"gpus": "80"}, headers=h)
    assert r.status_code == 422
    assert r.json()["detail"] == [
        {"type": "int_type", "loc": ["body", "gpus"], "msg": "Input should be a valid integer",
         "input": "80"}
    ]  # fmt: skip


def test_an_empty_period_is_a_422_naming_it_not_a_500(service):
    # a job given ``"iteration_period_s": null`` passes the schema (the field is optional for
    # an accumulation knob) and was once screened, failing inside; the loader refuses it
    _, client, tokens = service
    job = sh.job("nul", iteration_period_s=None)
    r = client.post(
        "/v1/admissions",
        json={"idempotency_key": "nul", "job": job},
        headers=tokens.header("scheduler"),
    )
    assert r.status_code == 422, r.text
    (entry,) = r.json()["detail"]
    assert entry["loc"] == ["body", "job", "iteration_period_s"]
    assert "needs a value" in entry["msg"]
