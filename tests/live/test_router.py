"""The live routes through the app: status without a model, offered videos only, a recorded block
listed and replayable, the camera page pairing and its frame socket, and deleting recordings (admins
only, audited, files gone from the data dir)."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import join_study, login, make_user

from study_app import recordings
from study_app.audit import Audit
from study_app.studies import membership
from study_app.studies import service as studies

from .test_pipeline import synthetic_video


def study_block(db: Session) -> tuple[str, str, int]:
    make_user(db, "root", "admin")
    make_user(db, "alice", "experimenter")
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="root")
    join_study(db, study, "alice")
    participant = studies.register_participant(db, study=study, actor="root", code="P01")
    return study.slug, participant.code, participant.blocks[0].id


def post(client: TestClient, csrf: str, path: str, body: dict[str, Any] | None = None) -> Any:
    return client.post(path, json=body or {}, headers={"X-CSRF-Token": csrf})


def wait_ended(client: TestClient, block_id: int) -> dict[str, Any]:
    for _ in range(100):
        status = client.get(f"/api/live/blocks/{block_id}").json()
        if status["session"]["source"]["ended"] and status["session"]["processed"] > 0:
            return status
        time.sleep(0.05)
    raise AssertionError("the video never ended")


def test_record_list_replay_and_delete(client: TestClient, db: Session, tmp_path: Path) -> None:
    slug, code, block_id = study_block(db)
    settings = client.app.state.settings  # type: ignore[attr-defined]
    settings.camera_video_dir = tmp_path / "videos"
    settings.camera_video_dir.mkdir()
    for subject in ("S1", "S2"):  # same file name in two folders: offered by their paths in the folder
        (settings.camera_video_dir / subject).mkdir()
        synthetic_video(settings.camera_video_dir / subject / "clip.avi", frames=12)
    csrf = login(client, "alice")

    status = client.get(f"/api/live/blocks/{block_id}").json()
    assert not status["models"]["predicts"] and status["session"] is None
    assert any("No gesture model" in m for m in status["models"]["messages"])
    assert status["videos"] == ["S1/clip.avi", "S2/clip.avi"]
    refused = post(client, csrf, f"/api/live/blocks/{block_id}/camera", {"source": str(Path(__file__))})
    assert refused.status_code == 400 and "not one of the videos" in refused.json()["detail"]

    assert post(client, csrf, f"/api/live/blocks/{block_id}/camera", {"source": "S2/clip.avi"}).status_code == 200
    status = wait_ended(client, block_id)
    assert status["session"]["processed"] > 0
    assert post(client, csrf, f"/api/live/blocks/{block_id}/camera/stop").json()["session"] is None

    participant = studies.get_participant(db, study=studies.get_study(db, slug=slug), code=code)
    folder = recordings.participant_dir(settings, study_id=participant.study_id, participant_id=participant.id)
    files = sorted(p.suffix for p in folder.iterdir())
    assert files == [".avi", ".json", ".npz"]
    name = next(folder.glob("*.json")).stem
    page = client.get(f"/studies/{slug}/participants/{code}/recordings")
    assert name in page.text and "rec-delete" in page.text  # for admins, owners and study experimenters
    replay = client.get(f"/api/live/recordings/{slug}/{code}/{name}").json()
    assert len(replay["mono_ns"]) == len(replay["pose"]) > 0
    assert {"camera.started", "camera.stopped"} <= {e["type"] for e in replay["events"]}
    frame = client.get(f"/api/live/recordings/{slug}/{code}/{name}/frames/0")
    assert frame.headers["content-type"] == "image/jpeg" and frame.content[:2] == b"\xff\xd8"

    delete = f"/studies/{slug}/participants/{code}/recordings/delete"
    membership.set_member_role(db, study=studies.get_study(db, slug=slug), username="alice", role="analyst", actor=None)
    assert "rec-delete" not in client.get(f"/studies/{slug}/participants/{code}/recordings").text
    assert client.post(delete, headers={"X-CSRF-Token": csrf}).status_code == 403  # a study analyst
    csrf = login(client, "root")
    response = client.post(delete, headers={"X-CSRF-Token": csrf}, follow_redirects=False)
    assert response.status_code == 303
    assert not folder.exists()
    audit = db.scalars(select(Audit).where(Audit.action == "recordings.delete")).one()
    assert audit.actor == "root" and audit.details["files"] == 3 and audit.details["participant_id"] == participant.id


def test_camera_page_pairs_and_streams_frames(client: TestClient, db: Session) -> None:
    import cv2

    slug, code, block_id = study_block(db)
    camera = TestClient(client.app)  # the participant's device: its own cookies, nobody logged in
    page = camera.get("/camera")
    device_code = page.text.split('id="camera-code">')[1].split("<")[0]
    csrf = login(client, "alice")
    paired = client.post(f"/studies/{slug}/participants/{code}/camera",
                         data={"pairing_code": device_code, "csrf_token": csrf}, follow_redirects=False)
    assert paired.status_code == 303 and "camera_paired=1" in paired.headers["location"]
    assert camera.get("/camera/status").json() == {"paired": True}

    assert post(client, csrf, f"/api/live/blocks/{block_id}/camera", {"source": "browser"}).status_code == 200
    source = client.app.state.live.sessions[block_id].source  # type: ignore[attr-defined]
    jpeg = bytes(cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1])
    with camera.websocket_connect("/ws/camera") as socket:
        assert socket.receive_json() == {"type": "status", "active": True, "fps": 15}
        for _ in range(3):
            socket.send_bytes(struct.pack(">d", 1000.0) + jpeg)
        socket.send_bytes(struct.pack(">d", 1000.0) + b"not a jpeg")
        assert socket.receive_json()["type"] == "error"
    assert source.slot.received == 3
    post(client, csrf, f"/api/live/blocks/{block_id}/camera/stop")


def test_an_unpaired_camera_socket_is_refused(client: TestClient) -> None:
    import pytest
    from starlette.websockets import WebSocketDisconnect

    client.get("/camera")
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect("/ws/camera") as socket:
        socket.receive_json()
    assert refused.value.code == 4403
