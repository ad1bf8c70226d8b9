"""The analyst opens the demo study's report in Chromium and downloads every export."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy.orm import Session
from support import PASSWORD, LiveServer, join_study, make_user

from study_app.demo import ensure_demo
from study_app.reports.router import DOWNLOADS
from study_app.studies.service import get_study


def test_report_page_downloads_every_export(
    live_server: LiveServer, live_db: Session, page, artifacts: Path  # type: ignore[no-untyped-def]
) -> None:
    list(ensure_demo(live_db, first_run=False, simulate=8))
    make_user(live_db, "ana", role="analyst")
    join_study(live_db, get_study(live_db, slug="demo"), "ana", role="analyst")  # demo has no creator
    page.goto(live_server.url + "/login?next=/studies/demo/report")
    page.fill("input[name=username]", "ana")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url("**/studies/demo/report")
    frame = page.frame_locator("iframe.report-frame")
    assert "Cronbach" in frame.locator("body").inner_text()
    assert frame.locator("svg").count() >= 3  # the figures are inline SVG
    page.screenshot(path=str(artifacts / "report_page.png"), full_page=False)
    for name in DOWNLOADS:
        with page.expect_download(timeout=60000) as info:
            page.click(f"a.button[href$='/report/{name}']")
        download = info.value
        assert download.suggested_filename == f"demo-{name}"
        saved = artifacts / download.suggested_filename
        download.save_as(saved)
        assert saved.stat().st_size > 100, name
    assert (artifacts / "demo-report.pdf").read_bytes().startswith(b"%PDF")
