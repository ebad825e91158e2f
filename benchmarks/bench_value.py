"""Value throughput: HTTP (batched, unbatched) against the raw forward pass, in one command.

For each input size and runtime: images/s of the bare ``runtime.predict`` in this process at
batch 12 and 48, then of a real server on loopback under 4 concurrent clients each sending
12-image panoramas, with the dynamic batcher on and off.

    python benchmarks/bench_value.py [--sizes 128 224] [--runtimes torch onnx] [--seconds 8]
        [--max-batch 48] [--json benchmarks/results/value.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from client import Client, encode_image
from service.launcher import spawn_server
from service.model import make_runtime, untrained_model

PANORAMA = 12
CLIENTS = 4


def scene_images(n: int, side: int, seed: int = 0) -> list[np.ndarray]:
    """Smooth, room-like pictures (they compress like renderings, unlike noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:side, 0:side] / side
    images = []
    for _ in range(n):
        base = rng.integers(40, 220, 3)
        img = base[None, None, :] * (0.6 + 0.4 * yy[..., None]) + 30 * xx[..., None]
        for _ in range(4):
            x0, y0 = rng.integers(0, side - side // 4, 2)
            w, h = rng.integers(side // 8, side // 3, 2)
            img[y0 : y0 + h, x0 : x0 + w] = rng.integers(0, 255, 3)
        images.append(np.clip(img, 0, 255).astype(np.uint8))
    return images


def raw_forward(runtime_name: str, side: int, batch: int, seconds: float) -> float:
    """Images/s of runtime.predict alone on a preprocessed batch."""
    model, meta = untrained_model(input_size=(side, side))
    runtime = make_runtime(runtime_name, model, meta)
    x = np.random.default_rng(0).standard_normal((batch, 3, side, side)).astype(np.float32)
    runtime.predict(x)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        runtime.predict(x)
        n += batch
    return n / (time.perf_counter() - t0)


def http_throughput(url: str, payloads: list[list[str]], seconds: float) -> tuple[float, float]:
    """(images/s, p50 request seconds) with CLIENTS threads posting panoramas for ``seconds``."""
    latencies: list[float] = []
    counts = [0] * CLIENTS
    stop_at = time.perf_counter() + seconds
    lock = threading.Lock()

    def worker(k: int) -> None:
        with Client(url, timeout=120) as c:
            i = k
            while time.perf_counter() < stop_at:
                t0 = time.perf_counter()
                result = c.value(payloads[i % len(payloads)])
                dt = time.perf_counter() - t0
                assert result.values.shape == (PANORAMA, 5)
                with lock:
                    latencies.append(dt)
                counts[k] += PANORAMA
                i += CLIENTS

    # Warm up the connection pool and the server's first requests.
    with Client(url, timeout=120) as c:
        c.value(payloads[0])
    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(k,)) for k in range(CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return sum(counts) / (time.perf_counter() - t0), float(np.median(latencies))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 224])
    parser.add_argument("--runtimes", nargs="+", default=["torch", "onnx"])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument(
        "--max-batch", type=int, default=PANORAMA * CLIENTS, help="server's VLV_MAX_BATCH_SIZE"
    )
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/value.json"))
    args = parser.parse_args()

    rows = []
    configs = [(s, r) for s in args.sizes for r in args.runtimes]
    with tempfile.TemporaryDirectory() as tmp:
        for side, runtime in tqdm(configs, desc="value benchmark"):
            images = scene_images(PANORAMA * 8, side)
            payloads = [
                [encode_image(im) for im in images[i : i + PANORAMA]]
                for i in range(0, len(images), PANORAMA)
            ]
            row = {
                "input": side,
                "runtime": runtime,
                "raw_b12": raw_forward(runtime, side, PANORAMA, args.seconds),
                "raw_b48": raw_forward(runtime, side, PANORAMA * CLIENTS, args.seconds),
            }
            for batching in (True, False):
                env = {
                    "VLV_UNTRAINED_INPUT_SIZE": str(side),
                    "VLV_RUNTIME": runtime,
                    "VLV_BATCHING": str(batching).lower(),
                    "VLV_MAX_BATCH_SIZE": str(args.max_batch),
                    "VLV_LOG_LEVEL": "warning",
                }
                with spawn_server(Path(tmp), env) as server:
                    ips, p50 = http_throughput(server.url, payloads, args.seconds)
                key = "http_batched" if batching else "http_unbatched"
                row[key] = ips
                row[key + "_p50_ms"] = p50 * 1000
            row["http_vs_raw_b12"] = row["http_batched"] / row["raw_b12"]
            row["batched_vs_unbatched"] = row["http_batched"] / row["http_unbatched"]
            rows.append(row)

    header = (
        f"{'input':>5} {'runtime':>7} {'raw b12':>8} {'raw b48':>8} {'http bat':>8} "
        f"{'http unb':>8} {'p50 ms':>7} {'http/raw12':>10} {'bat/unb':>7}"
    )
    print(header)
    for r in rows:
        print(
            f"{r['input']:>5} {r['runtime']:>7} {r['raw_b12']:8.1f} {r['raw_b48']:8.1f} "
            f"{r['http_batched']:8.1f} {r['http_unbatched']:8.1f} {r['http_batched_p50_ms']:7.1f} "
            f"{r['http_vs_raw_b12']:10.2f} {r['batched_vs_unbatched']:7.2f}"
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "machine": platform.platform(),
        "cpus": torch.get_num_threads(),
        "torch": torch.__version__,
        "clients": CLIENTS,
        "panorama": PANORAMA,
        "seconds": args.seconds,
        "max_batch": args.max_batch,
    }
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
