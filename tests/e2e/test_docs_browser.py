"""/docs as a person sees it: a real headless Chromium draws the API's operations offline.

The page, its Swagger UI and the OpenAPI document all come from the server on loopback; the
test reads what the page drew (each operation's method and path), checks that Swagger UI did
not refuse the document (Swagger UI 4 drew only "Unable to render this definition" for the
OpenAPI 3.1 that FastAPI writes), and that every resource the page loaded came from the
server.
"""

from __future__ import annotations

import time
from typing import Any

from sim_runner.launcher import ServerProcess

WAIT_S = 30.0

#: What Swagger UI drew: each operation's method and path, any error box, resources loaded.
DRAWN_JS = """
const ops = [...document.querySelectorAll(".opblock")].map((op) => [
  (op.querySelector(".opblock-summary-method") || {}).textContent || "",
  (op.querySelector(".opblock-summary-path") || {}).textContent || "",
]);
return {
  operations: ops,
  errors: [...document.querySelectorAll(".errors-wrapper, .loading-container .errors")]
    .map((e) => e.textContent),
  text: document.body.innerText,
  resources: performance.getEntriesByType("resource").map((e) => e.name),
};
"""


def drawn(browser: Any, url: str) -> dict[str, Any]:
    browser.get(f"{url}/docs")
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        page = browser.execute_script(DRAWN_JS)
        if page["operations"] or "Unable to render" in page["text"]:
            return page
        time.sleep(0.2)
    raise AssertionError(f"/docs drew no operation within {WAIT_S:.0f} s")


def test_the_docs_page_draws_the_value_plan_and_session_operations(
    browser: Any, server: ServerProcess
) -> None:
    page = drawn(browser, server.url)
    assert "Unable to render this definition" not in page["text"]
    assert not page["errors"], page["errors"]
    operations = {(method.strip().upper(), path.strip()) for method, path in page["operations"]}
    for expected in [
        ("POST", "/v1/value"),
        ("POST", "/v1/plan"),
        ("POST", "/v1/sessions"),
        ("POST", "/v1/sessions/{session_id}/next_goal"),
        ("GET", "/v1/model"),
    ]:
        assert expected in operations, (expected, sorted(operations))
    loaded = page["resources"]
    assert any(r.endswith("/openapi.json") for r in loaded), loaded
    assert any("/docs/assets/swagger-ui-bundle.js" in r for r in loaded), loaded
    strangers = [r for r in loaded if not r.startswith(server.url)]
    assert not strangers, f"the page loaded from elsewhere: {strangers}"
