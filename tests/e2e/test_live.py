"""Model-assisted wizarding in real Chromium: a dataset clip of a `left` gesture plays as the camera,
the console shows the video with the skeleton and the model's suggestion, the wizard accepts it, the
simulated robot turns left, and the exported gesture dataset holds that labelled segment. And the
console without a model: it says so and stays a plain wizard console."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from live.fixtures import EveryFrameVideo, iri_root_or_skip, train_static_checkpoint
from support import LiveServer

from study_app.config import Settings

from .test_wizard_console import browser_login, setup_study_block


@pytest.fixture(scope="module")
def left_clip() -> Path:
    return iri_root_or_skip() / "S1" / "videos" / "left_1_1m_upper.avi"


def make_server(tmp_path: Path, **extra: Any) -> LiveServer:
    from study_app.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'live.sqlite3'}"
    upgrade(url)
    settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="live-secret",
                        enable_viser=False, robot_time_scale=20.0, **extra)
    return LiveServer(settings)


@pytest.fixture
def model_server(tmp_path: Path, left_clip: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[LiveServer]:
    checkpoint = train_static_checkpoint(left_clip.parents[2], tmp_path / "model")
    # The clip plays so that every frame is classified: a loaded machine dropping frames (a camera's
    # latest-frame-wins) changes which frames the briefly trained model sees, and its few `yes` frames
    # as the arm rises can then come in a row. tests/live covers dropping; this test covers the console.
    # Frames are stamped when offered (the static model and the hold count frames, not seconds): the
    # export matches the wizard's decision, stamped by the server, to the frames around it.
    monkeypatch.setattr("study_app.live.manager.source_from_spec",
                        lambda spec, video_speed=1.0: EveryFrameVideo(spec, clock="wall"))
    with make_server(tmp_path, gesture_static_checkpoint=checkpoint, camera=str(left_clip)) as live:
        yield live


def start_running_trial(page: Any, server: LiveServer, slug: str, code: str, period: int) -> None:
    page.goto(f"{server.url}/studies/{slug}/participants/{code}/blocks/{period}")
    page.wait_for_selector('#wz-link[data-state="live"]')
    page.click("#wz-block-start")
    page.wait_for_selector("#wz-block-status.running")
    page.keyboard.press("n")
    page.wait_for_selector('#wz-trials li[data-position="1"][data-status="running"]')


def test_a_left_clip_becomes_an_accepted_suggestion_and_training_data(browser: Any, model_server: LiveServer,
                                                                      artifacts: Path) -> None:
    server = model_server
    slug, code, period, block_id = setup_study_block(server, "gestures")
    wizard = browser_login(browser, server, "alice")
    start_running_trial(wizard, server, slug, code, period)
    wizard.wait_for_selector('#live-model[data-predicts="1"]')
    wizard.select_option("#live-source", "default")
    wizard.click("#live-start")

    wizard.wait_for_selector("#wz-suggestion:not([hidden])", timeout=30000)
    assert wizard.locator("#wz-sugg-gesture").inner_text() == "left"
    assert wizard.locator("#wz-sugg-command").inner_text() == "turn_left"
    wizard.wait_for_function("() => window.liveConsole.lastFrame && window.liveConsole.lastFrame.pose")
    wizard.locator("#live-panel").scroll_into_view_if_needed()
    wizard.screenshot(path=str(artifacts / "live-suggestion.png"), full_page=True)
    wizard.keyboard.press("Enter")
    wizard.wait_for_selector("#wz-suggestion[hidden]", state="attached")
    wizard.wait_for_selector('#wz-log li[data-type="command.result"]', timeout=20000)
    final_deg = math.degrees(server.app.state.wizard.robot.state().heading_rad)
    assert final_deg > 10, final_deg  # turned left (counter-clockwise)
    # The page shows the robot's state as its updates arrive: the last one may follow the result.
    wizard.wait_for_function(
        "want => Math.abs(parseFloat(document.querySelector('[data-robot=\"heading_deg\"]').textContent) - want) < 3",
        arg=final_deg, timeout=5000)

    wizard.wait_for_selector('#live-state:text("video: ended")', timeout=20000)
    wizard.click("#live-stop")
    wizard.wait_for_selector('#live-state[data-state="off"]')

    from study_app.live.export import export_gestures

    out = server.app.state.settings.data_dir.parent / "exported"
    with server.app.state.session_factory() as db:
        dataset = export_gestures(db, server.app.state.settings, study_slug=slug, out=out)
    rows = dataset.manifest.to_dict("records")
    assert [(r["subject"], r["gesture"], r["kind"]) for r in rows] == [(code, "left", "static")]
    assert rows[0]["n_frames"] >= 3
    from gesture_model.datasets import GestureDataset

    reloaded = GestureDataset.load(out)
    assert reloaded.pose[rows[0]["clip_id"]].shape == (rows[0]["n_frames"], 33, 4)

    # The report's wizard-model agreement reads the same decision events.
    from study_app.reports.service import agreement_from_events
    from study_app.studies.service import get_study

    with server.app.state.session_factory() as db:
        agreement = agreement_from_events(db, study=get_study(db, slug=slug))
    assert agreement is not None and agreement["n"] == 1 and agreement["acceptance_rate"] == 1.0


def test_the_console_works_without_a_model(browser: Any, tmp_path: Path, left_clip: Path, artifacts: Path) -> None:
    with make_server(tmp_path, camera=str(left_clip)) as server:
        slug, code, period, _ = setup_study_block(server, "gestures")
        wizard = browser_login(browser, server, "alice")
        start_running_trial(wizard, server, slug, code, period)
        wizard.wait_for_selector('#live-model[data-predicts="0"]')
        assert "No gesture model" in wizard.locator("#live-model").inner_text()
        wizard.click("#live-start")  # the video and skeleton still show, and nothing is suggested
        wizard.wait_for_function("() => window.liveConsole.frames > 3", timeout=20000)
        wizard.click('#wz-buttons button[data-command="turn_left"]')
        wizard.wait_for_selector('#wz-log li[data-type="command.result"]', timeout=20000)
        assert wizard.locator("#wz-suggestion").is_hidden()
        wizard.screenshot(path=str(artifacts / "live-no-model.png"), full_page=True)

        # The block's recording replays with its events in step.
        wizard.click("#live-stop")
        wizard.wait_for_selector('#live-state[data-state="off"]')
        wizard.click("#live-panel a[href$='/recordings']")
        wizard.click("[data-replay]")
        wizard.wait_for_selector('#replay-events li:has-text("camera.started")')
        wizard.click("#replay-play")
        wizard.wait_for_selector('#replay-events li.current:has-text("command.result")', timeout=15000)
        wizard.screenshot(path=str(artifacts / "live-replay.png"), full_page=True)
