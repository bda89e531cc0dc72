"""Prometheus metrics at ``/metrics``.

- ``advisor_decisions_total{kind, outcome}``: decisions made, counted from the audit table at
  each scrape, so every worker and replica reports the same totals and a restart loses none;
- ``advisor_decision_latency_seconds{kind}``: a histogram of this process's decision times [s];
- ``advisor_fleet_margin_mhz{mode, area}``, ``advisor_fleet_deviation_mhz{mode, area}``: the
  running fleet's margin and deviation per mode and observed area, as last screened [mHz];
- ``advisor_running_jobs``: jobs in the fleet;
- ``advisor_write_batches_total``, ``advisor_batched_writes_total``: this process's group
  commit, its transactions and the writes they held (the ratio is the mean batch);
- ``advisor_process_info{pid}``: always 1, naming the process that answered the scrape, so that
  the per-process series above can be told apart behind several workers or replicas.

Each application has its own registry (no global state shared between apps in one process).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import func, select

from .db import Database, DecisionRow, JobRow, fleet_row

__all__ = ["Metrics"]

#: Buckets of the latency histogram [s]: the goal is a p99 within 50 ms.
LATENCY_BUCKETS_S = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0)


class _FleetCollector(Collector):
    """Reads the decisions' counts and the fleet's margins from the database at each scrape."""

    def __init__(self, db: Database) -> None:
        self.db = db

    def collect(self) -> Iterator[Metric]:
        decided = CounterMetricFamily(
            "advisor_decisions", "Decisions made, by kind and outcome", labels=["kind", "outcome"]
        )
        margin = GaugeMetricFamily(
            "advisor_fleet_margin_mhz",
            "Running fleet's margin to the limit per mode and observed area [mHz]",
            labels=["mode", "area"],
        )
        deviation = GaugeMetricFamily(
            "advisor_fleet_deviation_mhz",
            "Running fleet's frequency deviation per mode and observed area [mHz]",
            labels=["mode", "area"],
        )
        jobs = GaugeMetricFamily("advisor_running_jobs", "Jobs in the running fleet")
        with self.db.read() as s:
            counts = s.execute(
                select(DecisionRow.kind, DecisionRow.outcome, func.count()).group_by(
                    DecisionRow.kind, DecisionRow.outcome
                )
            ).all()
            rows = fleet_row(s).margins
            n_jobs = s.execute(select(func.count()).select_from(JobRow)).scalar_one()
        for kind, outcome, n in counts:
            decided.add_metric([kind, outcome], n)
        for r in rows:
            margin.add_metric([r["mode"], r["area"]], _num(r.get("margin_mhz")))
            deviation.add_metric([r["mode"], r["area"]], _num(r.get("deviation_mhz")))
        jobs.add_metric([], n_jobs)
        batches = CounterMetricFamily(
            "advisor_write_batches",
            "Transactions of this process's group commit (each one commit)",
            value=self.db.batches,
        )
        writes = CounterMetricFamily(
            "advisor_batched_writes",
            "Writes (admissions, releases, resizes) this process committed in those batches",
            value=self.db.batched_writes,
        )
        process = GaugeMetricFamily(
            "advisor_process_info", "The process answering this scrape (1)", labels=["pid"]
        )
        process.add_metric([str(os.getpid())], 1)
        yield from (decided, margin, deviation, jobs, batches, writes, process)


def _num(value) -> float:
    return float("nan") if value is None else float(value)


class Metrics:
    """An application's registry: the fleet collector and the latency histogram."""

    def __init__(self, db: Database) -> None:
        self.registry = CollectorRegistry()
        self.registry.register(_FleetCollector(db))
        self.latency_s = Histogram(
            "advisor_decision_latency_seconds",
            "Time to decide a request, the transaction included [s]",
            labelnames=["kind"],
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )

    def render(self) -> bytes:
        """The registry in Prometheus's text format."""
        return generate_latest(self.registry)
