"""Load test: N simulated robots against one server, and against two replicas sharing a Redis.

    python benchmarks/bench_load.py [--robots 8] [--seconds 30] [--steps 4] [--rounds 1]
        [--modes one replicas] [--redis-url redis://127.0.0.1:6379/0] [--settle 5]
        [--server-env VLV_MAX_BATCH_SIZE=12 ...]
        [--out benchmarks/results/load]

Each robot is an asyncio task with its own httpx.AsyncClient. It loops, until the time is up:
create a session, then ``--steps`` next_goal calls (a pose, a 12-image 96x96 PNG panorama
rendered by the embedded simulator at that pose in the robot's own test house, and the house's
occupancy grid), then DELETE; a session under way when the time is up is finished and deleted.
Every body is encoded before the clock starts, so the load generator spends its CPU on HTTP.

Modes: ``one``: one server, in-memory sessions. ``replicas``: two servers with
``VLV_SESSION_STORE`` on one Redis (a private ``redis-server`` on a free loopback port unless
``--redis-url`` is given; a private key prefix either way), each robot sending its requests to
the two in turn, so every session is driven through both. Loopback only; every request has a
timeout and every mode a deadline.

Reported per mode: requests, requests/s, p50/p99 latency per route, errors by status (target:
none), each server's RSS (VmRSS of its process) when ready, after a warm-up session (the
baseline), at its peak under load, and after each round's sessions are deleted plus
``--settle`` seconds (target: flat against the baseline); server CPU seconds per request; and
for Redis its ``used_memory`` and key count before and after. With ``--rounds 2`` or more, the
load repeats and the RSS after each round tells a leak (grows every round) from memory the
allocator keeps after the first peak (flat after round 1). Writes load.json, load.csv and
load.png (latency CDF of next_goal per mode, and RSS over time) under ``--out``.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import os
import platform
import subprocess
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from tqdm import tqdm

from client import encode_grid, encode_image
from client.vocabulary import CATEGORIES
from sim_runner.embedded import EmbeddedEnv
from sim_runner.launcher import ServerProcess, free_port, spawn_server
from sim_runner.nav_env import AgentState, SimCamera

EXPECTED = {"create": 201, "next_goal": 200, "delete": 204}
JSON = {"content-type": "application/json"}
ROUTES = ("create", "next_goal", "delete")


# ---- what the robots send ----------------------------------------------------------------


@dataclass(frozen=True)
class Robot:
    """One simulated robot's prepared requests: the create body and one body per step."""

    index: int
    create: bytes
    steps: list[bytes]


def prepare_robots(robots: int, steps: int, image_size: int, seed: int) -> list[Robot]:
    """Robot k lives in test house k (of the embedded simulator) and scans at ``steps``
    random navigable points: 12 frames 30 degrees apart as PNG, the house's grid as PNG."""
    env = EmbeddedEnv(camera=SimCamera(width=image_size, height=image_size))
    scenes = env.scenes("test")
    rng = np.random.default_rng(seed)
    out = []
    for k in range(robots):
        env.load(scenes[k % len(scenes)])
        grid = encode_grid(env.top_down_map())
        bodies = []
        for j in range(steps):
            x, y = env.sample_navigable(rng)
            heading = float(rng.uniform(-math.pi, math.pi))
            observation = env.reset(AgentState(x, y, heading))
            images = []
            for _ in range(12):  # image i faces heading + i * 30 degrees
                images.append(encode_image(observation.rgb))
                observation = env.step("turn_left").observation
            body: dict[str, Any] = {
                "pose": {"x": x, "y": y, "heading_rad": heading},
                "panorama": {"images": images},
                "map": grid,
            }
            if j:
                body["feedback"] = "reached"
            bodies.append(json.dumps(body).encode())
        create = json.dumps({"category": CATEGORIES[k % len(CATEGORIES)], "seed": k}).encode()
        out.append(Robot(k, create, bodies))
    env.close()
    return out


# ---- measuring ---------------------------------------------------------------------------


@dataclass
class Sample:
    """One request: its route, the server that answered, when it ended, its latency, status."""

    route: str
    server: int
    t_s: float
    ms: float
    status: str


@dataclass
class Run:
    """Everything one mode's load produced."""

    samples: list[Sample] = field(default_factory=list)
    rss: list[tuple[float, list[float]]] = field(default_factory=list)  # (t, MiB per server)
    leaked_sessions: int = 0


def rss_mib(pid: int) -> float:
    """VmRSS of a process, MiB (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far, all its threads."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def request(
    http: httpx.AsyncClient,
    method: str,
    url: str,
    route: str,
    server: int,
    t0: float,
    run: Run,
    content: bytes | None = None,
) -> httpx.Response | None:
    """One timed request; a transport failure or timeout is a sample too (status = its kind)."""
    start = time.perf_counter()
    response: httpx.Response | None = None
    try:
        response = await http.request(method, url, content=content, headers=JSON)
        status = str(response.status_code)
    except httpx.TimeoutException:
        status = "timeout"
    except httpx.TransportError as exc:
        status = type(exc).__name__
    end = time.perf_counter()
    run.samples.append(Sample(route, server, end - t0, (end - start) * 1e3, status))
    return response


async def drive_robot(
    robot: Robot, urls: list[str], deadline: float, t0: float, timeout_s: float, run: Run
) -> None:
    """create -> steps x next_goal -> delete, until the deadline; requests go round ``urls``."""
    turn = robot.index  # robots start on different replicas
    async with httpx.AsyncClient(timeout=timeout_s) as http:

        def next_server() -> int:
            nonlocal turn
            turn += 1
            return turn % len(urls)

        while time.perf_counter() < deadline:
            s = next_server()
            r = await request(
                http, "POST", f"{urls[s]}/v1/sessions", "create", s, t0, run, robot.create
            )
            if r is None or r.status_code != EXPECTED["create"]:
                await asyncio.sleep(0.2)  # do not spin on a failing server
                continue
            sid = r.json()["session_id"]
            for j, body in enumerate(robot.steps):
                if j and time.perf_counter() >= deadline:
                    break
                s = next_server()
                url = f"{urls[s]}/v1/sessions/{sid}/next_goal"
                r = await request(http, "POST", url, "next_goal", s, t0, run, body)
                if r is None or r.status_code != 200 or r.json()["action"] != "goal":
                    break  # stopped, exhausted or failed: this session is over
            s = next_server()
            r = await request(http, "DELETE", f"{urls[s]}/v1/sessions/{sid}", "delete", s, t0, run)
            if r is None or r.status_code != EXPECTED["delete"]:
                run.leaked_sessions += 1


async def load_round(
    robots: list[Robot],
    servers: list[ServerProcess],
    seconds: float,
    timeout_s: float,
    run: Run,
    t0: float,
    label: str,
) -> None:
    """All robots for ``seconds`` (then the sessions under way finish), sampling RSS."""
    urls = [s.url for s in servers]
    start = time.perf_counter()
    deadline = start + seconds
    tasks = [
        asyncio.create_task(drive_robot(r, urls, deadline, t0, timeout_s, run)) for r in robots
    ]
    done = asyncio.gather(*tasks)
    # Bound: the time, then one session's worth of requests at their timeout.
    hard_limit = seconds + timeout_s * (len(robots[0].steps) + 2)
    with tqdm(total=round(seconds), desc=label, unit="s", leave=False) as bar:
        while not done.done():
            run.rss.append((time.perf_counter() - t0, [rss_mib(s.process.pid) for s in servers]))
            elapsed = time.perf_counter() - start
            bar.n = min(round(elapsed), bar.total)
            errors = sum(1 for x in run.samples if x.status != str(EXPECTED[x.route]))
            bar.set_postfix(requests=len(run.samples), errors=errors, refresh=False)
            bar.refresh()
            if elapsed > hard_limit:
                for task in tasks:
                    task.cancel()
                break
            await asyncio.sleep(0.5)
        await asyncio.gather(*tasks, return_exceptions=True)


def warm_up(robot: Robot, server: ServerProcess, timeout_s: float) -> None:
    """One session of one step on a server: the first forward pass allocates for good."""
    with httpx.Client(base_url=server.url, timeout=timeout_s, headers=JSON) as http:
        r = http.post("/v1/sessions", content=robot.create)
        r.raise_for_status()
        sid = r.json()["session_id"]
        http.post(f"/v1/sessions/{sid}/next_goal", content=robot.steps[0]).raise_for_status()
        http.delete(f"/v1/sessions/{sid}").raise_for_status()


# ---- servers and Redis -------------------------------------------------------------------


@contextmanager
def private_redis(tmp: Path) -> Iterator[str]:
    """A throw-away redis-server on a free loopback port, no persistence; yields its URL."""
    import redis

    port = free_port()
    process = subprocess.Popen(
        [
            *("redis-server", "--bind", "127.0.0.1", "--port", str(port)),
            *("--save", "", "--appendonly", "no", "--dir", str(tmp)),
        ],
        stdout=(tmp / "redis.log").open("wb"),
        stderr=subprocess.STDOUT,
    )
    url = f"redis://127.0.0.1:{port}/0"
    try:
        deadline = time.monotonic() + 10
        while True:
            try:
                redis.Redis.from_url(url, socket_timeout=1).ping()
                break
            except redis.ConnectionError:
                if time.monotonic() > deadline or process.poll() is not None:
                    raise RuntimeError("redis-server did not start") from None
                time.sleep(0.1)
        yield url
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


def redis_stats(url: str, prefix: str) -> dict[str, int]:
    """used_memory (bytes) of the Redis and the number of keys under the run's prefix."""
    import redis

    r = redis.Redis.from_url(url, socket_timeout=5)
    keys = sum(1 for _ in r.scan_iter(match=f"{prefix}*", count=1000))
    return {"used_memory": int(r.info("memory")["used_memory"]), "keys": keys}


def redis_store_available() -> str | None:
    """None when the Redis session store imports, else why not."""
    try:
        from service.sessions.redis_store import RedisSessionStore  # noqa: F401
    except ImportError as exc:
        return str(exc)
    return None


# ---- one mode ----------------------------------------------------------------------------


def percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def summarize(run: Run, duration_s: float) -> dict[str, Any]:
    """Requests, rates, latency percentiles per route, errors by status."""
    routes = {}
    for route in ROUTES:
        ok = [x.ms for x in run.samples if x.route == route and x.status == str(EXPECTED[route])]
        routes[route] = {
            "ok": len(ok),
            "p50_ms": percentile(ok, 50),
            "p99_ms": percentile(ok, 99),
            "max_ms": max(ok) if ok else None,
        }
    errors = Counter(
        f"{x.route}:{x.status}" for x in run.samples if x.status != str(EXPECTED[x.route])
    )
    return {
        "requests": len(run.samples),
        "duration_s": duration_s,
        "requests_per_s": len(run.samples) / duration_s,
        "next_goal_per_s": routes["next_goal"]["ok"] / duration_s,
        "sessions_completed": routes["delete"]["ok"],
        "routes": routes,
        "errors": dict(errors),
        "error_count": sum(errors.values()),
        "leaked_sessions": run.leaked_sessions,
    }


def run_mode(mode: str, robots: list[Robot], args: argparse.Namespace, tmp: Path) -> dict:
    """Start the mode's servers (and Redis), warm up, load ``--rounds`` times, measure."""
    env = {"VLV_LOG_LEVEL": "warning", "VLV_MAX_SESSIONS_PER_KEY": str(4 * len(robots))}
    if args.runtime:
        env["VLV_RUNTIME"] = args.runtime
    if args.threads:
        env["VLV_TORCH_THREADS"] = str(args.threads)
    for item in args.server_env:
        key, _, value = item.partition("=")
        env[key] = value
    tmp.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"mode": mode, "load_before": os.getloadavg()[0]}
    with ExitStack() as stack:
        redis_url = None
        prefix = f"vlvload{os.getpid()}:"
        if mode == "replicas":
            redis_url = args.redis_url or stack.enter_context(private_redis(tmp))
            env |= {"VLV_SESSION_STORE": redis_url, "VLV_SESSION_KEY_PREFIX": prefix}
        count = 2 if mode == "replicas" else 1
        servers = [
            stack.enter_context(spawn_server(tmp / f"{mode}-{i}", env, ready_timeout_s=180))
            for i in range(count)
        ]
        pids = [s.process.pid for s in servers]
        result["rss_ready_mib"] = [rss_mib(p) for p in pids]
        for s in servers:
            warm_up(robots[0], s, args.timeout)
        time.sleep(args.settle)
        result["rss_baseline_mib"] = [rss_mib(p) for p in pids]
        if redis_url:
            result["redis_before"] = redis_stats(redis_url, prefix)
        cpu0 = [cpu_s(p) for p in pids]
        run, t0, loaded_s = Run(), time.perf_counter(), 0.0
        after_rounds = []
        for k in range(args.rounds):
            start = time.perf_counter()
            asyncio.run(
                load_round(robots, servers, args.seconds, args.timeout, run, t0, f"{mode} {k + 1}")
            )
            loaded_s += time.perf_counter() - start
            time.sleep(args.settle)
            after_rounds.append([rss_mib(p) for p in pids])
            run.rss.append((time.perf_counter() - t0, after_rounds[-1]))
        cpu = sum(cpu_s(p) for p in pids) - sum(cpu0)
        result |= summarize(run, loaded_s)
        result["server_cpu_s"] = cpu
        result["server_cpu_ms_per_request"] = 1e3 * cpu / max(1, len(run.samples))
        result["rss_peak_mib"] = [max(r[1][i] for r in run.rss) for i in range(count)]
        result["rss_after_rounds_mib"] = after_rounds
        result["rss_after_minus_baseline_mib"] = [
            after_rounds[-1][i] - result["rss_baseline_mib"][i] for i in range(count)
        ]
        if redis_url:
            result["redis_after"] = redis_stats(redis_url, prefix)
        alive = all(s.process.poll() is None for s in servers)
        result["servers_alive_after"] = alive
    result["load_after"] = os.getloadavg()[0]
    result["samples"] = [x.__dict__ for x in run.samples]
    result["rss_timeline"] = run.rss
    return result


# ---- output ------------------------------------------------------------------------------


def fmt(v: float | None, spec: str = ".0f") -> str:
    return "-" if v is None else format(v, spec)


def print_table(results: list[dict]) -> None:
    print(
        f"{'mode':>9} {'req':>5} {'req/s':>6} {'ng/s':>5} {'ng p50':>7} {'ng p99':>7} "
        f"{'cr p50':>6} {'del p50':>7} {'errors':>6} {'cpu ms/req':>10}  "
        "RSS MiB ready/base/peak/after"
    )
    for r in results:
        cr, ng, de = (r["routes"][k] for k in ROUTES)
        rss = "; ".join(
            f"{a:.0f}/{b:.0f}/{c:.0f}/{d:.0f}"
            for a, b, c, d in zip(
                r["rss_ready_mib"],
                r["rss_baseline_mib"],
                r["rss_peak_mib"],
                r["rss_after_rounds_mib"][-1],
                strict=True,
            )
        )
        print(
            f"{r['mode']:>9} {r['requests']:>5} {r['requests_per_s']:>6.2f} "
            f"{r['next_goal_per_s']:>5.2f} {fmt(ng['p50_ms']):>7} {fmt(ng['p99_ms']):>7} "
            f"{fmt(cr['p50_ms'], '.1f'):>6} {fmt(de['p50_ms'], '.1f'):>7} "
            f"{r['error_count']:>6} {r['server_cpu_ms_per_request']:>10.0f}  {rss}"
        )
        if r["errors"]:
            print(f"{'':>9} errors: {r['errors']}")
        if "redis_after" in r:
            b, a = r["redis_before"], r["redis_after"]
            print(
                f"{'':>9} redis used_memory {b['used_memory'] / 2**20:.2f} -> "
                f"{a['used_memory'] / 2**20:.2f} MiB, keys {b['keys']} -> {a['keys']}"
            )


def write_csv(path: Path, results: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["mode", "route", "ok", "p50_ms", "p99_ms", "max_ms", "per_s", "errors"])
        for r in results:
            for route in ROUTES:
                x = r["routes"][route]
                errors = sum(v for k, v in r["errors"].items() if k.startswith(f"{route}:"))
                w.writerow(
                    [
                        r["mode"],
                        route,
                        x["ok"],
                        x["p50_ms"],
                        x["p99_ms"],
                        x["max_ms"],
                        x["ok"] / r["duration_s"],
                        errors,
                    ]
                )


def plot(path: Path, results: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for r in results:
        ms = np.sort([s["ms"] for s in r["samples"] if s["route"] == "next_goal"])
        if len(ms):
            ax1.plot(ms, np.arange(1, len(ms) + 1) / len(ms), label=r["mode"])
        t = [p[0] for p in r["rss_timeline"]]
        for i in range(len(r["rss_baseline_mib"])):
            ax2.plot(t, [p[1][i] for p in r["rss_timeline"]], label=f"{r['mode']} server {i}")
            ax2.axhline(r["rss_baseline_mib"][i], ls=":", lw=0.8, color="grey")
    ax1.set(xlabel="next_goal latency, ms", ylabel="fraction of requests", title="latency CDF")
    ax1.grid(alpha=0.3)
    ax1.legend()
    ax2.set(xlabel="s since load start", ylabel="RSS, MiB", title="server RSS (dotted: baseline)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=30.0, help="load time per round")
    parser.add_argument("--rounds", type=int, default=1, help="load rounds per mode")
    parser.add_argument("--steps", type=int, default=4, help="next_goal calls per session")
    parser.add_argument("--modes", nargs="+", choices=["one", "replicas"], default=["one"])
    parser.add_argument("--redis-url", help="use this Redis instead of a private redis-server")
    parser.add_argument("--settle", type=float, default=5.0, help="seconds before RSS after")
    parser.add_argument("--timeout", type=float, default=60.0, help="per request, seconds")
    parser.add_argument("--image-size", type=int, default=96, help="panorama image side, px")
    parser.add_argument("--runtime", choices=["torch", "onnx"], help="VLV_RUNTIME of servers")
    parser.add_argument("--threads", type=int, help="VLV_TORCH_THREADS of each server")
    parser.add_argument(
        "--server-env", action="append", default=[], metavar="VLV_X=V", help="extra server setting"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/load"))
    args = parser.parse_args()
    if not (1 <= args.robots <= 64 and 1 <= args.seconds <= 600 and 1 <= args.rounds <= 5):
        parser.error("bounded on purpose: 1-64 robots, 1-600 s, 1-5 rounds")
    if "replicas" in args.modes and (why := redis_store_available()):
        parser.error(f"mode replicas needs service.sessions.redis_store: {why}")
    robots = prepare_robots(args.robots, args.steps, args.image_size, args.seed)
    body_kib = np.mean([len(b) for r in robots for b in r.steps]) / 1024
    print(f"{args.robots} robots x {args.steps} next_goal per session, body {body_kib:.0f} KiB")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for mode in args.modes:
            results.append(run_mode(mode, robots, args, Path(tmp) / mode))
    print_table(results)
    summary: dict[str, Any] = {
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "next_goal_body_kib": body_kib,
        "modes": [{k: v for k, v in r.items() if k != "samples"} for r in results],
    }
    by_mode = {r["mode"]: r for r in results}
    if {"one", "replicas"} <= by_mode.keys():
        ratio = by_mode["replicas"]["requests_per_s"] / by_mode["one"]["requests_per_s"]
        summary["replicas_over_one_requests_per_s"] = ratio
        print(f"replicas / one, requests/s: {ratio:.2f}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "load.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_csv(args.out / "load.csv", results)
    plot(args.out / "load.png", results)
    print(f"wrote {args.out}/load.json, load.csv, load.png")


if __name__ == "__main__":
    main()
