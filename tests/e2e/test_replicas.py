"""Several replicas on one Redis: any of them serves any session, and a killed one loses nothing.

Two servers (A, B) share a real Redis and one key prefix; a third keeps its sessions in memory
and is the reference. One session is driven alternately on A and B, and the same calls go to
the reference: every answer must be the same. Then A is SIGKILLed in the middle of a call, B
goes on with the session, and a fresh A' (a restarted replica) continues it too.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np
import pytest
import redis

from client import OccupancyGrid, encode_grid
from sim_runner.launcher import ServerProcess, spawn_server

#: A lock left by a SIGKILLed replica frees itself after this lease (seconds).
LEASE_S = 2


def house() -> dict[str, Any]:
    """A 5 x 8 m map at the sessions' default 0.05 m: walls, a doorway, a table."""
    data = np.zeros((100, 160), np.int8)
    data[:2, :] = data[-2:, :] = data[:, :2] = data[:, -2:] = 100
    data[:, 80:82] = 100
    data[40:60, 80:82] = 0
    data[70:85, 110:130] = 100
    return encode_grid(OccupancyGrid(data, 0.05, (-1.0, -2.5)))


def steps(n: int) -> list[dict[str, Any]]:
    """next_goal bodies: a panorama of values at each step, the map now and then."""
    rng = np.random.default_rng(11)
    grid = house()
    out = []
    for i in range(n):
        x, y = 0.2 * i, 0.1 * float(np.sin(i))
        body: dict[str, Any] = {
            "pose": {"x": x, "y": y, "heading_rad": 0.3 * i},
            "panorama": {"values": rng.uniform(0, 1, 12).round(6).tolist()},
        }
        if i % 3 == 0:
            body["map"] = grid
        if i:
            body["feedback"] = ("reached", "timeout", "infeasible")[i % 3]
        out.append(body)
    return out


@pytest.fixture(scope="module")
def memory_env(server_env: dict[str, str]) -> dict[str, str]:
    return {**server_env, "VLV_TORCH_THREADS": "1"}


@pytest.fixture(scope="module")
def redis_env(redis_url: str, memory_env: dict[str, str]) -> Iterator[dict[str, str]]:
    prefix = f"test-replicas-{uuid.uuid4().hex}:"
    yield {
        **memory_env,
        "VLV_SESSION_STORE": redis_url,
        "VLV_SESSION_KEY_PREFIX": prefix,
        "VLV_SESSION_LOCK_TIMEOUT_S": str(LEASE_S),
    }
    with redis.Redis.from_url(redis_url, socket_timeout=5) as client:
        keys = list(client.scan_iter(match=f"{prefix}*", count=1000))
        if keys:
            client.delete(*keys)


@pytest.fixture(scope="module")
def servers(
    tmp_path_factory: pytest.TempPathFactory,
    redis_env: dict[str, str],
    memory_env: dict[str, str],
) -> Iterator[dict[str, ServerProcess]]:
    """Replicas A and B on Redis, and M with sessions in memory; started side by side."""
    log_dir = tmp_path_factory.mktemp("replicas")
    envs = {"A": redis_env, "B": redis_env, "M": memory_env}
    started: dict[str, ServerProcess] = {}
    failures: list[Exception] = []
    with ThreadPoolExecutor(len(envs)) as pool:
        futures = {name: pool.submit(spawn_server, log_dir, env) for name, env in envs.items()}
        for name, future in futures.items():
            try:
                started[name] = future.result(timeout=180)
            except Exception as exc:  # stop the others before failing
                failures.append(exc)
    try:
        if failures:
            raise failures[0]
        yield started
    finally:
        for server in started.values():
            server.stop()


def client(server: ServerProcess) -> httpx.Client:
    return httpx.Client(base_url=server.url, timeout=30.0)


def create(c: httpx.Client) -> str:
    r = c.post("/v1/sessions", json={"category": "chair", "seed": 7})
    assert r.status_code == 201, r.text
    return r.json()["session_id"]


def next_goal(c: httpx.Client, sid: str, body: dict[str, Any]) -> dict[str, Any]:
    r = c.post(f"/v1/sessions/{sid}/next_goal", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    del answer["timings_ms"]  # the only part that may differ
    return answer


def view(c: httpx.Client, sid: str) -> dict[str, Any]:
    r = c.get(f"/v1/sessions/{sid}")
    assert r.status_code == 200, r.text
    out = r.json()
    assert out.pop("session_id") == sid
    return out


def test_replicas_serve_one_session_alternately_like_one_process(
    servers: dict[str, ServerProcess],
) -> None:
    a, b, m = (client(servers[k]) for k in "ABM")
    with a, b, m:
        sid, ref = create(a), create(m)
        for i, body in enumerate(steps(8)):
            replica = (a, b)[i % 2]
            assert next_goal(replica, sid, body) == next_goal(m, ref, body), f"step {i}"
        expected = view(m, ref)
        assert view(a, sid) == view(b, sid) == expected
        assert len(expected["nodes"]) == 8 and expected["calls"] == 8
        # Deleted on one replica: gone on the other too.
        assert b.delete(f"/v1/sessions/{sid}").status_code == 204
        gone = a.get(f"/v1/sessions/{sid}")
        assert (gone.status_code, gone.json()["error"]["code"]) == (404, "SESSION_NOT_FOUND")


def test_a_sigkilled_replica_loses_no_session_and_a_restarted_one_continues(
    servers: dict[str, ServerProcess],
    redis_env: dict[str, str],
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    script = steps(12)
    # The replica killed is this test's own, not the module's A (other tests keep theirs).
    victim = spawn_server(tmp_path_factory.mktemp("victim"), redis_env)
    a, b, m = client(victim), client(servers["B"]), client(servers["M"])
    with contextlib.ExitStack() as cleanup, a, b, m:
        cleanup.callback(victim.stop)
        sid, ref = create(a), create(m)
        for i, body in enumerate(script[:4]):
            assert next_goal((a, b)[i % 2], sid, body) == next_goal(m, ref, body)

        # Kill A while it serves step 4, as soon as it holds the session's lock in Redis: the
        # call may or may not have been saved, and the lock is left to its lease.
        lock_key = f"{redis_env['VLV_SESSION_KEY_PREFIX']}lock:{sid}"
        with (
            redis.Redis.from_url(redis_env["VLV_SESSION_STORE"], socket_timeout=5) as r,
            ThreadPoolExecutor(1) as pool,
        ):
            in_flight = pool.submit(a.post, f"/v1/sessions/{sid}/next_goal", json=script[4])
            deadline = time.monotonic() + 10.0
            while not r.exists(lock_key) and not in_flight.done() and time.monotonic() < deadline:
                pass  # a tight loop: the lock is held for a few milliseconds only
            victim.process.kill()
            victim.process.wait(timeout=10)
            with contextlib.suppress(httpx.TransportError):  # died with A, as a robot sees it
                in_flight.result(timeout=30)
        state = view(b, sid)  # reading takes no lock
        assert state["calls"] in (4, 5) and len(state["nodes"]) == state["calls"]
        t_kill = time.monotonic()
        if state["calls"] == 5:  # A saved step 4 before dying: the reference takes it too
            next_goal(m, ref, script[4])
            assert next_goal(b, sid, script[5]) == next_goal(m, ref, script[5])
        else:  # not saved: the robot retries it on B
            assert next_goal(b, sid, script[4]) == next_goal(m, ref, script[4])
            assert next_goal(b, sid, script[5]) == next_goal(m, ref, script[5])
        # B went on at once, or within the lease when A died holding the lock.
        assert time.monotonic() - t_kill < LEASE_S + 3
        for body in script[6:8]:
            assert next_goal(b, sid, body) == next_goal(m, ref, body)
        assert view(b, sid) == view(m, ref)

        # A restarted replica on the same Redis continues the session, nothing lost.
        restarted = spawn_server(tmp_path_factory.mktemp("restarted"), redis_env)
        try:
            with client(restarted) as a2:
                for i, body in enumerate(script[8:]):
                    assert next_goal((a2, b)[i % 2], sid, body) == next_goal(m, ref, body)
                final = view(m, ref)
                assert view(a2, sid) == view(b, sid) == final
                assert final["calls"] == len(final["nodes"]) == 12
        finally:
            restarted.stop()
