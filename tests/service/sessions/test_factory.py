"""The session store a server opens from its settings, and what it says when it cannot.

A setting that cannot work stops the server at start-up in one line naming the variable (as
``python -m service`` prints every unusable VLV_* value), never with a traceback, and never by
serving 500s: an unknown scheme, a URL that does not parse, a Redis URL without a host or with a
path that is no database number, an option redis-py does not take, a TTL or lease out of range.
A Redis that does not answer (down, or without the database the URL names) is no setting error:
one warning line at start-up, within the probe's bound, then 503 envelopes until it answers.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from service.sessions import InMemorySessionStore
from service.sessions.factory import StoreSettingError, open_store, shown
from service.sessions.redis_store import RedisSessionStore
from sim_runner.launcher import free_port

CLOSED = "redis://127.0.0.1:{port}/0"  # loopback, a port nobody listens on


def store_for(url: str, **settings: Any) -> Any:
    return open_store(Settings(session_store=url, **settings))


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("memcached://127.0.0.1:11211", "must be 'memory' or a redis://, rediss:// or unix:// URL"),
        ("MEMORY", "must be 'memory' or a redis://, rediss:// or unix:// URL"),
        ("", "must be 'memory' or a redis://, rediss:// or unix:// URL"),
        ("redis:127.0.0.1", "must be 'memory' or a redis://, rediss:// or unix:// URL"),
        ("redis://127.0.0.1:abc/0", "not a usable URL: Port could not be cast to integer value"),
        ("redis://127.0.0.1:99999/0", "not a usable URL: Port out of range 0-65535"),
        ("redis://127.0.0.1:0/0", "port 0 is no Redis port"),
        ("redis://[::1/0", "not a usable URL: Invalid IPv6 URL"),
        ("redis://", "names no host (redis://HOST:PORT/DATABASE)"),
        ("redis:///0", "names no host (redis://HOST:PORT/DATABASE)"),
        ("unix://", "names no socket path (unix:///path/to/redis.sock)"),
        ("redis://127.0.0.1:6379/sessions", "the path must be a database number (/0, /1, ...)"),
        ("redis://127.0.0.1:6379/0/1", "the path must be a database number (/0, /1, ...)"),
        ("redis://127.0.0.1:6379/0?colour=blue", "unknown option 'colour' in the URL's query"),
        ("redis://127.0.0.1:6379/0?db=first", "Invalid value for 'db' in connection URL."),
        ("rediss://127.0.0.1:6379/0?ssl_cert_reqs=bogus", "Invalid SSL Certificate"),
    ],
)
def test_a_store_setting_that_cannot_work_is_one_line_naming_it(url: str, why: str) -> None:
    with pytest.raises(StoreSettingError) as refused:
        store_for(url)
    message = str(refused.value)
    assert isinstance(refused.value, ValueError)  # what create_app's callers catch
    assert message.startswith(f"VLV_SESSION_STORE={url!r}: "), message
    assert why in message and "\n" not in message, message


def test_the_urls_password_is_never_shown() -> None:
    for url in (
        "redis://:s3cret@127.0.0.1:6379/sessions",
        "redis://robot:s3cret@127.0.0.1:6379/0?colour=blue",
        "redis://127.0.0.1:6379/x?password=s3cret",
        "Redis://:s3cret@[::1/0",
    ):
        with pytest.raises(StoreSettingError) as refused:
            store_for(url)
        assert "s3cret" not in str(refused.value) and "***" in str(refused.value), refused.value
    assert shown("redis://robot:pa@ss@h:1/0?db=1&password=x") == (
        "redis://robot:***@h:1/0?db=1&password=***"
    )
    assert shown("redis://h:1/0") == "redis://h:1/0"


def test_usable_settings_open_the_store_they_name_without_connecting() -> None:
    assert isinstance(store_for(" memory "), InMemorySessionStore)
    port = free_port()
    for url in (
        f"redis://127.0.0.1:{port}",
        f"REDIS://127.0.0.1:{port}/3",
        f"rediss://127.0.0.1:{port}/0?ssl_cert_reqs=none",
        f"redis://127.0.0.1:{port}/?db=2&socket_keepalive=true",
        "unix:///run/redis/redis.sock?db=1",
    ):
        store = store_for(url)
        assert isinstance(store, RedisSessionStore), url
        asyncio.run(store.close())


@pytest.mark.parametrize(
    ("env", "problem"),
    [
        (
            {"VLV_SESSION_STORE": "redis://:s3cret@127.0.0.1:6379/sessions"},
            "VLV_SESSION_STORE='redis://:***@127.0.0.1:6379/sessions': the path must be a "
            "database number (/0, /1, ...), got '/sessions'",
        ),
        (
            {"VLV_SESSION_STORE": "memcache"},
            "VLV_SESSION_STORE='memcache': must be 'memory' or a redis://, rediss:// or unix:// "
            "URL",
        ),
        (
            {"VLV_SESSION_TTL_S": "inf"},
            "VLV_SESSION_TTL_S='inf': Input should be a finite number",
        ),
        (
            {"VLV_SESSION_TTL_S": "1e30"},
            "VLV_SESSION_TTL_S='1e30': Input should be less than or equal to 31536000",
        ),
        ({"VLV_SESSION_TTL_S": "nan"}, "VLV_SESSION_TTL_S='nan': Input should be a finite number"),
        ({"VLV_SESSION_TTL_S": "0"}, "VLV_SESSION_TTL_S='0': Input should be greater than 0"),
        (
            {"VLV_SESSION_LOCK_TIMEOUT_S": "inf"},
            "VLV_SESSION_LOCK_TIMEOUT_S='inf': Input should be a finite number",
        ),
        (
            {"VLV_SESSION_LOCK_TIMEOUT_S": "7200"},
            "VLV_SESSION_LOCK_TIMEOUT_S='7200': Input should be less than or equal to 3600",
        ),
        (
            {"VLV_MAX_SESSIONS": "0"},
            "VLV_MAX_SESSIONS='0': Input should be greater than or equal to 1",
        ),
        ({"VLV_SESSION_KEY_PREFIX": ""}, "VLV_SESSION_KEY_PREFIX='': String should have at least"),
    ],
)
def test_python_m_service_stops_at_start_up_in_one_line(
    env: dict[str, str], problem: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from service.__main__ import main

    for name, value in {**env, "VLV_UNTRAINED": "true"}.items():
        monkeypatch.setenv(name, value)
    with pytest.raises(SystemExit) as done:
        main(["--host", "127.0.0.1", "--port", "0"])
    message = str(done.value.code)
    assert message.startswith(f"python -m service: {problem}"), message
    assert "\n" not in message and "s3cret" not in message, message


def test_the_stores_refuse_a_ttl_or_lease_they_cannot_keep() -> None:
    for ttl in (float("inf"), 1e30, 0.0, float("nan")):
        with pytest.raises(ValueError, match=r"^ttl_s must be > 0 and at most 3.1536e\+07, got"):
            InMemorySessionStore(ttl_s=ttl)
        with pytest.raises(ValueError, match=r"^ttl_s must be > 0 and at most"):
            RedisSessionStore.from_url("redis://127.0.0.1:1/0", ttl_s=ttl)
    for lease in (float("inf"), 7200.0):
        with pytest.raises(ValueError, match=r"^lock_timeout_s must be > 0 and at most 3600, got"):
            RedisSessionStore.from_url("redis://127.0.0.1:1/0", lock_timeout_s=lease)
    with pytest.raises(ValueError, match=r"^lock_wait_s must be > 0 and finite, got inf"):
        RedisSessionStore.from_url("redis://127.0.0.1:1/0", lock_wait_s=float("inf"))


def started(url: str, caplog: pytest.LogCaptureFixture) -> tuple[TestClient, str]:
    """A client of an app on ``url``, and its start-up line about the store (bounded wait)."""
    caplog.set_level(logging.INFO, logger="service")
    settings = Settings(session_store=url, untrained=True, untrained_input_size=32)
    client = TestClient(create_app(settings), raise_server_exceptions=False)
    client.__enter__()
    deadline = time.monotonic() + 10.0
    while True:
        lines = [
            r.getMessage() for r in caplog.records if r.getMessage().startswith("session store ")
        ]
        if lines:
            return client, lines[0]
        assert time.monotonic() < deadline, "no start-up line about the session store"
        time.sleep(0.05)


def test_an_unreachable_redis_is_one_warning_line_at_start_up_then_503s(
    caplog: pytest.LogCaptureFixture,
) -> None:
    port = free_port()
    t0 = time.monotonic()
    client, line = started(f"redis://:s3cret@127.0.0.1:{port}/0", caplog)
    try:
        assert time.monotonic() - t0 < 10.0
        assert line.startswith(
            f"session store redis://:***@127.0.0.1:{port}/0 does not answer at start-up (Redis at "
            f"127.0.0.1:{port}: "
        ), line
        assert line.endswith("): /readyz and the session routes answer 503 until it does"), line
        assert "\n" not in line and "s3cret" not in line
        r = client.post("/v1/sessions", json={"category": "bed"})
        assert r.status_code == 503 and r.json()["error"]["code"] == "SESSION_STORE_UNAVAILABLE"
    finally:
        client.__exit__(None, None, None)


def test_a_database_redis_lacks_is_503_not_500(
    redis_url: str, caplog: pytest.LogCaptureFixture
) -> None:
    lacking = redis_url.rsplit("/", 1)[0] + "/9999"  # Redis has 16 databases unless told more
    client, line = started(lacking, caplog)
    try:
        assert line == (
            f"session store {lacking} does not answer at start-up (Redis at "
            f"{lacking.split('//')[1].rsplit('/', 1)[0]}: DB index is out of range): /readyz and "
            "the session routes answer 503 until it does"
        ), line
        r = client.post("/v1/sessions", json={"category": "bed"})
        assert r.status_code == 503 and r.json()["error"]["code"] == "SESSION_STORE_UNAVAILABLE"
        deadline = time.monotonic() + 60.0
        while "the model" in (ready := client.get("/readyz")).text:  # it loads first
            assert time.monotonic() < deadline, ready.text
            time.sleep(0.05)
        assert ready.status_code == 503
        assert ready.json()["error"]["message"] == "session store unavailable"
    finally:
        client.__exit__(None, None, None)


def test_a_store_that_answers_says_so_at_start_up(
    redis_url: str, caplog: pytest.LogCaptureFixture
) -> None:
    for url in ("memory", redis_url):
        caplog.clear()
        client, line = started(url, caplog)
        client.__exit__(None, None, None)
        assert line == f"session store {url} answers"
