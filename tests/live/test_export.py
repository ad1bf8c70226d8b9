"""export-gestures: which decisions become clips, with which label and frames; the CLI end to end on
a recorded block (synthetic landmarks, real event log)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.orm import Session

from study_app import recordings
from study_app.config import Settings
from study_app.events.log import append_event
from study_app.live.export import executed_gesture, export_gestures
from study_app.live.recorder import BlockRecorder
from study_app.studies import service as studies
from study_app.studies.models import Participant


@pytest.mark.parametrize(("payload", "gesture"), [
    ({"decision": "accept", "gesture": "left", "command": "turn_left"}, "left"),
    ({"decision": "auto_accept", "gesture": "stop", "command": "stop"}, "stop"),
    ({"decision": "override", "gesture": "left", "command": "turn_right"}, "right"),  # what the wizard saw
    ({"decision": "override", "gesture": "left", "command": "move_closer"}, None),  # no gesture asks for it
    ({"decision": "reject", "gesture": "left", "command": None}, None),
    ({"decision": "superseded", "gesture": "left"}, None),
])
def test_executed_gesture(payload: dict[str, str | None], gesture: str | None) -> None:
    assert executed_gesture(payload) == gesture


def record_block(settings: Settings, participant: Participant, block_id: int, start_ns: int, frames: int) -> None:
    stem = recordings.recording_stem(settings, study_id=participant.study_id, participant_id=participant.id,
                                     period=1, block_id=block_id)
    recorder = BlockRecorder(stem, {"block_id": block_id, "study": participant.study.slug,
                                    "participant": participant.code}, fps=10.0)
    rgb = np.zeros((48, 64, 3), np.uint8)
    for index in range(frames):  # 10 fps; nobody in view in the first 5 frames
        pose = np.full((33, 4), index / 100, np.float32)
        recorder.write(rgb, start_ns + index * 100_000_000, pose if index >= 5 else None, index >= 5)
    recorder.close()


def test_export_cuts_segments_around_decisions(db: Session, settings: Settings, tmp_path: Path) -> None:
    GestureDataset = pytest.importorskip("gesture_model.datasets").GestureDataset

    study = studies.create_study(db, design=studies.load_preset("paper"), actor="t")
    participant = studies.register_participant(db, study=study, actor="t", code="P03")
    block = participant.blocks[0]
    start = 1_000_000_000_000
    record_block(settings, participant, block.id, start, frames=60)  # 6 s
    decisions = [  # at 3 s (accepted left, suggested 0.5 s before), 4 s (rejected), 5.5 s (override)
        (start + 3_000_000_000, {"decision": "accept", "gesture": "left", "command": "turn_left",
                                 "decision_latency_ms": 500.0}),
        (start + 4_000_000_000, {"decision": "reject", "gesture": "yes", "command": None,
                                 "decision_latency_ms": 100.0}),
        (start + 5_500_000_000, {"decision": "override", "gesture": "yes", "command": "no",
                                 "decision_latency_ms": 0.0}),
    ]
    for mono, payload in decisions:
        append_event(db, study_id=study.id, type="prediction.decision", actor="alice", payload=payload,
                     participant_id=participant.id, block_id=block.id, mono=mono)
    db.commit()

    dataset = export_gestures(db, settings, study_slug=study.slug, out=tmp_path / "out", pre_s=1.0, post_s=0.5)
    rows = dataset.manifest.to_dict("records")
    assert [(r["subject"], r["gesture"], r["kind"]) for r in rows] == [("P03", "left", "static"),
                                                                       ("P03", "no", "dynamic")]
    # left: suggested at 2.5 s -> frames 1.5 .. 3.0 s; no: at 5.5 s -> 4.5 .. 5.9 s (the recording's end)
    assert [r["n_frames"] for r in rows] == [16, 15]
    reloaded = GestureDataset.load(tmp_path / "out")
    first = reloaded.pose[rows[0]["clip_id"]]
    assert np.allclose(first[:, 0, 0], np.arange(15, 31) / 100)
    assert rows[0]["fps"] == pytest.approx(10.0, rel=0.01)


def test_cli_export_gestures(db: Session, settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    from study_app import cli
    from study_app.config import get_settings

    study = studies.create_study(db, design=studies.load_preset("paper"), actor="t")
    studies.register_participant(db, study=study, actor="t", code="P01")
    monkeypatch.setenv("STUDY_APP_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("STUDY_APP_DATABASE_URL", settings.resolved_database_url())
    get_settings.cache_clear()
    try:
        assert cli.main(["export-gestures", study.slug, str(tmp_path / "ds")]) == 0
        assert "0 clips" in capsys.readouterr().out
        assert cli.main(["export-gestures", "no-such-study", str(tmp_path / "ds2")]) == 2
        assert cli.build_parser().parse_args(["serve", "--camera", "clip.avi"]).camera == "clip.avi"
    finally:
        get_settings.cache_clear()

