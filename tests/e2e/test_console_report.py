"""The report page at 1440x900 in real Chromium: the report's frame is as tall as the report (the page
scrolls, the frame has no scroll bar of its own), still sandboxed (no script runs in it), and it
can be opened on its own."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session
from support import PASSWORD, LiveServer, join_study, make_user

from study_app.demo import ensure_demo
from study_app.studies.service import get_study

from .test_console_layout import SCREEN


def test_the_report_frame_fits_the_report(browser: Any, live_server: LiveServer, live_db: Session,
                                          artifacts: Path) -> None:
    list(ensure_demo(live_db, first_run=False, simulate=8))
    make_user(live_db, "ana", role="analyst")
    join_study(live_db, get_study(live_db, slug="demo"), "ana", role="analyst")
    context = browser.new_context(viewport=SCREEN)
    page = context.new_page()
    page.set_default_timeout(30000)
    page.goto(live_server.url + "/login?next=/studies/demo/report")
    page.fill("input[name=username]", "ana")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url("**/studies/demo/report")
    page.frame_locator("#report-frame").locator("text=Cronbach").first.wait_for()
    page.wait_for_function("() => document.getElementById('report-frame').style.height !== ''")
    sizes = page.evaluate("""() => {
      const frame = document.getElementById('report-frame'), doc = frame.contentDocument.documentElement;
      return {frame: frame.clientHeight, content: doc.scrollHeight, inner: doc.clientHeight,
              page: document.documentElement.scrollHeight, scripts: frame.contentDocument.scripts.length};
    }""")
    assert sizes["frame"] > SCREEN["height"]  # the report is longer than a screen...
    assert sizes["content"] <= sizes["inner"] + 1  # ...and the frame holds all of it: nothing scrolls inside
    assert sizes["page"] > sizes["frame"]  # the page scrolls instead
    assert sizes["scripts"] == 0
    # Narrower window, longer report: measured again.
    page.set_viewport_size({"width": 600, "height": 900})
    page.wait_for_function("(h) => document.getElementById('report-frame').clientHeight > h", arg=sizes["frame"])
    page.set_viewport_size(SCREEN)
    page.screenshot(path=str(artifacts / "report-1440x900.png"))
    assert page.locator("#report-tab").get_attribute("href") == "/studies/demo/report/view"
    with context.expect_page() as opened:
        page.click("#report-tab")
    tab = opened.value
    tab.wait_for_load_state()
    assert "Cronbach" in tab.locator("body").inner_text()
    context.close()
