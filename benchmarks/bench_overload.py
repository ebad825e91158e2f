"""Overload: what a server delivers to more clients than it can serve, and what it wastes.

Loopback only, bounded in count and time. One spawned server (the shipped model, its default
queue bound) and two phases of ``--clients`` threads posting 12-image ``/v1/value`` requests:

1. closed loop: each client sends its next request when the last one is answered;
2. impatient: each client gives up after ``--client-timeout`` seconds and retries at once
   (as a robot loop with a deadline would), with ``X-Request-Timeout`` set to the same deadline.

In both, a 503 is retried after its Retry-After with up to 50% jitter, as the client library
does.

Per phase: goodput (answers delivered within the client's deadline, and within the phase, per
second of the phase: answers to requests still queued when it ends do not count), p50/p99 of
the delivered latencies, 503 count, peak queue depth (the server's ``vlv_batch_queue_depth``,
sampled every 0.1 s), peak server RSS over its idle RSS, the seconds the server keeps scoring
images after the clients stop (``vlv_images_scored`` still rising), and the model's images/s
over the phase with the share of them delivered in time.

    python benchmarks/bench_overload.py --seconds 20 --out benchmarks/results/overload.json
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from client import encode_image, retry_wait
from sim_runner.launcher import spawn_server


def panorama() -> list[str]:
    """The 12 encoded 96x96 images every request carries (made per phase, not at import)."""
    return [encode_image(np.full((96, 96, 3), 10 * i, np.uint8)) for i in range(12)]


def metric(url: str, name: str) -> float:
    text = httpx.get(f"{url}/metrics", timeout=5).text
    for line in text.splitlines():
        if line.startswith(name + " ") or line.startswith(name + "_total "):
            return float(line.split()[-1])
    return 0.0


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def phase(url: str, clients: int, seconds: float, deadline_s: float | None, pid: int) -> dict:
    images = panorama()
    delivered: list[float] = []
    after_window = [0]  # answers that came after the phase ended: not in its goodput
    refused = [0]
    timed_out = [0]
    lock = threading.Lock()
    stop_at = time.monotonic() + seconds
    headers = {"X-Request-Timeout": f"{deadline_s:g}"} if deadline_s else {}

    def client() -> None:
        with httpx.Client(base_url=url, timeout=deadline_s or 120) as c:
            while time.monotonic() < stop_at:
                t0 = time.perf_counter()
                try:
                    r = c.post("/v1/value", json={"images": images}, headers=headers)
                except httpx.TimeoutException:
                    with lock:
                        timed_out[0] += 1
                    continue
                took = time.perf_counter() - t0
                in_window = time.monotonic() <= stop_at
                with lock:
                    in_time = r.status_code == 200 and (deadline_s is None or took <= deadline_s)
                    if in_time and in_window:
                        delivered.append(took)
                    elif in_time:
                        after_window[0] += 1
                    elif r.status_code == 503:
                        refused[0] += 1
                if r.status_code == 503:  # as the client library does: its wait, jittered
                    wait = retry_wait(r, 0, 1) or 1.0
                    time.sleep(min(wait, max(stop_at - time.monotonic(), 0.0)))

    peak_queue, peak_rss = 0.0, 0.0
    scored_before = metric(url, "vlv_images_scored")
    threads = [threading.Thread(target=client, daemon=True) for _ in range(clients)]
    for t in threads:
        t.start()
    while time.monotonic() < stop_at:
        peak_queue = max(peak_queue, metric(url, "vlv_batch_queue_depth"))
        peak_rss = max(peak_rss, rss_mb(pid))
        time.sleep(0.1)
    scored = metric(url, "vlv_images_scored") - scored_before
    for t in threads:
        t.join(timeout=(deadline_s or 120) + 5)
    # After the clients stop: how long the server goes on scoring.
    t_stop, last = time.monotonic(), metric(url, "vlv_images_scored")
    busy_until = t_stop
    while time.monotonic() - t_stop < 120:
        time.sleep(0.25)
        now = metric(url, "vlv_images_scored")
        if now > last:
            busy_until, last = time.monotonic(), now
        elif time.monotonic() - busy_until > 2.0:
            break
    lat = np.array(delivered) if delivered else np.zeros(1)
    return {
        "clients": clients,
        "seconds": seconds,
        "client_deadline_s": deadline_s,
        "delivered": len(delivered),
        "delivered_after_the_phase": after_window[0],
        "goodput_rps": len(delivered) / seconds,
        "p50_s": float(np.percentile(lat, 50)),
        "p99_s": float(np.percentile(lat, 99)),
        "refused_503": refused[0],
        "client_timeouts": timed_out[0],
        "peak_queue_images": peak_queue,
        "peak_rss_mb": peak_rss,
        "work_after_stop_s": busy_until - t_stop,
        # The model's own rate over the phase, and the share of its work the clients received.
        "model_images_per_s": scored / seconds,
        "delivered_share_of_model_work": 12 * len(delivered) / max(scored, 1.0),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clients", type=int, default=32)
    p.add_argument("--seconds", type=float, default=20.0, help="per phase (at most 120)")
    p.add_argument("--client-timeout", type=float, default=1.5)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    seconds = min(args.seconds, 120.0)
    with spawn_server(Path(tempfile.mkdtemp()), {"VLV_LOG_LEVEL": "warning"}) as server:
        url, pid = server.url, server.process.pid
        time.sleep(1.0)
        idle = rss_mb(pid)
        closed = phase(url, args.clients, seconds, None, pid)
        impatient = phase(url, args.clients, seconds, args.client_timeout, pid)
        bound = metric(url, "vlv_batch_queue_depth")  # idle again: 0
    out = {
        "cpu": platform.processor() or platform.machine(),
        "idle_rss_mb": idle,
        "closed_loop": closed,
        "impatient": impatient,
        "goodput_ratio": impatient["goodput_rps"] / max(closed["goodput_rps"], 1e-9),
        "queue_after": bound,
    }
    print(json.dumps(out, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
