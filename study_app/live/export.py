"""The recorded blocks of a study as a gesture_model dataset (`study-app export-gestures STUDY OUT`,
in study_app.cli.exports).

Every wizard decision on a model suggestion that executed a command (accept, auto-accept, override)
becomes one clip: the recorded landmarks from `pre_s` seconds before the suggestion reached the
server to `post_s` after, labelled with the gesture of the command the wizard executed (the suggested
gesture when accepted; for an override, the gesture that asks for the wizard's command), with the
participant code as the subject. `gesture-model train --data OUT ...` retrains on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from study_app import recordings
from study_app.events.models import Event
from study_app.live.recorder import Recording
from study_app.robot.commands import COMMAND_SPECS, CommandName
from study_app.studies.models import Participant

EXECUTED = ("accept", "auto_accept", "override")
MIN_FRAMES = 3


@dataclass(frozen=True)
class Segment:
    subject: str
    gesture: str
    kind: str
    recording: str
    seq: int
    pose: np.ndarray
    fps: float


def executed_gesture(payload: dict[str, Any]) -> str | None:
    """The gesture whose command the wizard executed, or None (rejected, or a command no gesture asks for)."""
    decision = payload.get("decision")
    if decision in ("accept", "auto_accept"):
        return str(payload.get("gesture") or "") or None
    if decision == "override" and payload.get("command"):
        try:
            spec = COMMAND_SPECS[CommandName(payload["command"])]
        except (ValueError, KeyError):
            return None
        return spec.gestures[0] if spec.gestures else None
    return None


def segments_of(recording: Recording, decisions: list[Event], *, subject: str, pre_s: float,
                post_s: float) -> list[Segment]:
    from gesture_model.datasets import kind_of

    out = []
    for event in decisions:
        gesture = executed_gesture(event.payload)
        kind = kind_of(gesture) if gesture else None
        if gesture is None or kind is None:
            continue
        received = int(event.mono_ns - float(event.payload.get("decision_latency_ms") or 0.0) * 1e6)
        keep = ((recording.mono_ns >= received - pre_s * 1e9) & (recording.mono_ns <= received + post_s * 1e9)
                & recording.detected)
        if keep.sum() < MIN_FRAMES:
            continue
        times = recording.mono_ns[keep] / 1e9
        fps = (len(times) - 1) / (times[-1] - times[0]) if times[-1] > times[0] else 0.0
        out.append(Segment(subject, gesture, kind, recording.video.stem, event.seq, recording.pose[keep], fps))
    return out


def export_gestures(db: Session, settings: Any, *, study_slug: str, out: str | Path, pre_s: float = 2.0,
                    post_s: float = 0.5) -> Any:
    """Write the dataset into `out`; returns the gesture_model GestureDataset written."""
    import pandas as pd

    from gesture_model.datasets import MANIFEST_COLUMNS, GestureDataset, clip_id_for
    from study_app.studies.service import DELETED, get_study

    if pre_s < 0 or post_s < 0 or pre_s + post_s <= 0:
        raise ValueError("pre_s and post_s must not be negative and must span some time")
    study = get_study(db, slug=study_slug)
    rows, pose = [], {}
    # A deleted participant (consent withdrawn) has no recordings left; left out here all the same.
    participants = db.scalars(select(Participant).where(Participant.study_id == study.id,
                                                        Participant.status != DELETED).order_by(Participant.id))
    for participant in participants:
        for stem in recordings.list_recordings(settings, study_id=study.id, participant_id=participant.id):
            recording = Recording.load(stem)
            decisions = list(db.scalars(select(Event).where(
                Event.block_id == int(recording.meta["block_id"]), Event.type == "prediction.decision",
                Event.mono_ns >= int(recording.mono_ns[0]), Event.mono_ns <= int(recording.mono_ns[-1]) + int(5e9),
            ).order_by(Event.seq)))
            for number, segment in enumerate(segments_of(recording, decisions, subject=participant.code,
                                                         pre_s=pre_s, post_s=post_s), start=1):
                clip_id = clip_id_for(participant.code, segment.kind,
                                      f"{segment.gesture}_{number}_{segment.recording}-e{segment.seq}")
                pose[clip_id] = segment.pose.astype(np.float32)
                rows.append({"clip_id": clip_id, "subject": participant.code, "gesture": segment.gesture,
                             "kind": segment.kind, "repetition": number, "distance_m": 0, "framing": "live",
                             "source": f"{segment.recording}.avi", "n_frames": len(segment.pose),
                             "fps": round(segment.fps, 3)})
    dataset = GestureDataset(manifest=pd.DataFrame(rows, columns=list(MANIFEST_COLUMNS)), pose=pose,
                             info={"source": f"study-app export-gestures {study.slug}", "pose": "live",
                                   "segment": {"pre_s": pre_s, "post_s": post_s}})
    dataset.save(out)
    return dataset
