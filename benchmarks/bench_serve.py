r"""Load benchmark of ``advisor serve``: admissions per second and their latency beside a
100-job running fleet, against ``/healthz`` in the same run.

What is measured
----------------
``advisor serve fleet`` is started as its own process on a free port of 127.0.0.1, on an SQLite
file in a temporary folder (or ``--db URL``, e.g. a PostgreSQL database), with a scheduler's
token. Then, in order:

1. *fleet*: ``--fleet`` jobs (default 100, each 100 H100 at ohio, T = 2 s, d = 0.8, fixed,
   ``min_gpus = gpus``) are admitted one after the other; every one must be admitted (not timed).
2. *rounds*: ``--rounds`` times (default 5), a burst and its baseline:

   - *burst*: ``--admissions`` requests (default 600) from ``--concurrency`` client threads
     (default 8), each thread with its own HTTP/1.1 keep-alive connection (the standard
     library's ``http.client``, lighter on the shared cores than ``httpx``: ``--client``).
     Every request is a fixed-schedule admission with a new idempotency key; every
     ``--defer-every``-th one (default 0: none) asks for 10⁶ GPUs with ``min_gpus = gpus``,
     which the grid cannot hold, so it is deferred; the others ask for 100 GPUs and are
     admitted. After each admission the thread releases one running job (``DELETE
     /v1/jobs/{id}``, the oldest of the fleet first), so the fleet stays at ``--fleet`` jobs ±
     the threads in flight. Each request's latency is the wall time from sending it to its
     whole answer (``time.perf_counter`` around the call). The server's CPU time (user and
     system, all its processes, from ``/proc``) is read around the burst.
   - *baseline*: the same number of ``GET /healthz`` from the same threads: the server's and
     the client's own cost per request on this machine now.
   - Before the burst, a fixed pure-Python loop is timed in the benchmark's process
     (``calibration_loop_ms``): the speed of a core at that moment. These machines are shared;
     that speed moves by up to 2x from one minute to the next, and the rates with it.

*Admissions per second* is the count of admission answers over the burst's wall time (the
releases between them included: the rate a scheduler sees while the fleet turns over); the
latency percentiles (p50, p90, p99, max) are over the admissions alone, by outcome too. The
goal (issue 19, item 7) is at least ``--goal-rate`` (default 200) admissions per second with a
p99 of at most ``--goal-p99-ms`` (default 50 ms) on SQLite for a 100-job fleet; it is judged on
the round of median rate, and the rounds that meet it are counted. Beside the rates: the
server's CPU milliseconds per admission and release (the figure the machine's load moves
least), the ratio of the burst's rate to the baseline's, and the load average.

Any answer other than 200 (or a deferred admission where an admit was meant, or the reverse)
stops the benchmark with an error before anything is written.

How to run
----------
From the repository root, in the venv with ``advisor[serve]``::

    python benchmarks/bench_serve.py
    python benchmarks/bench_serve.py --defer-every 10 --out /tmp/serve-defer.json
    python benchmarks/bench_serve.py --db postgresql+psycopg://postgres@127.0.0.1:55432/advisor

Options: ``--fleet`` (100), ``--admissions`` (600 a round), ``--rounds`` (5),
``--concurrency`` (8), ``--defer-every`` (0), ``--workers`` (1, uvicorn's worker processes),
``--db`` (an SQLite file in a temporary folder), ``--client`` (``stdlib``: http.client;
``httpx``), ``--access-log`` (the server's, off), ``--goal-rate`` (200 /s), ``--goal-p99-ms``
(50 ms), ``--out`` (default ``benchmarks/results/serve.json``). A table is printed, a row a
round; the goal is judged on the round of median rate.
"""

from __future__ import annotations

import argparse
import datetime as dt
import http.client
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))

from machine import machine_facts  # noqa: E402

from tests import service_helpers as sh  # noqa: E402
from tests import service_procs as sp  # noqa: E402

#: The size of a job that fits (admitted) and one the grid cannot hold (deferred) [GPUs].
FITS_GPUS = 100
TOO_LARGE_GPUS = 10**6


def _admission(key: str, name: str, gpus: int) -> dict[str, Any]:
    return sh.body(key, name=name, gpus=gpus, min_gpus=gpus)


class _Reply:
    """An answer's status and body, as the benchmark reads them (``httpx.Response``'s names)."""

    def __init__(self, status_code: int, content: bytes) -> None:
        self.status_code = status_code
        self.content = content

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", "replace")

    def json(self) -> Any:
        return json.loads(self.content)

    def raise_for_status(self) -> None:
        if self.status_code != 200:
            raise RuntimeError(f"HTTP {self.status_code}: {self.text[:300]}")


class LeanClient:
    """One HTTP/1.1 keep-alive connection through the standard library's ``http.client``, with
    the scheduler's token: the load generator (``--client stdlib``, the default).

    The clients share the machine's 2 cores with the server; ``httpx`` spends about 2 ms of
    CPU per request here, which the server's own rate then pays for. ``http.client`` spends a
    fraction of that, so the figure is more nearly the service's (``--client httpx`` measures
    with httpx, as the tests' clients are).
    """

    def __init__(self, server: sp.Server) -> None:
        self.conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
        self.headers = {**server.tokens.header("scheduler"), "Content-Type": "application/json"}

    def _call(self, method: str, path: str, body: Any = None) -> _Reply:
        data = None if body is None else json.dumps(body).encode("utf-8")
        self.conn.request(method, path, body=data, headers=self.headers)
        answer = self.conn.getresponse()
        return _Reply(answer.status, answer.read())

    def get(self, path: str) -> _Reply:
        return self._call("GET", path)

    def post(self, path: str, json: Any) -> _Reply:
        return self._call("POST", path, json)

    def delete(self, path: str) -> _Reply:
        return self._call("DELETE", path)

    def __enter__(self) -> LeanClient:
        return self

    def __exit__(self, *_: Any) -> None:
        self.conn.close()


def server_cpu_s(server: sp.Server) -> float:
    """CPU time [s] the server's processes (uvicorn's workers too) have used so far, user and
    system, from ``/proc/PID/stat``."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in server.pids():
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except FileNotFoundError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    return total


#: The load generators: a connection of one, by ``--client``.
CLIENTS = {"stdlib": LeanClient, "httpx": lambda server: server.client()}


def percentiles_ms(latencies_s: list[float]) -> dict[str, float | int]:
    """p50, p90, p99 and max of latencies [s], in ms, with their count (nearest rank)."""
    if not latencies_s:
        return {"count": 0}
    ordered = sorted(latencies_s)

    def rank(q: float) -> float:
        index = max(0, min(len(ordered) - 1, round(q * len(ordered) + 0.5) - 1))
        return ordered[index] * 1e3

    return {
        "count": len(ordered),
        "p50_ms": rank(0.50),
        "p90_ms": rank(0.90),
        "p99_ms": rank(0.99),
        "max_ms": ordered[-1] * 1e3,
        "mean_ms": statistics.fmean(ordered) * 1e3,
    }


def fill_fleet(server: sp.Server, n: int, client: str = "stdlib") -> list[str]:
    """Admit ``n`` jobs one after the other; their names, oldest first."""
    names = []
    with CLIENTS[client](server) as c:
        for i in range(n):
            name = f"fleet-{i:04d}"
            r = c.post("/v1/admissions", json=_admission(f"fleet-{i}", name, FITS_GPUS))
            if r.status_code != 200 or r.json()["outcome"] != "admit":
                msg = f"fleet job {i} not admitted: {r.status_code} {r.text[:300]}"
                raise RuntimeError(msg)
            names.append(name)
    return names


def _timed_threads(worker, concurrency: int, gate: threading.Barrier) -> float:
    """Run ``concurrency`` threads of ``worker``, timed from ``gate`` (every thread ready, its
    connection open) to the last one's end [s]."""
    threads = [threading.Thread(target=worker) for _ in range(concurrency)]
    for t in threads:
        t.start()
    gate.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return time.perf_counter() - t0


def burst(
    server: sp.Server,
    running: deque,
    n: int,
    concurrency: int,
    defer_every: int,
    client: str = "stdlib",
    first: int = 0,
) -> dict[str, Any]:
    """The burst of admissions (each admitted one followed by a release), requests ``first``
    to ``first + n - 1``; latencies [s]. ``running`` (the fleet's names, oldest first) is
    turned over in place."""
    lock = threading.Lock()
    next_index = iter(range(first, first + n))
    admit_lat: list[tuple[str, float]] = []
    release_lat: list[float] = []
    errors: list[str] = []
    start_gate = threading.Barrier(concurrency + 1)

    def worker() -> None:
        with CLIENTS[client](server) as c:
            c.get("/healthz")  # the connection opened before the clock starts
            start_gate.wait()
            while not errors:
                with lock:
                    i = next(next_index, None)
                if i is None:
                    return
                defer = defer_every > 0 and i % defer_every == defer_every - 1
                gpus = TOO_LARGE_GPUS if defer else FITS_GPUS
                name = f"burst-{i:05d}"
                t0 = time.perf_counter()
                r = c.post("/v1/admissions", json=_admission(f"burst-{i}", name, gpus))
                t1 = time.perf_counter()
                outcome = r.json().get("outcome") if r.status_code == 200 else None
                if outcome != ("defer" if defer else "admit"):
                    errors.append(f"request {i}: {r.status_code} {r.text[:300]}")
                    return
                with lock:
                    admit_lat.append((outcome, t1 - t0))
                    if outcome == "admit":
                        running.append(name)
                    old = running.popleft() if outcome == "admit" else None
                if old is not None:
                    t0 = time.perf_counter()
                    r = c.delete(f"/v1/jobs/{old}")
                    t1 = time.perf_counter()
                    if r.status_code != 200:
                        errors.append(f"release {old}: {r.status_code} {r.text[:300]}")
                        return
                    with lock:
                        release_lat.append(t1 - t0)

    def guarded() -> None:
        try:
            worker()
        except Exception as err:  # a client thread's fault stops the burst, named
            errors.append(f"client thread: {type(err).__name__}: {err}")

    wall_s = _timed_threads(guarded, concurrency, start_gate)
    if errors:
        raise RuntimeError("; ".join(errors[:5]))
    by_outcome: dict[str, list[float]] = {}
    for outcome, lat in admit_lat:
        by_outcome.setdefault(outcome, []).append(lat)
    return {
        "admissions": len(admit_lat),
        "releases": len(release_lat),
        "wall_s": wall_s,
        "admissions_per_s": len(admit_lat) / wall_s,
        "requests_per_s": (len(admit_lat) + len(release_lat)) / wall_s,
        "admission_latency": percentiles_ms([lat for _, lat in admit_lat]),
        "admission_latency_by_outcome": {k: percentiles_ms(v) for k, v in by_outcome.items()},
        "release_latency": percentiles_ms(release_lat),
        "fleet_after": len(running),
    }


def baseline(server: sp.Server, n: int, concurrency: int, client: str = "stdlib") -> dict[str, Any]:
    """``n`` ``GET /healthz`` from ``concurrency`` threads: the floor of a request here."""
    lat: list[float] = []
    lock = threading.Lock()
    left = iter(range(n))
    gate = threading.Barrier(concurrency + 1)

    def worker() -> None:
        with CLIENTS[client](server) as c:
            c.get("/healthz")
            gate.wait()
            while True:
                with lock:
                    if next(left, None) is None:
                        return
                t0 = time.perf_counter()
                r = c.get("/healthz")
                t1 = time.perf_counter()
                r.raise_for_status()
                with lock:
                    lat.append(t1 - t0)

    wall_s = _timed_threads(worker, concurrency, gate)
    return {"requests": len(lat), "wall_s": wall_s, "requests_per_s": len(lat) / wall_s} | {
        "latency": percentiles_ms(lat)
    }


def calibration_ms() -> float:
    """Time of a fixed pure-Python loop in this process now [ms]: how fast this machine's core
    is at the moment (the machine is shared; its speed moves by up to 2x between minutes)."""
    t0 = time.perf_counter()
    total = 0
    for i in range(2_000_000):
        total += i % 7
    return (time.perf_counter() - t0) * 1e3


def one_round(
    server: sp.Server, running: deque, args: argparse.Namespace, first: int
) -> dict[str, Any]:
    """A burst and the /healthz baseline after it, with the server's CPU over the burst."""
    cal = calibration_ms()
    load = list(os.getloadavg())
    cpu0 = server_cpu_s(server)
    result = burst(
        server, running, args.admissions, args.concurrency, args.defer_every, args.client, first
    )
    cpu1 = server_cpu_s(server)
    base = baseline(server, args.admissions, args.concurrency, args.client)
    lat = result["admission_latency"]
    return {
        "calibration_loop_ms": cal,
        "load_average_before": load,
        "burst": result,
        "server_cpu_ms_per_admission_and_release": (cpu1 - cpu0) / result["admissions"] * 1e3,
        "server_cpu_share_of_burst": (cpu1 - cpu0) / result["wall_s"],
        "baseline_healthz": base,
        "admissions_per_s_over_healthz_per_s": result["admissions_per_s"] / base["requests_per_s"],
        "goal_met": result["admissions_per_s"] >= args.goal_rate
        and lat["p99_ms"] <= args.goal_p99_ms,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fleet", type=int, default=100)
    p.add_argument("--admissions", type=int, default=600)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--concurrency", type=int, default=8)
    p.add_argument("--defer-every", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--db", default=None)
    p.add_argument("--client", choices=sorted(CLIENTS), default="stdlib")
    p.add_argument("--access-log", action="store_true", help="the server's access log on")
    p.add_argument("--goal-rate", type=float, default=200.0)
    p.add_argument("--goal-p99-ms", type=float, default=50.0)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "serve.json")
    args = p.parse_args(argv)

    facts = machine_facts()
    rounds = []
    with tempfile.TemporaryDirectory(prefix="bench-serve-") as tmp:
        db_url = args.db or f"sqlite:///{Path(tmp) / 'serve.db'}"
        tokens = sp.prepare_database(db_url)
        server = sp.Server(
            db_url,
            tokens,
            Path(tmp) / "server.log",
            workers=args.workers,
            extra_args=("--access-log",) if args.access_log else (),
        )
        server.start()
        try:
            running = deque(fill_fleet(server, args.fleet, args.client))
            for r in range(args.rounds):
                rounds.append(one_round(server, running, args, first=r * args.admissions))
        finally:
            server.stop()
    # the round of median rate judges the goal (a round's p99 with its own rate)
    by_rate = sorted(rounds, key=lambda r: r["burst"]["admissions_per_s"])
    median = by_rate[len(by_rate) // 2]
    out = {
        "benchmark": "bench_serve",
        "when": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": facts,
        "settings": {
            "database": db_url.split(":", 1)[0] if args.db else "sqlite (temporary file)",
            "fleet_jobs": args.fleet,
            "admissions_per_round": args.admissions,
            "rounds": args.rounds,
            "concurrency": args.concurrency,
            "defer_every": args.defer_every,
            "workers": args.workers,
            "client": args.client,
            "access_log": args.access_log,
            "goal_admissions_per_s": args.goal_rate,
            "goal_p99_ms": args.goal_p99_ms,
        },
        "median_round": rounds.index(median),
        "rounds_meeting_goal": sum(r["goal_met"] for r in rounds),
        "goal_met": median["goal_met"],
        "rounds": rounds,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"fleet {args.fleet} jobs, {args.rounds} rounds of {args.admissions} admissions (each"
        f" with a release), {args.concurrency} threads, client {args.client}"
    )
    print("round  admissions/s  p50 ms  p99 ms  server ms/pair  /healthz/s  ratio  loop ms")
    for i, r in enumerate(rounds):
        lat = r["burst"]["admission_latency"]
        mark = " *" if r is median else ""
        print(
            f"{i:5d}  {r['burst']['admissions_per_s']:12.1f}  {lat['p50_ms']:6.1f}  "
            f"{lat['p99_ms']:6.1f}  {r['server_cpu_ms_per_admission_and_release']:14.2f}  "
            f"{r['baseline_healthz']['requests_per_s']:10.1f}  "
            f"{r['admissions_per_s_over_healthz_per_s']:5.3f}  "
            f"{r['calibration_loop_ms']:7.1f}{mark}"
        )
    print(
        f"goal (>= {args.goal_rate:g} /s, p99 <= {args.goal_p99_ms:g} ms) on the median round (*):"
        f" {out['goal_met']}; met by {out['rounds_meeting_goal']} of {args.rounds} rounds"
    )
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
