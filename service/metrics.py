"""Prometheus metrics, one registry per app (tests build many apps in one process)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

#: Batch-size buckets: a 12-image panorama is the common unit, 64 the default batch limit.
BATCH_BUCKETS = (1, 2, 4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 256, 512, 1024)
LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class Metrics:
    """The server's metrics; ``registry`` is what /metrics exposes."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "vlv_http_requests",
            "HTTP requests by route template, method and status.",
            ["route", "method", "status"],
            registry=r,
        )
        self.request_latency = Histogram(
            "vlv_http_request_duration_seconds",
            "Server time per HTTP request, by route template.",
            ["route"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.batch_size = Histogram(
            "vlv_batch_size",
            "Images per model forward pass.",
            buckets=BATCH_BUCKETS,
            registry=r,
        )
        self.batch_requests = Histogram(
            "vlv_batch_requests",
            "Requests merged into one model forward pass.",
            buckets=BATCH_BUCKETS,
            registry=r,
        )
        self.forward_seconds = Histogram(
            "vlv_forward_duration_seconds",
            "Model forward time per batch.",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.queue_depth = Gauge(
            "vlv_batch_queue_depth", "Images waiting for a forward pass.", registry=r
        )
        self.images = Counter("vlv_images_scored", "Images scored by the value model.", registry=r)
        self.planning_seconds = Histogram(
            "vlv_planning_duration_seconds",
            "Planner time per /v1/plan request (decode excluded).",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.next_goal_phase = Histogram(
            "vlv_next_goal_phase_seconds",
            "Server time of /next_goal by phase: decode, model, policy.",
            ["phase"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.model_ready = Gauge("vlv_model_ready", "1 once the model is loaded.", registry=r)
        self.sessions_open = Gauge(
            "vlv_sessions_open",
            "Live sessions in the session store (all replicas' with Redis), read at each scrape.",
            registry=r,
        )
