"""Prometheus metrics: HTTP traffic, and demo and job counts read from the database at scrape time."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily
from sqlalchemy import func, select

from server.db import get_sessionmaker
from server.models import Demo, Job

registry = CollectorRegistry()

http_requests = Counter("demoat_http_requests", "HTTP requests", ["method", "route", "status"], registry=registry)
http_latency = Histogram(
    "demoat_http_request_seconds",
    "HTTP request latency",
    ["method", "route"],
    registry=registry,
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
)


class DatabaseCollector:
    """Counts by status, so dashboards see backlogs without another exporter."""

    def collect(self):
        demos = GaugeMetricFamily("demoat_demos", "Demos by status", labels=["status"])
        jobs = GaugeMetricFamily("demoat_jobs", "Jobs by kind and status", labels=["kind", "status"])
        try:
            with get_sessionmaker()() as db:
                for st, n in db.execute(select(Demo.status, func.count()).group_by(Demo.status)):
                    demos.add_metric([st.value], n)
                for kind, st, n in db.execute(
                    select(Job.kind, Job.status, func.count()).group_by(Job.kind, Job.status)
                ):
                    jobs.add_metric([kind.value, st.value], n)
        except Exception:  # a scrape must not fail because the database is away; health says so
            pass
        yield demos
        yield jobs


registry.register(DatabaseCollector())
