"""A real server's start: an address it cannot listen on ends it at once, in one line; and
until it is ready it logs what it is doing (loading the network, each runtime ``auto`` tries
and how it did), so a server that answers 503 at /readyz is never silent about why."""

from __future__ import annotations

import os
import re
import resource
import socket
import subprocess
import sys
import time
from pathlib import Path

from sim_runner.launcher import spawn_server

ROOT = Path(__file__).resolve().parents[2]


def test_a_taken_port_exits_at_once_with_one_line(tmp_path: Path) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        t0, cpu0 = time.monotonic(), _children_cpu_s()
        done = subprocess.run(
            [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(port)],
            cwd=ROOT,
            env={**os.environ, "VLV_RUNTIME": "auto", "VLV_LOG_LEVEL": "info"},
            capture_output=True,
            text=True,
            timeout=120,
        )
        took, cpu = time.monotonic() - t0, _children_cpu_s() - cpu0
    output = (done.stdout + done.stderr).strip().splitlines()
    assert done.returncode != 0
    assert output == [
        f"python -m service: cannot listen on 127.0.0.1:{port}: the port is in use (another "
        "server there? choose one with --port or VLV_PORT)"
    ], output
    # Before: the bind error, then runtime selection finishing (25-60 s on 2 cores) before the
    # exit (over 50 s of CPU). Now the address is tried before torch is imported or the model
    # loads: under 2 s of CPU here, however busy the machine is.
    assert cpu < 10.0 and took < 60, (cpu, took)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def test_start_up_logs_each_step_until_ready(tmp_path: Path) -> None:
    env = {
        "VLV_RUNTIME": "auto",
        "VLV_UNTRAINED": "1",
        "VLV_UNTRAINED_INPUT_SIZE": "32",
        "VLV_TORCH_THREADS": "1",
        "VLV_LOG_LEVEL": "info",
    }
    with spawn_server(tmp_path, env) as server:
        lines = server.log(tail=100_000).splitlines()

    def first(text: str) -> int:
        return first_match(lines, re.escape(text))

    loading = first("loading the model (untrained, runtime auto)")
    network = first("network untrained (input (32, 32)) loaded in")
    measuring = first("runtime auto: measuring torch")
    chose = first("runtime auto chose")
    ready = first("model ready in")
    assert loading < network < measuring < chose < ready
    # Every candidate is named with its result: not tried (and why), or its decisions against
    # fp32's and its speed, each before the choice.
    for name in ("torch", "onnx", "bf16", "int8"):
        if f"; {name} not tried: " in lines[measuring]:
            continue
        checked = first_match(
            lines, rf"runtime auto: {name}: (decides|does not decide) as fp32 in \d+ situations"
        )
        timed = first_match(lines, rf"runtime auto: {name}: \d+ images/s")
        assert measuring < checked < timed < chose, name


def first_match(lines: list[str], pattern: str) -> int:
    found = [i for i, line in enumerate(lines) if re.search(pattern, line)]
    assert found, f"no log line matching {pattern!r}:\n" + "\n".join(lines)
    return found[0]
