"""The live view in a real headless Chromium (Debian's chromium and chromedriver, driven by
selenium), against a real server with API keys on.

A robot (this test) advances a session in an embedded house with real panoramas and the house's
map; after each next_goal the page, polling on its own, must draw one more node, list new
scores, count the steps and the distance travelled, and show the 12 images the robot sent, each
with its value, its detector score and the chosen direction marked; node numbers must not
overlap. The key reaches the page in its address's fragment and must never appear in the
server's log. The screenshot is saved into the test's output folder (its path is printed) and
must show the map's greys, the graph's nodes, the open directions' blue and the thumbnails;
with ``VLV_LIVE_VIEW_SCREENSHOT=docs/live-view.png`` it is also written there, made small (the
picture in the documentation). The index must list the session's class, status, steps and age,
and a session id made of markup must show as text.

The browser comes from tests/e2e/conftest.py's ``browser`` fixture: it skips when chromium or
chromedriver is missing, unless VLV_TEST_BROWSER=required (as ``.ci/run`` sets it), where a
missing browser fails it.
"""

from __future__ import annotations

import math
import os
import re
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
CALLS = 5  # next_goal calls the robot makes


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
const canvas = document.getElementById("canvas");
return {
  calls: document.body.dataset.calls || null,
  nodes: Number(text("node-count")),
  scores: [...document.querySelectorAll("#directions tbody tr")].map((r) => +r.dataset.score),
  status: text("status"),
  connection: text("connection"),
  steps: text("steps"),
  elapsed: text("elapsed"),
  travelled: text("travelled"),
  heading: document.querySelector("h1").textContent,
  title: document.title,
  panorama_node: document.getElementById("panorama").dataset.node,
  thumbnails: [...document.querySelectorAll("#panorama figure")].map((f) => {
    const img = f.querySelector("img");
    return {
      direction: +f.dataset.direction,
      value: +f.dataset.value,
      caption: f.querySelector("figcaption").textContent,
      classes: [...f.classList],
      width: img && img.complete ? img.naturalWidth : 0,
    };
  }),
  labels: JSON.parse(canvas.dataset.labels || "[]"),
};
"""


def shown(driver: Any) -> dict[str, Any]:
    """What the page shows now: calls, drawn node count, listed scores, status."""
    return driver.execute_script(SHOWN_JS)


#: Records what the page's content security policy blocks (an image, a style, a script).
WATCH_CSP_JS = """
window.cspViolations = [];
document.addEventListener("securitypolicyviolation",
  (e) => window.cspViolations.push(`${e.violatedDirective} ${e.blockedURI}`));
"""


def overlapping(boxes: list[dict[str, float]]) -> list[tuple[int, int]]:
    """The pairs of node labels whose boxes overlap."""
    return [
        (a["id"], b["id"])
        for i, a in enumerate(boxes)
        for b in boxes[i + 1 :]
        if a["x"] < b["x"] + b["w"]
        and b["x"] < a["x"] + a["w"]
        and a["y"] < b["y"] + b["h"]
        and b["y"] < a["y"] + a["h"]
    ]


def check_panorama(now: dict[str, Any], live: dict[str, Any], step: Any) -> None:
    """The page shows the newest node's 12 images, decoded, each with the value the server has
    for it, and marks the direction the answer chose when it is one of this node's."""
    pano = live["panorama"]
    assert now["panorama_node"] == str(pano["node"]) == str(step.nodes - 1)
    thumbs = now["thumbnails"]
    assert [t["direction"] for t in thumbs] == list(range(12))
    assert all(0 < t["width"] <= 64 for t in thumbs)  # each thumbnail decoded and drawn
    for t, value in zip(thumbs, pano["values"], strict=True):
        assert t["value"] == pytest.approx(value)
        assert f"value {value:.3f}" in t["caption"] and "det " in t["caption"]
    chosen = [t["direction"] for t in thumbs if "chosen" in t["classes"]]
    assert chosen == ([step.direction] if step.node == pano["node"] else [])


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
        browser.execute_script(WATCH_CSP_JS)  # before any thumbnail is drawn
        before = shown(browser)
        assert (before["nodes"], before["scores"]) == (0, [])
        for call in range(1, CALLS + 1):
            step = robot.next_goal(sid, (x, y, 0.0), images=panorama(x, y), grid=grid)
            wait_until(f"call {call}", lambda c=call: shown(browser)["calls"] == str(c))
            now = shown(browser)
            assert now["nodes"] == call == step.nodes  # one more node drawn
            assert now["scores"] and now["scores"] != before["scores"]  # new scores listed
            assert now["scores"] == sorted(now["scores"], reverse=True)
            assert now["status"] == "active"
            assert now["steps"] == str(call)
            assert re.fullmatch(r"\d+ s", now["elapsed"]), now["elapsed"]
            travelled = float(now["travelled"].removesuffix(" m"))
            assert travelled == pytest.approx(robot.live(sid)["travelled_m"], abs=0.05)
            assert now["heading"].startswith(f"bed \u00b7 {sid[:8]}") and sid[:8] in now["title"]
            check_panorama(now, robot.live(sid), step)
            assert not overlapping(now["labels"]), now["labels"]
            assert {lab["id"] for lab in now["labels"]} >= {call - 1}  # the newest is numbered
            before = now
            x, y = (float(v) for v in step.goals_xy[0])

        assert browser.execute_script("return window.cspViolations") == []  # images allowed
        shot = tmp_path / "live_view.png"
        canvas = browser.find_element("id", "canvas")
        browser.set_window_size(1400, 1250)  # the whole page: counters, images, map
        browser.execute_script("window.scrollTo(0, 0)")
        assert browser.save_screenshot(str(shot))
        print(f"screenshot: {shot}")
        img = cv2.cvtColor(cv2.imread(str(shot)), cv2.COLOR_BGR2RGB)
        ratio = browser.execute_script("return window.devicePixelRatio") or 1
        r = {k: round(v * ratio) for k, v in canvas.rect.items()}
        drawn = img[r["y"] : r["y"] + r["height"], r["x"] : r["x"] + r["width"]]
        assert drawn.size > 0
        assert near(drawn, (FREE_GRAY,) * 3, 3) > 0.1 * drawn.shape[0] * drawn.shape[1]  # floor
        assert near(drawn, (OCCUPIED_GRAY,) * 3, 3) > 500  # walls and furniture
        assert near(drawn, (0, 0, 0), 30) > CALLS * 20  # the node dots
        assert near(drawn, OPEN_BLUE_RGB, 25) > 50  # open directions
        strip = browser.find_element("id", "panorama").rect
        assert strip["width"] > 12 * 64 * 0.9 and strip["y"] + strip["height"] < img.shape[0]
        top, left = round(strip["y"] * ratio), round(strip["x"] * ratio)
        pictures = img[top : top + round(strip["height"] * ratio), left : left + r["width"]]
        assert len(np.unique(pictures.reshape(-1, 3), axis=0)) > 500  # photographs, not blanks
        keep_small(img, os.environ.get("VLV_LIVE_VIEW_SCREENSHOT"))

        check_index(browser, keyed_server.url, sid, tmp_path)
        check_markup_as_text(browser, keyed_server.url)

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


def keep_small(img: np.ndarray, path: str | None) -> None:
    """Write the screenshot (RGB) to path, if given, made small for the documentation: scaled
    to 1100 pixels wide and its colours posterised, under 150 KB."""
    if not path:
        return
    scale = 1100 / img.shape[1]
    small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    small = (small // 8) * 8 + 4  # 32 levels a channel: flat areas compress, photos stay
    ok, png = cv2.imencode(".png", small[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok and len(png) < 150_000, len(png)
    Path(path).write_bytes(png.tobytes())
    print(f"documentation picture: {path}, {len(png) / 1024:.0f} KB")


INDEX_JS = """
const row = document.querySelector(`#sessions tr[data-session-id="${arguments[0]}"]`);
return row && {
  head: [...document.querySelectorAll("#sessions th")].map((th) => th.textContent),
  cells: [...row.cells].map((td) => td.textContent),
  connection: document.getElementById("connection").textContent,
};
"""


def check_index(browser: Any, url: str, sid: str, tmp_path: Path) -> None:
    """The index lists the session by its short id with its class, status, steps and age."""
    browser.get(f"{url}/v1/view")  # the key stays in this tab
    index = wait_until("the session in the index", lambda: browser.execute_script(INDEX_JS, sid))
    assert browser.save_screenshot(str(tmp_path / "index.png"))
    row = dict(zip(index["head"], index["cells"], strict=True))
    assert row["session"] == sid[:8] and row["looking for"] == "bed"
    assert (row["status"], row["steps"], row["nodes"]) == ("active", str(CALLS), str(CALLS))
    assert re.fullmatch(r"\d+ s", row["age"]) and row["last call"].endswith(" ago"), row
    assert index["connection"].startswith("1 session;"), index["connection"]


MARKUP_ID = '<img src=x onerror="document.title=`injected`">'


def check_markup_as_text(browser: Any, url: str) -> None:
    """A session address whose id is markup: the page shows it as text and runs none of it."""
    from urllib.parse import quote

    browser.get(f"{url}/v1/sessions/{quote(MARKUP_ID, safe='')}/view")
    wait_until("the unknown session", lambda: "ended" in shown(browser)["connection"])
    assert browser.execute_script("return document.querySelectorAll('img').length") == 0
    shown_id = browser.execute_script("return document.getElementById('session-id').title")
    assert shown_id == MARKUP_ID and "injected" not in browser.title
