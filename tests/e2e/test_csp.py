"""Every page keeps to the strict Content-Security-Policy in Chromium: no violation reported, by the
page's `securitypolicyviolation` events (an init script records them in every frame) or the console;
the viser 3D view and the sandboxed report still load in their frames."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from support import PASSWORD, LiveServer, free_port, make_user

from study_app.config import Settings
from study_app.demo import ensure_demo

from .test_wizard_console import setup_study_block

RECORD_VIOLATIONS = """
window.__cspViolations = [];
document.addEventListener("securitypolicyviolation", (e) => {
  window.__cspViolations.push(`${e.violatedDirective} blocked ${e.blockedURI || "inline"} at ${e.sourceFile}:${e.lineNumber}`);
});
"""


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    from study_app.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'live.sqlite3'}"
    upgrade(url)
    settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="live-secret",
                        enable_viser=True, viser_port=free_port())
    with LiveServer(settings) as live:
        yield live


def _violations(page: Any) -> list[str]:
    found: list[str] = []
    for frame in page.frames:
        # A frame we cannot script (viser's, cross-origin, or one gone meanwhile): the console still counts.
        with contextlib.suppress(Exception):
            found += frame.evaluate("() => window.__cspViolations || []")
    return found


def test_no_page_breaks_the_policy(browser: Any, server: LiveServer, artifacts: Path) -> None:
    slug, code, period, _ = setup_study_block(server, "gestures")
    with server.app.state.session_factory() as db:
        make_user(db, "head", "admin")
        list(ensure_demo(db, first_run=False, simulate=8))
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    context.add_init_script(RECORD_VIOLATIONS)
    page = context.new_page()
    page.set_default_timeout(20000)
    console_errors: list[str] = []
    page.on("console", lambda m: console_errors.append(m.text) if "Content Security Policy" in m.text else None)

    page.goto(f"{server.url}/login")
    assert _violations(page) == []
    page.fill("input[name=username]", "head")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url(f"{server.url}/studies")

    participant = f"/studies/{slug}/participants/{code}"
    pages = ["/studies", f"/studies/{slug}", participant, f"{participant}/questionnaires",
             f"{participant}/recordings", f"{participant}/blocks/{period}", "/studies/demo/report",
             "/t", "/remote", "/camera"]
    seen: dict[str, list[str]] = {}
    for path in pages:
        page.goto(f"{server.url}{path}")
        page.wait_for_load_state("load")
        if path.endswith(f"/blocks/{period}"):
            frame = page.frame_locator("#wz-viser")
            frame.locator("canvas").first.wait_for(timeout=20000)  # the 3D view still loads
        if path.endswith("/report"):
            assert "Cronbach" in page.frame_locator("iframe.report-frame").locator("body").inner_text()
        page.wait_for_timeout(700)  # the page's scripts run, sockets open, polls answer
        seen[path] = _violations(page)
    page.screenshot(path=str(artifacts / "csp-camera.png"))
    assert {path: found for path, found in seen.items() if found} == {}
    assert console_errors == []
    # The listener does catch a violation: an inline style attribute added now is reported.
    page.evaluate("""() => document.body.insertAdjacentHTML("beforeend", '<div style="color: red">x</div>')""")
    page.wait_for_timeout(300)
    assert any("style-src" in v for v in _violations(page)), _violations(page)
    context.close()
