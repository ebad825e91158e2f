"""The live view in a real headless Chromium (Debian's chromium and chromedriver, driven by
selenium), against a real server with API keys on.

A robot (this test) advances a session in an embedded house with real panoramas and the house's
map; after each next_goal the page, polling on its own, must draw one more node and list new
scores. The key reaches the page in its address's fragment and must never appear in the
server's log. The screenshot is saved into the test's output folder (its path is printed) and
must show the map's greys, the graph's nodes and the open directions' blue.

The browser comes from tests/e2e/conftest.py's ``browser`` fixture: it skips when chromium or
chromedriver is missing, unless VLV_TEST_BROWSER=required (as ``.ci/run`` sets it), where a
missing browser fails it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from client import ApiError, Client
from service.pictures.canvas import FREE_GRAY, OCCUPIED_GRAY
from sim_runner.embedded import EmbeddedEnv
from sim_runner.launcher import ServerProcess, spawn_server
from sim_runner.nav_env import AgentState

KEY = "live-view-test-key-0123456789"
OPEN_BLUE_RGB = (30, 130, 215)  # the page's open-direction colour (#1e82d7)
WAIT_S = 20.0


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    env = {"VLV_API_KEYS": KEY, "VLV_LOG_LEVEL": "info", "VLV_TORCH_THREADS": "1"}
    with spawn_server(tmp_path_factory.mktemp("keyed-server"), env) as server:
        yield server


def wait_until(what: str, condition: Callable[[], Any]) -> Any:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"the page did not show {what} within {WAIT_S:.0f} s")


#: What the page shows, read in one script so a redraw cannot land between two reads.
SHOWN_JS = """
const text = (id) => document.getElementById(id).textContent;
return {
  calls: document.body.dataset.calls || null,
  nodes: Number(text("node-count")),
  scores: [...document.querySelectorAll("#directions tbody tr")].map((r) => +r.dataset.score),
  status: text("status"),
  connection: text("connection"),
};
"""


def shown(driver: Any) -> dict[str, Any]:
    """What the page shows now: calls, drawn node count, listed scores, status."""
    return driver.execute_script(SHOWN_JS)


def near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 12) -> int:
    """How many pixels of an RGB image lie within tol of a colour on every channel."""
    return int((np.abs(img.astype(np.int16) - np.array(rgb)).max(axis=2) <= tol).sum())


def test_the_page_follows_a_session_as_a_robot_advances_it(
    browser: Any, keyed_server: ServerProcess, tmp_path: Path
) -> None:
    env = EmbeddedEnv()
    env.load(env.scenes("train")[0])
    grid = env.top_down_map()
    x, y = env.sample_navigable(np.random.default_rng(3))

    def panorama(x: float, y: float) -> list[np.ndarray]:
        return [env.reset(AgentState(x, y, i * math.pi / 6)).rgb for i in range(12)]

    with Client(keyed_server.url, api_key=KEY) as robot:
        sid = robot.create_session("bed", method="vlv")
        browser.get(f"{robot.view_url(sid)}#key={KEY}")
        wait_until("the empty session", lambda: shown(browser)["calls"] == "0")
        assert "key=" not in browser.current_url  # taken out of the address bar
        before = shown(browser)
        assert (before["nodes"], before["scores"]) == (0, [])
        for call in (1, 2, 3):
            step = robot.next_goal(sid, (x, y, 0.0), images=panorama(x, y), grid=grid)
            wait_until(f"call {call}", lambda c=call: shown(browser)["calls"] == str(c))
            now = shown(browser)
            assert now["nodes"] == call == step.nodes  # one more node drawn
            assert now["scores"] and now["scores"] != before["scores"]  # new scores listed
            assert now["scores"] == sorted(now["scores"], reverse=True)
            assert now["status"] == "active"
            before = now
            x, y = (float(v) for v in step.goals_xy[0])

        shot = tmp_path / "live_view.png"
        canvas = browser.find_element("id", "canvas")
        browser.execute_script("arguments[0].scrollIntoView();", canvas)
        assert browser.save_screenshot(str(shot))
        print(f"screenshot: {shot}")
        img = cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2RGB)
        ratio = browser.execute_script("return window.devicePixelRatio") or 1
        r = {k: round(v * ratio) for k, v in canvas.rect.items()}
        drawn = img[r["y"] : r["y"] + r["height"], r["x"] : r["x"] + r["width"]]
        assert drawn.size > 0
        assert near(drawn, (FREE_GRAY,) * 3, 3) > 0.1 * drawn.shape[0] * drawn.shape[1]  # floor
        assert near(drawn, (OCCUPIED_GRAY,) * 3, 3) > 500  # walls and furniture
        assert near(drawn, (0, 0, 0), 30) > 3 * 20  # three node dots
        assert near(drawn, OPEN_BLUE_RGB, 25) > 50  # open directions

        browser.get(f"{keyed_server.url}/v1/view")  # the key stays in this tab
        wait_until(
            "the session in the index",
            lambda: browser.find_elements("css selector", f'#sessions tr[data-session-id="{sid}"]'),
        )
        robot.delete_session(sid)
        with pytest.raises(ApiError):
            robot.live(sid)
        browser.get(robot.view_url(sid))
        wait_until("that the session ended", lambda: "ended" in shown(browser)["connection"])
        newer = robot.create_session("chair")
        browser.get(f"{robot.view_url(sid)}#follow")  # an ended session: on to the newest
        wait_until("the newest session", lambda: newer in browser.current_url)
        wait_until("its view", lambda: shown(browser)["calls"] == "0")
        robot.delete_session(newer)
    log = keyed_server.log_path.read_text(errors="replace")
    assert "GET /v1/sessions/{session_id}/live" in log  # the page's polls were logged
    assert KEY not in log  # neither in a path nor anywhere else


@pytest.fixture(scope="module")
def open_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """Without API keys and with the list left off (the defaults)."""
    env = {"VLV_LOG_LEVEL": "warning", "VLV_TORCH_THREADS": "1"}
    with spawn_server(tmp_path_factory.mktemp("open-server"), env) as server:
        yield server


def test_without_keys_the_index_says_why_it_lists_nothing(
    browser: Any, open_server: ServerProcess
) -> None:
    sid = Client(open_server.url).create_session("bed")
    browser.get(f"{open_server.url}/v1/view")
    said = wait_until(
        "why the list is off",
        lambda: "listing sessions is off" in (text := shown_text(browser)) and text,
    )
    assert "VLV_LIST_SESSIONS_WITHOUT_KEYS" in said
    assert not browser.find_elements("css selector", "#sessions tbody tr")
    assert sid not in browser.page_source
    # The session's own page still opens by its id.
    browser.get(f"{open_server.url}/v1/sessions/{sid}/view")
    wait_until("the session", lambda: shown(browser)["calls"] == "0")


def test_an_id_that_is_not_percent_encoding_is_said_not_left_connecting(
    browser: Any, open_server: ServerProcess
) -> None:
    browser.get(f"{open_server.url}/v1/sessions/%E0%A4%A/view")
    said = wait_until("an error", lambda: "percent-encoding" in (t := shown_text(browser)) and t)
    assert "connecting" not in said


def shown_text(driver: Any) -> str:
    return driver.execute_script('return document.getElementById("connection").textContent')
