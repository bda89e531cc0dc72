"""A small real HTTP server speaking the admission contract of issue 19 (``/work/brief/api.md``),
for the schedulers' integrations to be tested against until ``advisor serve`` lands; and a
server that accepts connections and never answers, for the no-answer policies.

The double decides by a table (job name -> outcome and the job as it will run); it keeps the
contract's rules that the integrations rely on: bearer token (401), the same idempotency key
answers the same decision (``replayed: true``) and reserves nothing twice, 409 for a name
already running, DELETE releases (404 unknown), job ids percent-decoded (``ns/name``).
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import unquote

import httpx
import pytest

TOKEN = "test-scheduler-token"

#: A decider: the requested job -> (outcome, job as it will run or None, instruction, change).
Decider = Callable[[dict[str, Any]], tuple[str, dict[str, Any] | None, str | None, Any]]


def admit_all(job: dict[str, Any]) -> tuple[str, dict[str, Any] | None, str | None, Any]:
    """Admit every job as requested."""
    return "admit", dict(job), None, None


class FakeService:
    """The contract's scheduler role on a real socket; ``requests`` records each call."""

    def __init__(self, decide: Decider = admit_all, token: str | None = TOKEN) -> None:
        self.decide = decide
        self.token = token
        self.requests: list[dict[str, Any]] = []
        self.decisions: dict[str, dict[str, Any]] = {}
        self.running: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._next_id = 1
        service = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def _send(self, status: int, body: Any) -> None:
                data = json.dumps(body).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def _handle(self, method: str) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length) if length else b""
                body = json.loads(raw) if raw else None
                service.requests.append(
                    {
                        "method": method,
                        "path": self.path,
                        "body": body,
                        "authorization": self.headers.get("Authorization"),
                    }
                )
                if service.token and self.headers.get("Authorization") != f"Bearer {service.token}":
                    self._send(401, {"detail": "Not authenticated"})
                    return
                status, answer = service.handle(method, self.path, body)
                self._send(status, answer)

            def do_POST(self) -> None:
                self._handle("POST")

            def do_DELETE(self) -> None:
                self._handle("DELETE")

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self._thread = threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    def handle(self, method: str, path: str, body: Any) -> tuple[int, Any]:
        """The contract's answer to one request."""
        with self._lock:
            if method == "POST" and path == "/v1/admissions":
                if not isinstance(body, dict) or not isinstance(body.get("idempotency_key"), str):
                    return 422, {
                        "detail": [{"loc": ["body", "idempotency_key"], "msg": "required"}]
                    }
                job = body.get("job")
                if not isinstance(job, dict) or not job.get("name"):
                    return 422, {"detail": [{"loc": ["body", "job", "name"], "msg": "required"}]}
                key = body["idempotency_key"]
                if key in self.decisions:
                    return 200, {**self.decisions[key], "replayed": True}
                if job["name"] in self.running:
                    return 409, {"detail": f"a running job is already named {job['name']}"}
                outcome, fixed, instruction, change = self.decide(job)
                decision = {
                    "decision_id": self._next_id,
                    "outcome": outcome,
                    "job_id": job["name"] if outcome != "defer" else None,
                    "job": fixed if outcome != "defer" else None,
                    "instruction": instruction,
                    "reason": f"{outcome} by the test double",
                    "margins": [],
                    "binding": None,
                    "safe_windows_s": [],
                    "change": change,
                    "case_hash": "0" * 64,
                    "advisor_version": "test",
                    "created_at": datetime.now(timezone.utc).isoformat(),
                    "replayed": False,
                }
                self._next_id += 1
                self.decisions[key] = decision
                if outcome != "defer":
                    self.running[job["name"]] = fixed or job
                return 200, decision
            if method == "DELETE" and path.startswith("/v1/jobs/"):
                job_id = unquote(path[len("/v1/jobs/") :])
                if job_id not in self.running:
                    return 404, {"detail": f"no running job {job_id}"}
                del self.running[job_id]
                return 200, {"job_id": job_id, "released": True}
            return 404, {"detail": "Not Found"}

    def __enter__(self) -> FakeService:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(timeout=5)


@contextmanager
def silent_server() -> Iterator[str]:
    """A listening socket that never accepts: connections are made, nothing is ever answered."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    sock.listen(64)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        sock.close()


def test_the_double_replays_a_key_and_refuses_a_running_name():
    with FakeService() as service:
        headers = {"Authorization": f"Bearer {TOKEN}"}
        job = {"name": "j1", "site": "north", "gpus": 8, "iteration_period_s": 2.0, "duty": 0.8}
        body = {"idempotency_key": "k1", "job": job}
        first = httpx.post(f"{service.url}/v1/admissions", json=body, headers=headers).json()
        again = httpx.post(f"{service.url}/v1/admissions", json=body, headers=headers).json()
        assert (first["replayed"], again["replayed"]) == (False, True)
        assert first["decision_id"] == again["decision_id"]
        other = {"idempotency_key": "k2", "job": job}
        assert (
            httpx.post(f"{service.url}/v1/admissions", json=other, headers=headers).status_code
            == 409
        )
        assert httpx.delete(f"{service.url}/v1/jobs/j1", headers=headers).status_code == 200
        assert httpx.delete(f"{service.url}/v1/jobs/j1", headers=headers).status_code == 404
        assert httpx.delete(f"{service.url}/v1/jobs/j1").status_code == 401


def test_the_silent_server_times_out():
    with silent_server() as url, pytest.raises(httpx.ReadTimeout):
        httpx.get(url, timeout=0.3)
