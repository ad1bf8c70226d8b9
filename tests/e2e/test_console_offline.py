"""The console while its server is down, in real Chromium: the robot panel stops vouching for what it
showed (a motion that was running, the robot's link, the highlighted button), greys it out and says
"unknown (offline)"; buttons that cannot send are disabled, Stop says why nothing was sent; once the
server is back, the panel shows the fresh state and the toast about the link is gone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from support import PASSWORD, free_port

from study_app.config import Settings

from .test_console_layout import SCREEN
from .test_wizard_console import setup_study_block
from .test_wizard_restart import PinnedServer


def robot_field(page: Any, key: str) -> str:
    return page.locator(f'[data-robot="{key}"]').inner_text()


def opacity(page: Any, selector: str) -> float:
    return float(page.evaluate("(s) => getComputedStyle(document.querySelector(s)).opacity", selector))


def test_the_robot_panel_goes_stale_while_the_server_is_down(browser: Any, tmp_path: Path, artifacts: Path) -> None:
    from study_app.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'live.sqlite3'}"
    upgrade(url)
    # A slow robot (a quarter of real speed): "move closer" still runs when the server goes away.
    settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="live-secret",
                        enable_viser=False, robot_time_scale=0.25)
    port = free_port()
    first = PinnedServer(settings, port).__enter__()
    slug, code, period, _ = setup_study_block(first, "gestures")
    context = browser.new_context(viewport=SCREEN)
    page = context.new_page()
    page.set_default_timeout(15000)
    page.goto(f"{first.url}/login")
    page.fill("input[name=username]", "alice")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url(f"{first.url}/studies")
    page.goto(f"{first.url}/studies/{slug}/participants/{code}/blocks/{period}")
    page.wait_for_selector('#wz-link[data-state="live"]')
    page.click("#wz-block-start")
    page.keyboard.press("n")
    page.wait_for_selector('#wz-trials li[data-position="1"][data-status="running"]')
    page.keyboard.press("w")
    page.wait_for_function("() => document.querySelector('[data-robot=running_command]').textContent === 'move_closer'")
    assert robot_field(page, "connected") == "connected"
    assert page.locator('#wz-buttons button[data-command="move_closer"].running').count() == 1
    live_opacity = opacity(page, "#wz-state dd")

    first.__exit__(None, None, None)
    try:
        page.wait_for_selector('#wz-link[data-state="offline"]')
        assert robot_field(page, "running_command") == "unknown (offline)"
        assert robot_field(page, "connected") == "unknown (offline)"
        assert page.locator("#wz-buttons button.running, #wz-stop.running").count() == 0
        assert page.locator("#wz-stale-note").is_visible()
        assert "wz-stale" in (page.get_attribute("body", "class") or "")
        assert opacity(page, "#wz-state dd") < 0.6 < live_opacity
        assert opacity(page, "#wz-topview") < 0.6
        assert page.locator('#wz-buttons button[data-command="move_closer"]').is_disabled()
        assert page.locator("#wz-trial-complete").is_disabled()
        assert page.locator("#wz-stop").is_enabled()
        page.click("#wz-stop")  # what a wizard does: told that nothing was sent, and why that is safe
        page.wait_for_selector("#wz-toast:not([hidden])")
        assert "Not connected" in page.locator("#wz-toast-text").inner_text()
        page.wait_for_timeout(1500)  # a few reconnect attempts: the panel stays "offline", never "connecting"
        assert robot_field(page, "running_command") == "unknown (offline)"
        assert page.locator("#wz-link").get_attribute("data-state") == "offline"
        page.screenshot(path=str(artifacts / "console-offline.png"))
    except Exception:
        page.screenshot(path=str(artifacts / "console-offline-failed.png"))
        raise

    second = PinnedServer(settings, port).__enter__()
    try:
        page.wait_for_selector('#wz-link[data-state="live"]', timeout=20000)
        # The fresh state from the new server: the motion was stopped when the first one went down.
        page.wait_for_function("() => document.querySelector('[data-robot=running_command]').textContent === 'idle'")
        assert robot_field(page, "connected") == "connected"
        assert "wz-stale" not in (page.get_attribute("body", "class") or "")
        assert page.locator("#wz-stale-note").is_hidden()
        assert page.locator("#wz-toast").is_hidden()  # its cause, the dead link, is gone
        assert opacity(page, "#wz-state dd") == live_opacity
        assert page.locator('#wz-buttons button[data-command="move_closer"]').is_enabled()
        assert page.locator("#wz-trial-complete").is_enabled()  # trial 1 still runs (from the database)
        robot = second.app.state.wizard.robot.state()
        assert robot_field(page, "x_m") == f"{robot.x_m:.2f}"
    finally:
        context.close()
        second.__exit__(None, None, None)
