"""The camera page in real Chromium (a fake camera device): it shows a pairing code, the experimenter
pairs it from the console, starts the browser camera, and the console shows the frames it sends."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from support import LiveServer, live_server_on

from .test_wizard_console import browser_login, setup_study_block

CHROMIUM = os.environ.get("STUDY_APP_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
         "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream"]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Chromium with a fake camera (a moving test pattern) and camera permission granted."""
    if not shutil.which(CHROMIUM) and not Path(CHROMIUM).exists():
        pytest.skip(f"Chromium not found at {CHROMIUM}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        yield launched
        launched.close()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    with live_server_on(tmp_path, camera_fps=10) as live:
        yield live


def test_camera_page_pairs_and_feeds_the_console(browser: Any, server: LiveServer, artifacts: Path) -> None:
    slug, code, period, block_id = setup_study_block(server, "gestures")
    camera = browser.new_context(permissions=["camera"]).new_page()
    camera.set_default_timeout(15000)
    camera.goto(f"{server.url}/camera")
    pairing_code = camera.locator("#camera-code").inner_text().strip()
    assert pairing_code.isdigit()

    wizard = browser_login(browser, server, "alice")
    wizard.goto(f"{server.url}/studies/{slug}/participants/{code}/blocks/{period}")
    wizard.wait_for_selector('#wz-link[data-state="live"]')
    assert wizard.locator("#live-panel").is_hidden()  # no camera configured yet
    wizard.fill('form.wz-pair[data-kind="camera"] input[name=pairing_code]', pairing_code)
    wizard.click('form.wz-pair[data-kind="camera"] button[type=submit]')
    wizard.wait_for_selector('#wz-dev-camera[data-paired="1"]')
    assert wizard.locator("#live-panel").is_visible()  # the paired camera page feeds it now

    camera.wait_for_selector("#camera-video")  # the page reloads itself once paired
    camera.wait_for_selector('#camera-status:text("waiting for the console")')
    wizard.select_option("#live-source", "browser")
    wizard.click("#live-start")
    camera.wait_for_selector('#camera-status:text("Sending to the console")')
    wizard.wait_for_function("() => window.liveConsole.frames >= 5", timeout=30000)
    session = server.app.state.live.sessions[block_id]
    assert session.source.kind == "browser" and session.pipeline.stats.processed >= 5
    camera.screenshot(path=str(artifacts / "live-camera-page.png"))
    wizard.click("#live-stop")
    camera.wait_for_selector('#camera-status:text("waiting for the console")')
