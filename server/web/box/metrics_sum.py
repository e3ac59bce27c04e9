"""The box's /metrics: each worker's exposition scraped and the series summed by name and labels (counters,
gauges, histograms' buckets, sums and counts alike: open sessions, frames, bytes add up across processes), with
the front's own series about its workers. prometheus_client's multiprocess mode does not fit: each app keeps its
own registry (nothing global, tests run several in one process) and it cannot carry Info series, which the
server exports (the hardware); an info series is taken from the first worker that has it, a ``_created`` one is
the earliest."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from prometheus_client import CollectorRegistry, Counter, Gauge, generate_latest
from prometheus_client.core import Metric
from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.registry import Collector

WORKER_STATES = ("starting", "up", "failed", "exited", "stopping", "stopped")


def sum_expositions(texts: Iterable[str]) -> list[Metric]:
    """The metric families of ``texts`` (Prometheus text format) with equal series summed, in first-seen order."""
    families: dict[str, Metric] = {}
    values: dict[str, dict[tuple[str, tuple[tuple[str, str], ...]], float]] = {}
    for text in texts:
        for family in text_string_to_metric_families(text):
            if family.name not in families:
                families[family.name] = Metric(family.name, family.documentation, family.type, family.unit)
                values[family.name] = {}
            series = values[family.name]
            for s in family.samples:
                key = (s.name, tuple(sorted(s.labels.items())))
                if family.type == "info" or family.name.endswith("_info"):
                    series.setdefault(key, s.value)
                elif family.name.endswith("_created"):  # when a series began: the earliest worker's
                    series[key] = min(series.get(key, s.value), s.value)
                else:
                    series[key] = series.get(key, 0.0) + s.value
    for name, family in families.items():
        for (sample, labels), value in values[name].items():
            family.add_sample(sample, dict(labels), value)
    return list(families.values())


class _Summed(Collector):
    def __init__(self, families: Sequence[Metric]) -> None:
        self._families = families

    def collect(self) -> Iterable[Metric]:
        return self._families


def box_exposition(worker_texts: Iterable[str], states: Iterable[str], restarts: int) -> bytes:
    """The box's /metrics body: the workers' summed series, ``vvcast_box_workers{state}`` (how many workers are in
    each state) and ``vvcast_box_worker_restarts`` (workers started again since the front started)."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(_Summed(sum_expositions(worker_texts)))
    workers = Gauge("vvcast_box_workers", "The box's worker processes, by state", ["state"], registry=registry)
    counts = {s: 0 for s in WORKER_STATES}
    for s in states:
        counts[s] = counts.get(s, 0) + 1
    for s, n in counts.items():
        workers.labels(s).set(n)
    Counter("vvcast_box_worker_restarts", "Worker processes started again after they exited", registry=registry).inc(
        restarts
    )
    return generate_latest(registry)
