"""Value throughput: HTTP (batched, unbatched) against the raw forward pass, in one command.

For each input size and runtime: images/s of the bare ``runtime.predict`` in this process at
batch 12 and 48, then of a real server on loopback under --clients concurrent clients each
sending 12-image panoramas, with the dynamic batcher on and off. Runtime ``auto`` is the server's
default: the raw figures are those of the runtime it chooses. ``HTTP / fastest raw`` divides the
server's images/s by the fastest raw runtime's at that size.

    python benchmarks/bench_value.py [--sizes 96 128 224] [--runtimes torch onnx auto]
        [--clients 16] [--model untrained|default] [--batching on off] [--seconds 8]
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
from service.inference.runtimes.choice import choose_runtime
from service.inference.runtimes.cpu import cpu_info
from service.inference.runtimes.names import RUNTIME_CHOICES
from service.model import load_checkpoint, untrained_model
from service.model.checkpoint import DEFAULT_CHECKPOINT
from sim_runner.launcher import spawn_server

PANORAMA = 12
#: Cores the client threads kept busy during each HTTP run (CPU seconds of this process / wall).
CLIENT_CORES: list[float] = []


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


def raw_forward(runtime_name: str, side: int, batch: int, seconds: float, model_kind: str) -> float:
    """Images/s of runtime.predict alone on a preprocessed batch (auto: what it chooses)."""
    if model_kind == "default":
        model, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    else:
        model, meta = untrained_model(input_size=(side, side))
    runtime = choose_runtime(runtime_name, model, meta).runtime
    x = np.random.default_rng(0).standard_normal((batch, 3, side, side)).astype(np.float32)
    runtime.predict(x)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        runtime.predict(x)
        n += batch
    return n / (time.perf_counter() - t0)


def http_throughput(
    url: str, payloads: list[list[str]], seconds: float, clients: int
) -> tuple[float, float, float]:
    """(images/s, p50 and p95 request seconds) with `clients` threads posting panoramas."""
    latencies: list[float] = []
    counts = [0] * clients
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
                i += clients

    # Warm up the connection pool and the server's first requests.
    with Client(url, timeout=120) as c:
        c.value(payloads[0])
    t0, cpu0 = time.perf_counter(), time.process_time()
    threads = [threading.Thread(target=worker, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    CLIENT_CORES.append((time.process_time() - cpu0) / wall)
    return sum(counts) / wall, float(np.median(latencies)), float(np.percentile(latencies, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 224])
    parser.add_argument("--runtimes", nargs="+", choices=RUNTIME_CHOICES, default=["torch", "onnx"])
    parser.add_argument("--clients", type=int, default=4, help="concurrent client threads")
    parser.add_argument(
        "--model",
        choices=["untrained", "default"],
        default="untrained",
        help="the untrained network at each size, or the shipped model (its own size only)",
    )
    parser.add_argument("--batching", nargs="+", choices=["on", "off"], default=["on", "off"])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--max-batch", type=int, default=48, help="server's VLV_MAX_BATCH_SIZE")
    parser.add_argument("--max-wait-ms", type=float, default=5.0, help="server's VLV_MAX_WAIT_MS")
    parser.add_argument(
        "--threads", type=int, help="server's VLV_TORCH_THREADS (default: the runtime's own)"
    )
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/value.json"))
    args = parser.parse_args()
    if args.model == "default":
        args.sizes = [load_checkpoint(DEFAULT_CHECKPOINT)[1].input_size[0]]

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
                "raw_b12": raw_forward(runtime, side, PANORAMA, args.seconds, args.model),
                "raw_b48": raw_forward(runtime, side, PANORAMA * 4, args.seconds, args.model),
            }
            for batching in args.batching:
                env = {
                    "VLV_RUNTIME": runtime,
                    "VLV_BATCHING": str(batching == "on").lower(),
                    "VLV_MAX_BATCH_SIZE": str(args.max_batch),
                    "VLV_MAX_WAIT_MS": str(args.max_wait_ms),
                    "VLV_MAX_QUEUED_IMAGES": str(max(256, 2 * PANORAMA * args.clients)),
                    "VLV_LOG_LEVEL": "warning",
                }
                if args.threads:
                    env["VLV_TORCH_THREADS"] = str(args.threads)
                if args.model == "untrained":
                    env.update(VLV_UNTRAINED="1", VLV_UNTRAINED_INPUT_SIZE=str(side))
                with spawn_server(Path(tmp), env, ready_timeout_s=120) as server:
                    with Client(server.url) as c:
                        info = c.model()
                        row["served_runtime"] = info.runtime
                        if info.runtime_selection:  # auto: what it measured and why it chose
                            row[f"selection_batching_{batching}"] = info.runtime_selection
                    ips, p50, p95 = http_throughput(
                        server.url, payloads, args.seconds, args.clients
                    )
                key = "http_batched" if batching == "on" else "http_unbatched"
                row[key] = ips
                row[key + "_p50_ms"] = p50 * 1000
                row[key + "_p95_ms"] = p95 * 1000
                row[key + "_client_cores"] = CLIENT_CORES[-1]
            rows.append(row)

    for side in args.sizes:
        at_size = [r for r in rows if r["input"] == side]
        fastest = max(max(r["raw_b12"], r["raw_b48"]) for r in at_size)
        for r in at_size:
            r["fastest_raw"] = fastest
            served = r.get("http_batched", r.get("http_unbatched"))
            r["http_vs_fastest_raw"] = served / fastest
            if "http_batched" in r and "http_unbatched" in r:
                r["batched_vs_unbatched"] = r["http_batched"] / r["http_unbatched"]

    cpu = cpu_info().summary()
    print(f"CPU: {cpu['name']} ({', '.join(cpu['flags'])}); {args.clients} clients")
    print(
        "| input | runtime (served) | raw b12 | raw b48 | HTTP batched | p50 / p95 ms | "
        "HTTP unbatched | HTTP / fastest raw | client cores |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        bat = r.get("http_batched")
        unb = r.get("http_unbatched")
        lat = f"{r['http_batched_p50_ms']:.0f} / {r['http_batched_p95_ms']:.0f}" if bat else "-"
        print(
            f"| {r['input']} | {r['runtime']} ({r['served_runtime']}) | {r['raw_b12']:.1f} | "
            f"{r['raw_b48']:.1f} | {bat or 0:.1f} | {lat} | {unb or 0:.1f} | "
            f"**{r['http_vs_fastest_raw']:.2f}** | "
            f"{r.get('http_batched_client_cores', r.get('http_unbatched_client_cores', 0)):.2f} |"
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "machine": platform.platform(),
        "cpu": cpu,
        "cpus": torch.get_num_threads(),
        "torch": torch.__version__,
        "clients": args.clients,
        "model": args.model,
        "panorama": PANORAMA,
        "seconds": args.seconds,
        "max_batch": args.max_batch,
        "max_wait_ms": args.max_wait_ms,
        "server_threads": args.threads,
    }
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
