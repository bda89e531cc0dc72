"""``advisor serve`` as it is deployed: the command started in its own process on a free local
port (uvicorn), asked by many threads at once, and its status page read by a real browser
(Playwright driving Debian's chromium). Marked ``service``: a run of their own
(``pytest -m service``), outside the default run."""

from __future__ import annotations

import os
import socket
import ssl
import subprocess
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
httpx = pytest.importorskip("httpx")

from advisor.service import migrations  # noqa: E402
from advisor.service.db import Database  # noqa: E402
from tests import service_helpers as sh  # noqa: E402

pytestmark = pytest.mark.service

#: Most seconds to wait for the server to answer /healthz after it is started.
START_TIMEOUT_S = 60.0
#: Each request's timeout [s]: 50 writers queue on one lock, each a screen of a few ms.
REQUEST_TIMEOUT_S = 60.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveService:
    """``advisor serve CASE`` in a subprocess on 127.0.0.1, with a token of each role; on an
    SQLite file in ``tmp_path`` unless ``db_url`` is given, with ``workers`` processes."""

    def __init__(
        self,
        tmp_path: Path,
        db_url: str | None = None,
        workers: int = 1,
        tls: tuple[Path, Path, Path] | None = None,
    ) -> None:
        self.url_db = db_url or f"sqlite:///{tmp_path / 'live.db'}"
        db = Database(self.url_db)
        migrations.upgrade(db.engine)
        self.tokens = sh.make_tokens(db)
        db.dispose()
        self.port = _free_port()
        self.verify: bool | ssl.SSLContext = True
        self.base = f"http://127.0.0.1:{self.port}"
        if tls is not None:
            self.base = f"https://localhost:{self.port}"
            # trust the CA that signed the server's certificate
            self.verify = ssl.create_default_context(cafile=str(tls[2]))
        root = str(Path(__file__).resolve().parents[1])
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]),
        }
        code = "from advisor.service.cli import serve_app; serve_app(prog_name='advisor serve')"
        args = [sys.executable, "-c", code, sh.CASE, "--db", self.url_db, "--port", str(self.port)]
        args += ["--workers", str(workers)]
        if tls is not None:
            args += ["--tls-cert", str(tls[0]), "--tls-key", str(tls[1])]
        self.log = (tmp_path / "server.log").open("w")
        self.proc = subprocess.Popen(args, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        try:
            self._wait()
        except BaseException:
            self.close()
            raise

    def _wait(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if self.proc.poll() is not None:
                msg = f"the server exited with {self.proc.returncode}: {self._log_text()}"
                raise RuntimeError(msg)
            try:
                health = httpx.get(f"{self.base}/healthz", timeout=1.0, verify=self.verify)
                if health.status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                msg = f"the server did not answer in {START_TIMEOUT_S} s: {self._log_text()}"
                raise RuntimeError(msg)
            time.sleep(0.1)

    def _log_text_all(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()

    def _log_text(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text()[-2000:]

    def client(self, role: str = "scheduler") -> httpx.Client:
        return httpx.Client(
            base_url=self.base,
            headers=self.tokens.header(role),
            timeout=REQUEST_TIMEOUT_S,
            verify=self.verify,
        )

    def close(self) -> None:
        if self.log.closed:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


@pytest.fixture
def live(tmp_path, request):
    service = LiveService(tmp_path, workers=getattr(request, "param", 1))
    yield service
    service.close()


def _fire(client: httpx.Client, bodies: list[dict]) -> list[httpx.Response]:
    """POST every body at once, each from its own thread, released together by a barrier."""
    barrier = threading.Barrier(len(bodies))

    def one(body: dict) -> httpx.Response:
        barrier.wait()
        return client.post("/v1/admissions", json=body)

    with ThreadPoolExecutor(max_workers=len(bodies)) as pool:
        return list(pool.map(one, bodies))


@pytest.mark.parametrize("live", [1, 2], indirect=True, ids=["one-worker", "two-workers"])
def test_fifty_racing_requests_for_the_last_margin_admit_exactly_k(live):
    # 40 000 H100 at ohio, T = 2 s, d = 0.8, fixed, min_gpus = gpus: one such job deviates
    # d1 per mode and area (its screen), n of them n*d1 under the envelope rule, so exactly
    # k = floor(limit / d1) fit on the binding row (service_helpers.envelope_fit)
    request = sh.job("x", gpus=40_000, min_gpus=40_000)
    k, tie = sh.envelope_fit(request)
    assert 1 <= k < 50
    assert tie > 1e-3  # limit / d1 is not a whole number: the k-th fits, the (k+1)-th does not
    bodies = [
        {"idempotency_key": f"race-{i}", "job": {**request, "name": f"race-{i}"}} for i in range(50)
    ]
    with live.client() as client:
        responses = _fire(client, bodies)
        assert [r.status_code for r in responses] == [200] * 50
        outcomes = Counter(r.json()["outcome"] for r in responses)
        assert outcomes == {"admit": k, "defer": 50 - k}
        jobs = client.get("/v1/jobs").json()
        assert len(jobs) == k
        admitted = {r.json()["job_id"] for r in responses if r.json()["outcome"] == "admit"}
        assert {j["job_id"] for j in jobs} == admitted
        fleet = client.get("/v1/fleet").json()
        assert min(m["margin_mhz"] for m in fleet["margins"]) >= 0
        decisions = client.get("/v1/decisions").json()
        assert len(decisions) == 50
    log = live._log_text_all()
    assert "POST /v1/admissions" not in log  # uvicorn's access log is off unless --access-log
    assert log.count("by slurm-1 (binding") == 50  # one line per decision
    assert all(t not in log for t in (live.tokens.viewer, live.tokens.scheduler))


def test_racing_retries_of_one_key_make_one_decision(live):
    body = sh.body("retry-1", name="retried")
    with live.client() as client:
        responses = _fire(client, [body] * 20)
        assert [r.status_code for r in responses] == [200] * 20
        ids = {r.json()["decision_id"] for r in responses}
        assert len(ids) == 1
        assert sum(not r.json()["replayed"] for r in responses) == 1
        assert [j["job_id"] for j in client.get("/v1/jobs").json()] == ["retried"]
        assert len(client.get("/v1/decisions").json()) == 1


def test_the_status_page_in_a_browser(live):
    sync = pytest.importorskip("playwright.sync_api")
    chromium = Path("/usr/bin/chromium")
    if not chromium.exists():
        pytest.skip("needs /usr/bin/chromium (apt-get install chromium)")
    with live.client() as client:
        assert client.post("/v1/admissions", json=sh.body("p1", name="pod-a")).status_code == 200
        big = sh.body("p2", name="pod-b", gpus=1_000_000)
        assert client.post("/v1/admissions", json=big).json()["outcome"] == "defer"
        margins = client.get("/v1/fleet").json()["margins"]
    with sync.sync_playwright() as p:
        quiet = ["--disable-background-networking", "--disable-component-update"]
        quiet += ["--disable-sync", "--no-first-run", "--disable-quic"]
        browser = p.chromium.launch(executable_path=str(chromium), args=quiet)
        try:
            page = browser.new_page(viewport={"width": 1024, "height": 900})
            page.goto(f"{live.base}/")
            assert "advisor serve" in page.title()
            rows = page.locator("#margins tbody tr")
            assert rows.count() == len(margins) == 8
            cells = [rows.nth(i).locator("td").all_inner_texts() for i in range(rows.count())]
            assert [(c[0], c[1]) for c in cells] == [(m["mode"], m["area"]) for m in margins]
            worst = min(margins, key=lambda m: m["margin_mhz"])
            bold = page.locator("#margins tr.binding td").all_inner_texts()
            assert bold[:2] == [worst["mode"], worst["area"]]
            assert page.locator("#jobs tbody tr td").first.inner_text() == "pod-a"
            outcomes = page.locator("#decisions tbody tr td:nth-child(4)").all_inner_texts()
            assert outcomes == ["admit", "defer"]
            # nothing wider than the screen
            width = page.evaluate("document.documentElement.scrollWidth")
            assert width <= 1024
        finally:
            browser.close()


def test_https_with_a_certificate_of_our_own_ca(tmp_path):
    # webhooks need HTTPS: advisor serve --tls-cert --tls-key, a client verifying against the CA
    trustme = pytest.importorskip("trustme")
    ca = trustme.CA()
    issued = ca.issue_cert("localhost", "127.0.0.1")
    cert, key, ca_file = tmp_path / "cert.pem", tmp_path / "key.pem", tmp_path / "ca.pem"
    issued.private_key_pem.write_to_path(str(key))
    cert.write_bytes(b"".join(pem.bytes() for pem in issued.cert_chain_pems))
    ca.cert_pem.write_to_path(str(ca_file))
    live = LiveService(tmp_path, tls=(cert, key, ca_file))
    try:
        with live.client() as client:
            r = client.post("/v1/admissions", json=sh.body("tls-1", name="tls"))
            assert r.status_code == 200
            assert r.json()["outcome"] == "admit"
        with pytest.raises(httpx.ConnectError):  # a client that does not trust the CA
            httpx.get(f"{live.base}/healthz", timeout=5.0)
    finally:
        live.close()


def test_the_plan_and_the_report_of_the_running_fleet(live):
    with live.client() as client:
        assert client.get("/v1/plan").status_code == 409  # nothing running
        padded = sh.job(
            "a", min_gpus=1000, schedule={"kind": "padding", "max_iteration_period_s": 4.0}
        )
        assert (
            client.post("/v1/admissions", json={"idempotency_key": "a", "job": padded}).json()[
                "outcome"
            ]
            == "admit"
        )
        assert client.patch("/v1/jobs/a", json={"gpus": 6000}).json()["outcome"] == "admit"
        plan = client.get("/v1/plan", headers=live.tokens.header("viewer")).json()
        assert plan["status"] == "optimal"
        (row,) = plan["plan"]
        # re-planned from the request (its knob) at the size it runs at
        assert (row["job"], row["requested_gpus"], row["n_gpu"]) == ("a", 6000, 6000)
        report = client.get("/v1/report")
        assert report.status_code == 200
        assert report.headers["content-type"].startswith("text/html")
        assert "<html" in report.text[:500].lower()
        assert ">a<" in report.text  # the running job in the report's tables


@pytest.mark.parametrize("live", [1, 2], indirect=True, ids=["one-worker", "two-workers"])
def test_racing_retries_of_one_resize_key_make_one_decision(live):
    # 20 copies of one keyed PATCH at once (each from its own thread, released by a barrier):
    # the key is checked inside the fleet's lock, so exactly one resize is decided and the
    # others replay it; without the check each would record a decision of its own
    with live.client() as client:
        assert client.post("/v1/admissions", json=sh.body("a1", name="a")).status_code == 200
        body = {"gpus": 6000, "idempotency_key": "resize-a-1"}
        barrier = threading.Barrier(20)

        def one(_: int) -> httpx.Response:
            barrier.wait()
            return client.patch("/v1/jobs/a", json=body)

        with ThreadPoolExecutor(max_workers=20) as pool:
            responses = list(pool.map(one, range(20)))
        assert [r.status_code for r in responses] == [200] * 20
        assert len({r.json()["decision_id"] for r in responses}) == 1
        assert sum(not r.json()["replayed"] for r in responses) == 1
        assert {r.json()["outcome"] for r in responses} == {"admit"}
        assert client.get("/v1/jobs/a").json()["job"]["gpus"] == 6000
        kinds = [d["kind"] for d in client.get("/v1/decisions").json()]
        assert kinds == ["admission", "resize"]
