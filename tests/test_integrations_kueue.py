"""Kueue: the AdmissionCheck controller with the Kubernetes Python client against a local test
API server (a small HTTP server serving ``/apis/kueue.x-k8s.io/v1beta1/...`` lists, a watch, and
status PATCHes, which it applies with ``jsonpatch`` and records), and the admission service's
double over HTTP (``tests/test_integrations_double.py``).

The Workload documents are written from Kueue's own: the Workload of the "Workload" concept page
(https://kueue.sigs.k8s.io/docs/concepts/workload/: ``spec.podSets[].count``, ``template``,
``queueName``) and the status of KEP-3258's example (``status.admissionChecks[]`` with ``name``,
``state``, ``lastTransitionTime``, ``message``; ``conditions`` ``QuotaReserved``, ``Finished``);
the AdmissionCheck of the "Admission Check" page (``spec.controllerName``).
"""

from __future__ import annotations

import copy
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlsplit

import pytest

kubernetes = pytest.importorskip("kubernetes")
jsonpatch = pytest.importorskip("jsonpatch")

from advisor.integrations.client import AdvisorClient, Settings  # noqa: E402
from advisor.integrations.kueue import CONTROLLER_NAME, Controller  # noqa: E402
from tests.test_integrations_double import TOKEN, FakeService, silent_server  # noqa: E402

BASE = "/apis/kueue.x-k8s.io/v1beta1"
T0 = "2026-12-25T06:00:00Z"

CHECKS = [
    {
        "apiVersion": "kueue.x-k8s.io/v1beta1",
        "kind": "AdmissionCheck",
        "metadata": {"name": "advisor"},
        "spec": {"controllerName": CONTROLLER_NAME},
    },
    {
        "apiVersion": "kueue.x-k8s.io/v1beta1",
        "kind": "AdmissionCheck",
        "metadata": {"name": "prov-test"},
        "spec": {"controllerName": "kueue.x-k8s.io/provisioning-request", "retryDelayMinutes": 15},
        "status": {"conditions": [{"type": "Active", "status": "True"}]},
    },
]


def workload(
    name: str,
    *,
    annotations: dict[str, str] | None = None,
    state: str = "Pending",
    quota: bool = True,
    finished: bool = False,
    retry_count: int | None = None,
) -> dict[str, Any]:
    """A Workload of two pods of 8 GPUs, with the provisioning check Ready and ours ``state``."""
    notes = (
        {"advisor.grid/iteration-period-s": "2.4", "advisor.grid/duty": "0.8"}
        if annotations is None
        else annotations
    )
    ours: dict[str, Any] = {
        "name": "advisor",
        "state": state,
        "lastTransitionTime": T0,
        "message": "",
    }
    if retry_count is not None:
        ours["retryCount"] = retry_count
    conditions = [{"type": "QuotaReserved", "status": "True" if quota else "False"}]
    if finished:
        conditions.append({"type": "Finished", "status": "True", "reason": "Succeeded"})
    return {
        "apiVersion": "kueue.x-k8s.io/v1beta1",
        "kind": "Workload",
        "metadata": {"name": name, "namespace": "team-a", "uid": f"uid-{name}"},
        "spec": {
            "active": True,
            "queueName": "main",
            "podSets": [
                {
                    "name": "main",
                    "count": 2,
                    "template": {
                        "metadata": {"annotations": notes},
                        "spec": {
                            "containers": [
                                {
                                    "name": "container",
                                    "image": "registry.k8s.io/e2e-test-images/agnhost:2.53",
                                    "resources": {
                                        "requests": {"cpu": "1", "memory": "200Mi"},
                                        "limits": {"nvidia.com/gpu": "8"},
                                    },
                                }
                            ]
                        },
                    },
                }
            ],
        },
        "status": {
            "conditions": conditions,
            "admissionChecks": [
                {"name": "prov-test", "state": "Ready", "lastTransitionTime": T0, "message": ""},
                ours,
            ],
        },
    }


class ApiServer:
    """The few endpoints of kube-apiserver the controller uses; ``patches`` records PATCHes."""

    def __init__(self, workloads: list[dict[str, Any]], events: list[dict[str, Any]] | None = None):
        self.checks = copy.deepcopy(CHECKS)
        self.workloads = {w["metadata"]["name"]: copy.deepcopy(w) for w in workloads}
        self.events = list(events or [])
        self.patches: list[dict[str, Any]] = []
        api = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:
                pass

            def _send(self, status: int, body: Any) -> None:
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self) -> None:
                url = urlsplit(self.path)
                query = parse_qs(url.query)
                if url.path == f"{BASE}/admissionchecks":
                    self._send(200, {"kind": "AdmissionCheckList", "items": api.checks})
                elif url.path == f"{BASE}/workloads" and query.get("watch") == ["true"]:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Connection", "close")
                    self.end_headers()
                    if not api.events:
                        time.sleep(0.2)
                    while api.events:
                        self.wfile.write((json.dumps(api.events.pop(0)) + "\n").encode())
                        self.wfile.flush()
                    self.close_connection = True
                elif url.path == f"{BASE}/workloads":
                    items = list(api.workloads.values())
                    body = {"kind": "WorkloadList", "metadata": {"resourceVersion": "41"}}
                    self._send(200, {**body, "items": items})
                else:
                    self._send(404, {"kind": "Status", "code": 404})

            def do_PATCH(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(length))
                kind = self.headers.get("Content-Type")
                api.patches.append({"path": self.path, "content_type": kind, "body": body})
                parts = urlsplit(self.path).path.split("/")
                if parts[-3] == "admissionchecks":
                    check = next(c for c in api.checks if c["metadata"]["name"] == parts[-2])
                    check["status"] = body["status"]
                    self._send(200, check)
                    return
                stored = api.workloads[parts[-2]]
                try:
                    api.workloads[parts[-2]] = jsonpatch.apply_patch(stored, body)
                except (jsonpatch.JsonPatchException, jsonpatch.JsonPointerException) as exc:
                    self._send(422, {"kind": "Status", "code": 422, "message": str(exc)})
                    return
                self._send(200, api.workloads[parts[-2]])

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self._thread = threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    def workload_patches(self) -> list[dict[str, Any]]:
        return [p for p in self.patches if "/workloads/" in p["path"]]

    def check_of(self, name: str) -> dict[str, Any]:
        return self.workloads[name]["status"]["admissionChecks"][1]

    def __enter__(self) -> ApiServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()


def custom_objects(url: str) -> Any:
    configuration = kubernetes.client.Configuration(host=url)
    return kubernetes.client.CustomObjectsApi(kubernetes.client.ApiClient(configuration))


#: The service clients the tests made, closed after each test.
CLIENTS: list[AdvisorClient] = []


@pytest.fixture(autouse=True)
def _close_clients():
    yield
    while CLIENTS:
        CLIENTS.pop().close()


def controller(api_url: str, service_url: str, **options: Any) -> Controller:
    service = AdvisorClient(Settings(service_url, TOKEN, timeout_s=0.5))
    CLIENTS.append(service)
    return Controller(
        custom_objects(api_url), service.admit, service.release, default_site="north", **options
    )


def test_a_pending_check_is_set_ready_and_the_others_are_left_alone():
    workloads = [
        workload("sample-job"),
        workload("waiting", quota=False),
        workload("done-job", state="Ready", finished=True),
    ]
    with ApiServer(workloads) as api, FakeService() as service:
        patched, version = controller(api.url, service.url).reconcile_all()
        assert (patched, version) == (1, "41")
        (active,) = [p for p in api.patches if "/admissionchecks/" in p["path"]]
        assert active["path"] == f"{BASE}/admissionchecks/advisor/status"
        assert active["body"]["status"]["conditions"][0]["type"] == "Active"
        (patch,) = api.workload_patches()
        assert patch["path"] == f"{BASE}/namespaces/team-a/workloads/sample-job/status"
        assert patch["content_type"] == "application/json-patch+json"
        assert patch["body"][0] == {
            "op": "test",
            "path": "/status/admissionChecks/1/name",
            "value": "advisor",
        }
        check = api.check_of("sample-job")
        assert check["state"] == "Ready"
        assert check["message"].startswith("advisor: admitted")
        assert check["podSetUpdates"] == [
            {"name": "main", "annotations": {"advisor.grid/decision": "1"}}
        ]
        assert api.workloads["sample-job"]["status"]["admissionChecks"][0]["state"] == "Ready"
        assert api.check_of("waiting")["state"] == "Pending"
        asked = service.requests[0]["body"]
        assert asked["idempotency_key"] == "kueue-team-a-sample-job-uid-sample-job"
        assert asked["job"] == {
            "name": "team-a/sample-job",
            "site": "north",
            "gpus": 16,
            "iteration_period_s": 2.4,
            "duty": 0.8,
        }
        assert service.requests[1]["method"] == "DELETE"
        assert service.requests[1]["path"] == "/v1/jobs/team-a%2Fdone-job"


def test_a_deferred_workload_is_retried_after_the_delay_with_the_reason():
    def defer(job):
        return "defer", None, None, {"gpus": 8}

    with ApiServer([workload("sample-job")]) as api, FakeService(defer) as service:
        controller(api.url, service.url, retry_after_s=600).reconcile_all()
        check = api.check_of("sample-job")
        assert (check["state"], check["requeueAfterSeconds"]) == ("Retry", 600)
        assert "deferred: defer by the test double" in check["message"]
        assert '{"gpus": 8}' in check["message"]
        assert "podSetUpdates" not in check


def test_admit_changed_adds_the_admitted_schedule_or_retries_and_releases():
    def pad(job):
        return "admit_changed", {**job, "iteration_period_s": 3.0, "duty": 0.64}, "pad to 3 s", None

    with ApiServer([workload("sample-job")]) as api, FakeService(pad) as service:
        controller(api.url, service.url).reconcile_all()
        check = api.check_of("sample-job")
        assert check["state"] == "Ready"
        assert check["podSetUpdates"][0]["annotations"] == {
            "advisor.grid/decision": "1",
            "advisor.grid/admitted-iteration-period-s": "3",
            "advisor.grid/admitted-duty": "0.64",
        }
        assert "team-a/sample-job" in service.running

    def smaller(job):
        return "admit_changed", {**job, "gpus": 8}, "run on 8 GPUs", None

    with ApiServer([workload("sample-job")]) as api, FakeService(smaller) as service:
        controller(api.url, service.url).reconcile_all()
        check = api.check_of("sample-job")
        assert check["state"] == "Retry"
        assert "run on 8 GPUs" in check["message"]
        assert service.running == {}


def test_a_wrong_declaration_is_rejected_and_none_is_ready_unscreened():
    bad = workload("bad", annotations={"advisor.grid/iteration-period-s": "2.4"})
    plain = workload("plain", annotations={})
    with ApiServer([bad, plain]) as api, FakeService() as service:
        controller(api.url, service.url).reconcile_all()
        assert api.check_of("bad")["state"] == "Rejected"
        assert "advisor.grid/duty" in api.check_of("bad")["message"]
        assert api.check_of("plain")["state"] == "Ready"
        assert "not screened" in api.check_of("plain")["message"]
        assert service.requests == []


def test_without_an_answer_the_workload_is_held_or_admitted_if_told():
    with ApiServer([workload("sample-job")]) as api, silent_server() as url:
        controller(api.url, url, no_answer_retry_s=45).reconcile_all()
        check = api.check_of("sample-job")
        assert (check["state"], check["requeueAfterSeconds"]) == ("Retry", 45)
        assert "held (on_no_answer=hold)" in check["message"]
        assert "did not answer" in check["message"]
    with ApiServer([workload("sample-job")]) as api, silent_server() as url:
        controller(api.url, url, on_no_answer="admit").reconcile_all()
        assert api.check_of("sample-job")["state"] == "Ready"
        assert "unscreened" in api.check_of("sample-job")["message"]


def test_a_retried_workload_is_asked_again_under_a_new_key():
    with ApiServer([workload("sample-job", retry_count=2)]) as api, FakeService() as service:
        controller(api.url, service.url).reconcile_all()
        key = service.requests[0]["body"]["idempotency_key"]
        assert key == "kueue-team-a-sample-job-uid-sample-job-r2"


def test_the_watch_reconciles_modified_workloads_and_releases_deleted_ones():
    running = workload("old-job", state="Ready")
    events = [
        {"type": "MODIFIED", "object": workload("new-job")},
        {"type": "DELETED", "object": running},
    ]
    with ApiServer([], events) as api, FakeService() as service:
        api.workloads["new-job"] = workload("new-job", quota=False)  # listed before its quota
        service.running["team-a/old-job"] = {"name": "team-a/old-job"}
        stop = threading.Event()
        ctl = controller(api.url, service.url)
        thread = threading.Thread(target=ctl.run, args=(stop, 1), daemon=True)
        thread.start()
        try:
            for _ in range(500):
                if api.workload_patches() and "team-a/old-job" not in service.running:
                    break
                time.sleep(0.01)
        finally:
            stop.set()
            thread.join(timeout=10)
        (patch,) = api.workload_patches()
        assert patch["path"].endswith("/workloads/new-job/status")
        assert {"op": "replace", "path": "/status/admissionChecks/1/state", "value": "Ready"} in (
            patch["body"]
        )
        assert "team-a/old-job" not in service.running
