"""Kubernetes webhooks: recorded ``AdmissionReview`` v1 documents through a FastAPI TestClient
with a fake ``admit``, the patches applied by ``jsonpatch`` (RFC 6902); and the webhook served
over HTTPS by uvicorn with a self-signed certificate (trustme), verified by httpx.

The documents are written from the examples of "Dynamic Admission Control"
(https://kubernetes.io/docs/reference/access-authn-authz/extensible-admission-controllers/,
"Request" and "Response"): the same envelope (``apiVersion: admission.k8s.io/v1``, ``kind:
AdmissionReview``, ``request.uid``, ``kind``, ``resource``, ``requestKind``, ``name``,
``namespace``, ``operation``, ``userInfo``, ``object``, ``oldObject``, ``options``, ``dryRun``),
with a Pod in place of the docs' Scale, plus the docs' Scale request itself.
"""

from __future__ import annotations

import base64
import copy
import json
import socket
import ssl
import threading
import time
from typing import Any

import pytest

fastapi = pytest.importorskip("fastapi")
jsonpatch = pytest.importorskip("jsonpatch")

from fastapi.testclient import TestClient  # noqa: E402

from advisor.integrations.client import NoAnswer  # noqa: E402
from advisor.integrations.kubernetes import make_router  # noqa: E402

UID = "705ab4f5-6393-11e8-b7cc-42010a800002"  # the docs' example request uid
KEY = f"k8s-ml-trainer-0-{UID}"

USER = {
    "username": "admin",
    "uid": "014fbff9a07c",
    "groups": ["system:authenticated", "my-admin-group"],
    "extra": {"some-key": ["some-value1", "some-value2"]},
}

POD = {
    "apiVersion": "v1",
    "kind": "Pod",
    "metadata": {
        "name": "trainer-0",
        "namespace": "ml",
        "annotations": {
            "advisor.grid/iteration-period-s": "2.4",
            "advisor.grid/duty": "0.8",
            "advisor.grid/knob": "pad:3.0",
        },
    },
    "spec": {
        "containers": [
            {"name": "sidecar", "image": "busybox"},
            {
                "name": "train",
                "image": "trainer:1",
                "env": [{"name": "EPOCHS", "value": "3"}],
                "resources": {
                    "limits": {"nvidia.com/gpu": "8", "cpu": "32"},
                    "requests": {"nvidia.com/gpu": "8"},
                },
            },
        ]
    },
}


def pod_review(pod: dict[str, Any] | None = None, **request: Any) -> dict[str, Any]:
    """An AdmissionReview v1 of a pod's CREATE (the docs' envelope)."""
    pod = copy.deepcopy(POD if pod is None else pod)
    body = {
        "uid": UID,
        "kind": {"group": "", "version": "v1", "kind": "Pod"},
        "resource": {"group": "", "version": "v1", "resource": "pods"},
        "requestKind": {"group": "", "version": "v1", "kind": "Pod"},
        "requestResource": {"group": "", "version": "v1", "resource": "pods"},
        "name": pod["metadata"].get("name"),
        "namespace": pod["metadata"].get("namespace"),
        "operation": "CREATE",
        "userInfo": USER,
        "object": pod,
        "oldObject": None,
        "options": {"apiVersion": "meta.k8s.io/v1", "kind": "CreateOptions"},
        "dryRun": False,
    }
    body.update(request)
    return {"apiVersion": "admission.k8s.io/v1", "kind": "AdmissionReview", "request": body}


#: The docs' example request, verbatim in substance: a Scale subresource UPDATE (not a pod).
SCALE_REVIEW = {
    "apiVersion": "admission.k8s.io/v1",
    "kind": "AdmissionReview",
    "request": {
        "uid": UID,
        "kind": {"group": "autoscaling", "version": "v1", "kind": "Scale"},
        "resource": {"group": "apps", "version": "v1", "resource": "deployments"},
        "subResource": "scale",
        "requestKind": {"group": "autoscaling", "version": "v1", "kind": "Scale"},
        "requestResource": {"group": "apps", "version": "v1", "resource": "deployments"},
        "requestSubResource": "scale",
        "name": "my-deployment",
        "namespace": "my-namespace",
        "operation": "UPDATE",
        "userInfo": USER,
        "object": {"apiVersion": "autoscaling/v1", "kind": "Scale"},
        "oldObject": {"apiVersion": "autoscaling/v1", "kind": "Scale"},
        "options": {"apiVersion": "meta.k8s.io/v1", "kind": "UpdateOptions"},
        "dryRun": False,
    },
}


class FakeAdmit:
    """``admit(job, key)`` answering a scripted outcome; records its calls."""

    def __init__(self, outcome: str = "admit", change: dict[str, Any] | None = None) -> None:
        self.outcome = outcome
        self.change = change or {}
        self.calls: list[tuple[dict[str, Any], str]] = []
        self.released: list[str] = []
        self.actors: list[str] = []

    def __call__(self, body: dict[str, Any], actor: str) -> dict[str, Any]:
        job, key = body["job"], body["idempotency_key"]
        self.calls.append((job, key))
        self.actors.append(actor)
        fixed = {**job, **self.change} if self.outcome != "defer" else None
        return {
            "decision_id": 7,
            "outcome": self.outcome,
            "job_id": job["name"],
            "job": fixed,
            "instruction": "pad the iteration to 3 s" if self.change else None,
            "reason": "binding inter-area mode 0.25 Hz, north: margin 1.2 mHz",
            "change": {"gpus": 4} if self.outcome == "defer" else None,
        }

    def release(self, job_id: str) -> None:
        self.released.append(job_id)


def client_for(admit: Any, **options: Any) -> TestClient:
    app = fastapi.FastAPI()
    release = getattr(admit, "release", None)
    app.include_router(make_router(admit, release=release, default_site="north", **options))
    return TestClient(app)


def response_of(client: TestClient, path: str, review: dict[str, Any]) -> dict[str, Any]:
    answer = client.post(path, json=review)
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert (body["apiVersion"], body["kind"]) == ("admission.k8s.io/v1", "AdmissionReview")
    assert body["response"]["uid"] == UID
    return body["response"]


def patched(pod: dict[str, Any], response: dict[str, Any]) -> dict[str, Any]:
    assert response["patchType"] == "JSONPatch"
    ops = json.loads(base64.b64decode(response["patch"]))
    return jsonpatch.apply_patch(pod, ops)


@pytest.mark.parametrize("path", ["/k8s/validate", "/k8s/mutate"])
def test_a_pod_without_a_declaration_and_a_non_pod_are_allowed_untouched(path):
    admit = FakeAdmit()
    client = client_for(admit)
    plain = copy.deepcopy(POD)
    del plain["metadata"]["annotations"]
    for review in (pod_review(plain), SCALE_REVIEW):
        response = response_of(client, path, review)
        assert response == {"uid": UID, "allowed": True}
    assert admit.calls == []


def test_an_admitted_pod_is_asked_with_its_job_and_key_and_annotated():
    admit = FakeAdmit()
    client = client_for(admit)
    assert response_of(client, "/k8s/validate", pod_review())["allowed"] is True
    response = response_of(client, "/k8s/mutate", pod_review())
    assert response["allowed"] is True
    after = patched(POD, response)
    assert after["metadata"]["annotations"]["advisor.grid/decision"] == "7"
    assert after["spec"] == POD["spec"]
    assert after["metadata"]["annotations"]["advisor.grid/admission-key"] == KEY
    assert [key for _, key in admit.calls] == [KEY, KEY]
    assert admit.actors == ["k8s-webhook:admin"] * 2
    job, _ = admit.calls[0]
    assert job == {
        "name": "ml/trainer-0",
        "site": "north",
        "gpus": 8,
        "iteration_period_s": 2.4,
        "duty": 0.8,
        "schedule": {"kind": "padding", "max_iteration_period_s": 3.0},
    }


def test_admit_changed_patches_annotations_and_the_training_containers_env():
    admit = FakeAdmit("admit_changed", {"iteration_period_s": 3.0, "duty": 0.64})
    client = client_for(admit)
    response = response_of(client, "/k8s/mutate", pod_review())
    after = patched(POD, response)
    notes = after["metadata"]["annotations"]
    assert (notes["advisor.grid/iteration-period-s"], notes["advisor.grid/duty"]) == ("3", "0.64")
    train = after["spec"]["containers"][1]
    assert train["env"] == [
        {"name": "EPOCHS", "value": "3"},
        {"name": "ADVISOR_ITERATION_PERIOD_S", "value": "3"},
        {"name": "ADVISOR_DUTY", "value": "0.64"},
    ]
    assert train["resources"] == POD["spec"]["containers"][1]["resources"]
    assert "env" not in after["spec"]["containers"][0]
    # the validating webhook: the pod as patched is the job as it will run; unpatched it is not
    assert response_of(client, "/k8s/validate", pod_review(after))["allowed"] is True
    refused = response_of(client, "/k8s/validate", pod_review())
    assert refused["allowed"] is False
    assert "pad the iteration to 3 s" in refused["status"]["message"]


def test_admit_changed_resizes_a_one_pod_job_and_refuses_a_many_pod_one():
    admit = FakeAdmit("admit_changed", {"gpus": 4})
    client = client_for(admit)
    after = patched(POD, response_of(client, "/k8s/mutate", pod_review()))
    resources = after["spec"]["containers"][1]["resources"]
    assert resources["limits"] == {"nvidia.com/gpu": "4", "cpu": "32"}
    assert resources["requests"] == {"nvidia.com/gpu": "4"}

    many = copy.deepcopy(POD)
    many["metadata"]["annotations"].update({"advisor.grid/gpus": "64", "advisor.grid/job": "llm"})
    admit = FakeAdmit("admit_changed", {"gpus": 32})
    response = response_of(client_for(admit), "/k8s/mutate", pod_review(many))
    assert response["allowed"] is False
    assert "32 GPUs in all" in response["status"]["message"]
    assert admit.calls[0][0]["gpus"] == 64
    assert admit.calls[0][1] == f"k8s-ml-llm-{UID}"
    assert admit.released == ["ml/llm"]


def test_a_deferred_pod_is_refused_with_the_reason_and_the_change():
    client = client_for(FakeAdmit("defer"))
    for path in ("/k8s/validate", "/k8s/mutate"):
        response = response_of(client, path, pod_review())
        assert response["allowed"] is False
        assert response["status"]["code"] == 403
        message = response["status"]["message"]
        assert "deferred: binding inter-area mode 0.25 Hz, north: margin 1.2 mHz" in message
        assert '{"gpus": 4}' in message
        assert "patch" not in response


def test_a_wrong_declaration_is_refused_naming_the_annotation():
    bad = copy.deepcopy(POD)
    bad["metadata"]["annotations"]["advisor.grid/duty"] = "1.5"
    admit = FakeAdmit()
    response = response_of(client_for(admit), "/k8s/validate", pod_review(bad))
    assert response["allowed"] is False
    assert "advisor.grid/duty" in response["status"]["message"]
    assert "out of range" in response["status"]["message"]
    assert admit.calls == []


def test_a_dry_run_reserves_nothing_and_a_delete_releases():
    admit = FakeAdmit()
    client = client_for(admit)
    response = response_of(client, "/k8s/mutate", pod_review(dryRun=True))
    assert response["allowed"] is True
    assert "dry run" in response["warnings"][0]
    assert admit.calls == []
    review = pod_review(operation="DELETE", object=None, oldObject=copy.deepcopy(POD))
    assert response_of(client, "/k8s/validate", review)["allowed"] is True
    assert admit.released == ["ml/trainer-0"]


def test_without_an_answer_the_pod_is_held_by_default_or_admitted_if_told():
    stop = threading.Event()

    def silent(body, actor):
        stop.wait(5)
        raise NoAnswer("never")

    try:
        held = response_of(client_for(silent, timeout_s=0.2), "/k8s/validate", pod_review())
        assert held["allowed"] is False
        assert "did not answer within 0.2 s" in held["status"]["message"]
        assert "held" in held["status"]["message"]
        let = client_for(silent, timeout_s=0.2, on_no_answer="admit")
        response = response_of(let, "/k8s/mutate", pod_review())
        assert response["allowed"] is True
        assert "unscreened" in response["warnings"][0]
    finally:
        stop.set()

    def unreachable(body, actor):
        raise NoAnswer("connection refused")

    assert response_of(client_for(unreachable), "/k8s/mutate", pod_review())["allowed"] is False


def test_a_body_that_is_no_admission_review_is_a_400():
    client = client_for(FakeAdmit())
    answer = client.post("/k8s/validate", json={"kind": "AdmissionReview"})
    assert answer.status_code == 400
    assert "admission.k8s.io/v1" in answer.json()["detail"]


def test_the_webhook_over_https_with_a_self_signed_certificate(tmp_path):
    trustme = pytest.importorskip("trustme")
    uvicorn = pytest.importorskip("uvicorn")
    httpx = pytest.importorskip("httpx")
    ca = trustme.CA()
    cert = ca.issue_cert("127.0.0.1", "localhost")
    cert_file, key_file, ca_file = tmp_path / "cert.pem", tmp_path / "key.pem", tmp_path / "ca.pem"
    cert.cert_chain_pems[0].write_to_path(str(cert_file))
    cert.private_key_pem.write_to_path(str(key_file))
    ca.cert_pem.write_to_path(str(ca_file))

    app = fastapi.FastAPI()
    app.include_router(make_router(FakeAdmit("defer"), default_site="north"))

    @app.post("/v1/admissions")
    def admissions(body: dict) -> dict:  # the contract's route, for the client's TLS settings
        return FakeAdmit()(body, "test")

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn.Config(
        app, ssl_certfile=str(cert_file), ssl_keyfile=str(key_file), log_level="warning"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        for _ in range(500):
            if server.started:
                break
            time.sleep(0.01)
        assert server.started
        url = f"https://127.0.0.1:{port}/k8s/validate"
        trusted = ssl.create_default_context(cafile=str(ca_file))
        answer = httpx.post(url, json=pod_review(), verify=trusted, timeout=10)
        assert answer.status_code == 200
        assert answer.json()["response"]["allowed"] is False
        with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
            httpx.post(url, json=pod_review(), timeout=10)  # the system's roots do not know it
        # the schedulers' client: ADVISOR_CA verifies the service; without it, no answer (held)
        from advisor.integrations.client import AdvisorClient, NoAnswer, Settings

        base = f"https://127.0.0.1:{port}"
        job = {"name": "j", "site": "north", "gpus": 8, "iteration_period_s": 2.0, "duty": 0.5}
        settings = Settings.from_env({"ADVISOR_URL": base, "ADVISOR_CA": str(ca_file)})
        with AdvisorClient(settings) as client:
            assert client.admit(job, "k1")["outcome"] == "admit"
        with (
            AdvisorClient(Settings.from_env({"ADVISOR_URL": base})) as client,
            pytest.raises(NoAnswer, match="CERTIFICATE_VERIFY_FAILED"),
        ):
            client.admit(job, "k2")
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()


def test_the_webhook_in_its_own_process_asks_the_service_over_http():
    from advisor.integrations.client import AdvisorClient, Settings
    from advisor.integrations.kubernetes import client_admit
    from tests.test_integrations_double import TOKEN, FakeService

    with FakeService() as service, AdvisorClient(Settings(service.url, TOKEN, timeout_s=2)) as http:
        admit, release = client_admit(http)
        client = client_for(admit)
        assert response_of(client, "/k8s/validate", pod_review())["allowed"] is True
        assert service.requests[0]["body"]["idempotency_key"] == KEY
        assert "ml/trainer-0" in service.running
        release("ml/trainer-0")
        assert service.requests[-1]["path"] == "/v1/jobs/ml%2Ftrainer-0"
        assert service.running == {}


def test_a_pod_of_generate_name_gets_its_jobs_name_written_on_it():
    admit = FakeAdmit()
    client = client_for(admit)
    unnamed = copy.deepcopy(POD)
    del unnamed["metadata"]["name"]
    unnamed["metadata"]["generateName"] = "trainer-"
    response = response_of(client, "/k8s/mutate", pod_review(unnamed))
    after = patched(unnamed, response)
    assert after["metadata"]["annotations"]["advisor.grid/job"] == "trainer-705ab4f5"
    # the validating webhook sees the mutated pod, under another request uid: the same job
    again = pod_review(after, uid="another-request-uid")
    assert client.post("/k8s/validate", json=again).json()["response"]["allowed"] is True
    assert [key for _, key in admit.calls] == [f"k8s-ml-trainer-705ab4f5-{UID}"] * 2
    gone = pod_review(operation="DELETE", object=None, oldObject=after)
    response_of(client, "/k8s/validate", gone)
    assert admit.released == ["ml/trainer-705ab4f5"]


def test_a_pod_made_again_under_its_old_name_is_asked_afresh_and_a_forged_key_is_replaced():
    admit = FakeAdmit()
    client = client_for(admit)
    response_of(client, "/k8s/mutate", pod_review())
    forged = copy.deepcopy(POD)
    forged["metadata"]["annotations"]["advisor.grid/admission-key"] = KEY
    later = pod_review(forged, uid="a-later-request")
    after = patched(forged, client.post("/k8s/mutate", json=later).json()["response"])
    assert after["metadata"]["annotations"]["advisor.grid/admission-key"] == (
        "k8s-ml-trainer-0-a-later-request"
    )
    assert [key for _, key in admit.calls] == [KEY, "k8s-ml-trainer-0-a-later-request"]


def test_without_an_answer_from_a_service_over_http_the_pod_is_held():
    from advisor.integrations.client import AdvisorClient, Settings
    from advisor.integrations.kubernetes import client_admit
    from tests.test_integrations_double import silent_server

    with silent_server() as url, AdvisorClient(Settings(url, timeout_s=0.3)) as http:
        admit, _ = client_admit(http)
        response = response_of(client_for(admit, timeout_s=5), "/k8s/mutate", pod_review())
    assert response["allowed"] is False
    assert "did not answer POST /v1/admissions within 0.3 s" in response["status"]["message"]


def test_a_refusal_with_a_status_refuses_the_pod_and_a_409_allows_it():
    class Refusal(Exception):
        def __init__(self, status, detail):
            self.status, self.detail = status, detail

    def refuse(status):
        def admit(body, actor):
            raise Refusal(status, "the detail")

        return admit

    response = response_of(client_for(refuse(422)), "/k8s/validate", pod_review())
    assert response["allowed"] is False
    assert "(422): the detail" in response["status"]["message"]
    response = response_of(client_for(refuse(409)), "/k8s/validate", pod_review())
    assert response["allowed"] is True
    assert "already decided: the detail" in response["warnings"][0]


def test_a_release_refused_is_said_and_an_unknown_job_is_no_error():
    class Refusal(Exception):
        def __init__(self, status):
            self.status, self.detail = status, "no"

    def releaser(status):
        def release(job_id):
            raise Refusal(status)

        return release

    gone = pod_review(operation="DELETE", object=None, oldObject=copy.deepcopy(POD))
    for status, warned in ((404, False), (403, True)):
        app = fastapi.FastAPI()
        app.include_router(make_router(FakeAdmit(), release=releaser(status), default_site="x"))
        response = response_of(TestClient(app), "/k8s/validate", gone)
        assert response["allowed"] is True
        assert ("warnings" in response) is warned
    # a deletion is never refused, even of a pod whose declaration is wrong (no site here)
    app = fastapi.FastAPI()
    app.include_router(make_router(FakeAdmit(), release=releaser(404)))
    assert response_of(TestClient(app), "/k8s/validate", gone)["allowed"] is True
