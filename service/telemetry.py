"""Prometheus metrics, one registry per app (tests build many apps in one process)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

#: Batch-size buckets: a 12-image panorama is the common unit, 64 the default batch limit.
BATCH_BUCKETS = (1, 2, 4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 256, 512, 1024)
LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class Metrics:
    """The server's metrics; ``registry`` is what /metrics exposes."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        latency, batch = self._histogram(LATENCY_BUCKETS), self._histogram(BATCH_BUCKETS)
        self.requests = Counter(
            "vlv_http_requests",
            "HTTP requests by route template, method and status.",
            ["route", "method", "status"],
            registry=self.registry,
        )
        self.request_latency = latency(
            "vlv_http_request_duration_seconds",
            "Server time per HTTP request, by route template.",
            ["route"],
        )
        self.batch_size = batch("vlv_batch_size", "Images per model forward pass.")
        self.batch_requests = batch(
            "vlv_batch_requests", "Requests merged into one model forward pass."
        )
        self.forward_seconds = latency(
            "vlv_forward_duration_seconds", "Model forward time per batch."
        )
        self.queue_depth = Gauge(
            "vlv_batch_queue_depth", "Images waiting for a forward pass.", registry=self.registry
        )
        self.images = Counter(
            "vlv_images_scored", "Images scored by the value model.", registry=self.registry
        )
        self.planning_seconds = latency(
            "vlv_planning_duration_seconds",
            "Planner time per /v1/plan request (decode excluded).",
        )
        self.next_goal_phase = latency(
            "vlv_next_goal_phase_seconds",
            "Server time of /next_goal by phase: decode, model, policy.",
            ["phase"],
        )
        self.model_ready = Gauge(
            "vlv_model_ready", "1 once the model is loaded.", registry=self.registry
        )
        self.sessions_open = Gauge(
            "vlv_sessions_open",
            "Live sessions in the session store (all replicas' with Redis), read at each scrape.",
            registry=self.registry,
        )

    def _histogram(self, buckets: tuple[float, ...]) -> Callable[..., Histogram]:
        """A maker of histograms with these buckets in this registry: (name, help[, labels])."""

        def make(name: str, documentation: str, labels: Sequence[str] = ()) -> Histogram:
            return Histogram(name, documentation, labels, buckets=buckets, registry=self.registry)

        return make
