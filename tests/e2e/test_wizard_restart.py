"""Restarting the server mid-block in real Chromium: the console reconnects by itself, reloads the
block from the database (running trial, its timer, the log) and the wizard carries on."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from sqlalchemy import select
from support import LiveServer, free_port

from study_app.config import Settings
from study_app.studies.models import Block

from .test_wizard_console import browser_login, press_until, setup_study_block, wait_idle


class PinnedServer(LiveServer):
    """The live test server on a port of our choosing, so a second one can take over the first's."""

    def __init__(self, settings: Settings, port: int) -> None:
        import uvicorn

        from study_app.main import create_app

        self.settings, self.port, self.url = settings, port, f"http://127.0.0.1:{port}"
        self.app = create_app(settings)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=port, log_level="warning", ws="websockets")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)


def test_console_carries_on_after_a_server_restart(browser: Any, tmp_path: Path, artifacts: Path) -> None:
    from study_app.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'live.sqlite3'}"
    upgrade(url)
    settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="live-secret",
                        enable_viser=False, robot_time_scale=20.0)
    port = free_port()
    first = PinnedServer(settings, port).__enter__()
    slug, code, period, block_id = setup_study_block(first, "gestures")
    wizard = browser_login(browser, first, "alice")
    wizard.goto(f"{first.url}/studies/{slug}/participants/{code}/blocks/{period}")
    wizard.wait_for_selector('#wz-link[data-state="live"]')
    wizard.click("#wz-block-start")
    wizard.keyboard.press("n")
    wizard.wait_for_selector('#wz-trials li[data-position="1"][data-status="running"]')
    wizard.keyboard.press("a")
    wait_idle(wizard, 1)
    first.__exit__(None, None, None)
    wizard.wait_for_selector('#wz-link[data-state="offline"]')

    second = PinnedServer(settings, port).__enter__()  # a new process in all but name: nothing in memory
    try:
        wizard.wait_for_selector('#wz-link[data-state="live"]', timeout=20000)
        assert wizard.locator('#wz-trials li[data-position="1"]').get_attribute("data-status") == "running"
        timer = wizard.locator("#wz-timer").inner_text()
        assert timer != "0:00.0"  # counted from the trial's start in the database
        assert wizard.locator('#wz-log li[data-type="command.result"]').count() == 1
        press_until(wizard, "c", '#wz-trials li[data-position="1"][data-status="completed"]')
        press_until(wizard, "n", '#wz-trials li[data-position="2"][data-status="running"]')
        wizard.screenshot(path=str(artifacts / "wizard-after-restart.png"), full_page=True)
        with second.app.state.session_factory() as db:
            block = db.scalars(select(Block).where(Block.id == block_id)).one()
            assert [t.status for t in block.trials][:2] == ["completed", "running"]
            assert block.trials[0].ended_at is not None and block.trials[0].started_at is not None
            assert (block.trials[0].ended_at - block.trials[0].started_at).total_seconds() > 0
        # the simulated robot came back where the last command left it (45 degrees to the left)
        assert wizard.locator('[data-robot="heading_deg"]').inner_text() == "45"
    finally:
        wizard.context.close()
        second.__exit__(None, None, None)
