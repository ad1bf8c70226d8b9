"""The console's 3D view shows the participant's skeleton in real Chromium: a dataset clip plays as the
camera, the viser scene gets MediaPipe's body in front of the robot (drawn in the skeleton's green),
and stopping the camera takes it away again."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live.fixtures import iri_root_or_skip
from support import LiveServer, free_port

from study_app.config import Settings
from study_app.robot.scene import SKELETON_COLOR

from .test_live import start_running_trial
from .test_wizard_console import browser_login, setup_study_block


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    pytest.importorskip("mediapipe", reason="the skeleton needs the pose extra (MediaPipe)")
    from study_app.migrate import upgrade

    clip = iri_root_or_skip() / "S1" / "videos" / "left_2_4m_full.avi"  # the whole body in view
    url = f"sqlite:///{tmp_path / 'live.sqlite3'}"
    upgrade(url)
    settings = Settings(data_dir=tmp_path / "data", database_url=url, secret_key="live-secret",
                        enable_viser=True, viser_port=free_port(), robot_time_scale=20.0, camera=str(clip))
    with LiveServer(settings) as live:
        yield live


def green_pixels(page: Any) -> int:
    """Pixels of the 3D view in the skeleton's colour."""
    import cv2

    png = page.locator("#wz-viser").screenshot()
    rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return int((np.abs(rgb.astype(int) - np.array(SKELETON_COLOR)).max(axis=2) < 40).sum())


def wait_for(condition: Any, timeout_s: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return False


def test_the_3d_view_shows_the_participants_skeleton(browser: Any, server: LiveServer, artifacts: Path) -> None:
    slug, code, period, _ = setup_study_block(server, "gestures")
    scene = server.app.state.robot_scene
    wizard = browser_login(browser, server, "alice")
    # Headless Chromium draws viser's WebGL scene in software: on a loaded machine a frame of it can keep
    # the renderer busy for seconds, and every action waits for the renderer. The waits are conditions,
    # so a long budget costs nothing when the machine is quiet.
    wizard.set_default_timeout(60000)
    start_running_trial(wizard, server, slug, code, period)
    wizard.frame_locator("#wz-viser").locator("canvas").first.wait_for()

    # The camera is started before the 3D view is scrolled into view: an iframe out of view is not
    # drawn, so the click does not queue behind the scene's rendering.
    wizard.select_option("#live-source", "default")
    wizard.click("#live-start")
    wizard.wait_for_selector('#live-state[data-state="on"]')
    wizard.locator("#wz-viser").scroll_into_view_if_needed()
    assert wait_for(lambda: scene._skeleton_points is not None and scene._skeleton_points.visible)
    points = np.asarray(scene._skeleton_points.points)
    hips = points[[23, 24]].mean(axis=0)
    assert np.allclose(hips[:2], scene.participant_xy, atol=0.1)  # in front of the robot, where it stands
    assert abs(float(points[:, 2].min())) < 0.05 and 1.3 < float(points[0, 2]) < 2.0  # feet down, nose up
    assert wait_for(lambda: green_pixels(wizard) > 150), green_pixels(wizard)  # without it: the panel's icon, ~16
    wizard.screenshot(path=str(artifacts / "live-viser-skeleton.png"), full_page=True)

    wizard.click("#live-stop")
    wizard.wait_for_selector('#live-state[data-state="off"]')
    assert not scene._skeleton_points.visible and scene._placeholder.visible
    wizard.context.close()
