"""Property-based fuzzing of ``advisor serve``'s HTTP API from the OpenAPI it serves
(``/openapi.json``, schemathesis): every operation, with inputs that follow the schema and
inputs that break it, sent with an admin's token to a live server: no answer is a server error
(5xx). Bounded by examples, not time, and derandomized: the same inputs every run.

Marked ``service``: a run of its own (``pytest -m service``)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("fastapi")
schemathesis = pytest.importorskip("schemathesis")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402

from tests import service_helpers as sh  # noqa: E402
from tests import service_procs as sp  # noqa: E402

pytestmark = pytest.mark.service

#: Examples per operation and generation mode (schema-following and schema-breaking inputs).
EXAMPLES = 30
#: Fewer for the operations without inputs whose every call is costly: the compliance report
#: (a few seconds a call here, its figures and tables drawn each time).
EXAMPLES_OF = {"GET /v1/report": 3, "GET /v1/plan": 5}
#: Jobs running while the API is fuzzed (so that the plan, the report, resizes and releases
#: have a fleet to work on).
FLEET_JOBS = 3


@pytest.fixture(scope="module")
def live_api(tmp_path_factory):
    folder: Path = tmp_path_factory.mktemp("fuzz")
    db_url = f"sqlite:///{folder / 'serve.db'}"
    tokens = sp.prepare_database(db_url)
    server = sp.Server(db_url, tokens, folder / "server.log").start()
    try:
        with server.client() as c:
            for i in range(FLEET_JOBS):
                r = c.post("/v1/admissions", json=sh.body(f"seed-{i}", name=f"seed-{i}"))
                assert r.status_code == 200
                assert r.json()["outcome"] == "admit", r.text
        yield server
    finally:
        server.stop()


def _operations(base: str) -> list:
    """Every operation of the served OpenAPI."""
    served = schemathesis.openapi.from_url(f"{base}/openapi.json")
    return [result.ok() for result in served.get_all_operations()]


def test_the_served_openapi_has_the_contracts_operations(live_api):
    # the fuzzing below covers what /openapi.json lists; this pins that it lists the API
    labels = {op.label for op in _operations(live_api.base)}
    for label in (
        "POST /v1/admissions",
        "DELETE /v1/jobs/{job_id}",
        "PATCH /v1/jobs/{job_id}",
        "GET /v1/fleet",
        "PUT /v1/grid/scenario",
        "GET /v1/decisions",
        "POST /k8s/validate",
        "POST /k8s/mutate",
    ):
        assert label in labels, sorted(labels)


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
def test_no_input_gives_a_server_error(live_api, mode):
    headers = live_api.tokens.header("admin")
    failures = {}
    unbreakable = []
    calls: dict[str, int] = {}
    operations = _operations(live_api.base)
    for operation in operations:

        @settings(
            max_examples=EXAMPLES_OF.get(operation.label, EXAMPLES),
            derandomize=True,
            database=None,
            deadline=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(case=operation.as_strategy(generation_mode=mode))
        def run(case) -> None:
            calls[case.operation.label] = calls.get(case.operation.label, 0) + 1
            case.call_and_validate(
                base_url=live_api.base, headers=headers, checks=[not_a_server_error], timeout=120
            )

        try:
            run()
        except Unsatisfiable:
            # an operation without parameters or body has no input that breaks its schema
            assert mode == GenerationMode.NEGATIVE, operation.label
            unbreakable.append(operation.label)
        except Exception as err:  # every operation is tried, and every failure reported
            failures[operation.label] = f"{type(err).__name__}: {str(err)[:1500]}"
    assert len(operations) >= 10
    # the inputs were sent: the admissions' body, the richest input, got many examples
    assert calls.get("POST /v1/admissions", 0) >= EXAMPLES // 2, calls
    if mode == GenerationMode.NEGATIVE:
        assert set(unbreakable) <= {"GET /healthz", "GET /readyz", "GET /metrics", "GET /"}
    assert not failures, "\n\n".join(f"{k}\n{v}" for k, v in failures.items())
