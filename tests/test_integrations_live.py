"""The integrations against the real ``advisor serve`` (the service branch's app on a fresh
SQLite file, under uvicorn on a loopback port): the Slurm prolog and epilog, the Kueue
controller and the Kubernetes webhooks included in the service's app.

This module needs ``advisor.service`` (issue 19's service) and its test helpers
(``tests/service_helpers.py``); before the two branches are merged it is skipped at import.
Outcomes that depend on the physics are checked against the screen itself
(``service_helpers.one_job_deviation_mhz``: the job alone on the served case), not assumed.
"""

from __future__ import annotations

import copy
import io
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("advisor.service.app")
pytest.importorskip("uvicorn")

import httpx
import uvicorn
from fastapi.testclient import TestClient

from advisor.case import load_case
from advisor.integrations.client import AdvisorClient, Settings
from advisor.integrations.kueue import Controller
from advisor.integrations.slurm import epilog, prolog
from advisor.service.app import create_app
from advisor.service.db import Database
from tests.service_helpers import CASE, make_tokens, one_job_deviation_mhz
from tests.test_integrations_kubernetes import POD, pod_review
from tests.test_integrations_kueue import ApiServer, custom_objects, workload


class Live:
    """The service on a loopback port; ``url``, ``tokens``, ``app``."""

    def __init__(self, db_file: Path) -> None:
        db_url = f"sqlite:///{db_file}"
        self.app = create_app(CASE, db_url)
        self.tokens = make_tokens(Database(db_url))
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning"))
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True
        )

    def jobs(self) -> list[str]:
        answer = httpx.get(f"{self.url}/v1/jobs", headers=self.tokens.header("viewer"))
        return [j["job_id"] for j in answer.json()]


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    service = Live(tmp_path / "advisor.db")
    service.thread.start()
    for _ in range(1000):
        if service.server.started:
            break
        time.sleep(0.01)
    assert service.server.started
    try:
        yield service
    finally:
        service.server.should_exit = True
        service.thread.join(timeout=10)
        service.sock.close()


def slurm_env(live: Live, jobid: str, comment: str, tmp_path: Path) -> dict[str, str]:
    scontrol = tmp_path / "scontrol"
    scontrol.write_text(f'#!/bin/sh\nprintf "%s\\n" "$*" >> "{tmp_path}/scontrol.log"\n')
    scontrol.chmod(0o755)
    return {
        "SLURM_JOB_ID": jobid,
        "SLURM_CLUSTER_NAME": "c1",
        "SLURM_JOB_COMMENT": comment,
        "ADVISOR_URL": live.url,
        "ADVISOR_TOKEN": live.tokens.scheduler,
        "ADVISOR_SITE": "ohio",
        "ADVISOR_TIMEOUT_S": "30",
        "ADVISOR_SCONTROL": str(scontrol),
    }


def run(module: Any, env: dict[str, str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    rc = module.run(env, stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def _too_big(gpus: int) -> bool:
    """Whether the job alone exceeds the served case's limit on some row (the screen's word)."""
    job = {"name": "x", "site": "ohio", "gpus": gpus, "iteration_period_s": 2.0, "duty": 0.8}
    return max(one_job_deviation_mhz(job).values()) > load_case(CASE).max_deviation_mhz


def test_slurm_prolog_and_epilog_against_the_service(live, tmp_path):
    small, huge = 5000, 900_000
    assert not _too_big(small)
    assert _too_big(huge)
    env = slurm_env(live, "1", f"advisor:T=2.0,d=0.8,gpus={small}", tmp_path)
    assert run(prolog, env)[0] == 0
    assert run(prolog, env)[0] == 0  # the same key again: replayed, nothing reserved twice
    assert live.jobs() == ["slurm-c1-1"]
    rc, _, err = run(prolog, slurm_env(live, "2", f"advisor:T=2.0,d=0.8,gpus={huge}", tmp_path))
    assert rc == 1
    assert "deferred" in err
    assert "the change that would fit: run " in err
    # a size that fits only smaller, with min_gpus letting it shrink: changed, so held and released
    comment = f"advisor:T=2.0,d=0.8,gpus={huge},min_gpus={small}"
    rc, _, err = run(prolog, slurm_env(live, "3", comment, tmp_path))
    assert rc == 1
    assert "admitted only as changed" in err
    assert live.jobs() == ["slurm-c1-1"]
    rc, out, _ = run(epilog, env)
    assert rc == 0
    assert "released" in out
    assert live.jobs() == []


def test_kueue_controller_against_the_service(live):
    declared = {
        "advisor.grid/iteration-period-s": "2.0",
        "advisor.grid/duty": "0.8",
        "advisor.grid/site": "ohio",
    }
    settings = Settings(live.url, live.tokens.scheduler, timeout_s=30)
    with (
        ApiServer([workload("sample-job", annotations=declared)]) as api,
        AdvisorClient(settings) as service,
    ):
        controller = Controller(custom_objects(api.url), service.admit, service.release)
        assert controller.reconcile_all()[0] == 1
        assert api.check_of("sample-job")["state"] == "Ready"
        assert live.jobs() == ["team-a/sample-job"]
        finished = workload("sample-job", annotations=declared, state="Ready", finished=True)
        controller.reconcile(finished, {"advisor"})
        assert live.jobs() == []


def test_the_webhooks_in_the_service_app(live):
    client = TestClient(live.app)
    pod = copy.deepcopy(POD)
    pod["metadata"]["annotations"]["advisor.grid/site"] = "ohio"
    assert client.post("/k8s/validate", json=pod_review(pod)).status_code == 401
    headers = live.tokens.header("scheduler")
    mutated = client.post("/k8s/mutate", json=pod_review(pod), headers=headers).json()
    assert mutated["response"]["allowed"] is True
    assert mutated["response"]["patchType"] == "JSONPatch"
    validated = client.post("/k8s/validate", json=pod_review(pod), headers=headers).json()
    assert validated["response"]["allowed"] is True
    assert live.jobs() == ["ml/trainer-0"]
    big = copy.deepcopy(pod)
    big["metadata"]["name"] = "huge-0"
    big["metadata"]["annotations"]["advisor.grid/gpus"] = "900000"
    refused = client.post("/k8s/mutate", json=pod_review(big), headers=headers).json()
    assert refused["response"]["allowed"] is False
    assert "deferred" in refused["response"]["status"]["message"]
