"""A real uvicorn server on 127.0.0.1, started once per test session, and a real headless
Chromium (Debian's chromium and chromedriver, driven by selenium) for the pages.

The browser skips when chromium or chromedriver is missing, unless VLV_TEST_BROWSER=required
(as ``.ci/run`` sets it), where a missing browser fails the test.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from typing import Any

import pytest

from sim_runner.launcher import ServerProcess, spawn_server
from tests.service.inprocess import TEST_ENV

#: Headless Chromium without its background connections (this network is closed to them).
CHROME_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1400,1000",
)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with spawn_server(tmp_path_factory.mktemp("server"), TEST_ENV) as srv:
        yield srv


@pytest.fixture(scope="session")
def server_env() -> dict[str, str]:
    return dict(TEST_ENV)


@pytest.fixture(scope="session")
def base_url(server: ServerProcess) -> str:
    return server.url


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    chromium, driver_path = shutil.which("chromium"), shutil.which("chromedriver")
    if chromium is None or driver_path is None:
        why = "no chromium/chromedriver here (Debian: apt install chromium chromium-driver)"
        if os.environ.get("VLV_TEST_BROWSER") == "required":
            pytest.fail(why)
        pytest.skip(why)
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (*CHROME_FLAGS, f"--user-data-dir={tmp_path_factory.mktemp('chromium')}"):
        options.add_argument(flag)
    # The driver's path is given, so selenium never looks for (or downloads) one.
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
