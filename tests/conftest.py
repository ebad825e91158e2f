"""Test-wide configuration: tests under tests/e2e are marked ``e2e`` automatically.

Servers in tests (in-process apps and spawned ones, which inherit the environment) run the
fp32 torch runtime unless a test asks otherwise: the default, ``auto``, measures every runtime
at start-up (about 10 s on 2 cores), which tests of ``auto`` itself pay
(tests/service/test_runtime_auto.py and an end-to-end server test).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

E2E_DIR = Path(__file__).parent / "e2e"
os.environ.setdefault("VLV_RUNTIME", "torch")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if E2E_DIR in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.e2e)


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The URL of a real, empty-enough Redis on loopback for the whole test session.

    ``VLV_TEST_REDIS_URL`` (what ``.ci/run`` sets) names a running server: it must answer, or the
    tests fail. Without it, a private ``redis-server`` is started on a free port when the binary
    is installed (``apt-get install redis-server``); otherwise the Redis tests skip, saying so.
    Tests isolate themselves by key prefix, so a shared server is fine.
    """
    url = os.environ.get("VLV_TEST_REDIS_URL")
    if url:
        _wait_for_redis(url, timeout_s=10.0)
        yield url
        return
    binary = shutil.which("redis-server")
    if binary is None:
        pytest.skip("no Redis: set VLV_TEST_REDIS_URL or install redis-server (Debian package)")
    directory = tmp_path_factory.mktemp("redis")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    process = subprocess.Popen(
        [binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "", "--appendonly", "no"],
        cwd=directory,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"redis://127.0.0.1:{port}/0"
    try:
        _wait_for_redis(url, timeout_s=10.0)
        yield url
    finally:
        process.terminate()
        process.wait(timeout=10)


def _wait_for_redis(url: str, timeout_s: float) -> None:
    import redis

    client = redis.Redis.from_url(url, socket_timeout=1.0)
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            try:
                client.ping()
                return
            except redis.ConnectionError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
    finally:
        client.close()
