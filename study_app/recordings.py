"""Where recordings live (only under the data dir) and how a participant's recordings are deleted."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from study_app.audit import record_audit
from study_app.clock import utcnow

RECORDING_SUFFIXES = (".avi", ".npz", ".json")
_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def recordings_root(settings: Any) -> Path:
    return Path(settings.data_dir) / "recordings"


def _safe(part: str) -> str:
    cleaned = _SAFE.sub("_", part).strip("._")
    if not cleaned:
        raise ValueError(f"{part!r} cannot name a recordings folder")
    return cleaned


def participant_dir(settings: Any, *, study_slug: str, participant_code: str) -> Path:
    return recordings_root(settings) / _safe(study_slug) / _safe(participant_code)


def recording_stem(settings: Any, *, study_slug: str, participant_code: str, period: int, block_id: int) -> Path:
    """A new recording's path without suffix: one per camera start, named by block and UTC time."""
    stamp = utcnow().strftime("%Y%m%dT%H%M%S%f")
    folder = participant_dir(settings, study_slug=study_slug, participant_code=participant_code)
    return folder / f"block{period}-{block_id}-{stamp}"


def list_recordings(settings: Any, *, study_slug: str, participant_code: str | None = None) -> list[Path]:
    """Stems of the finished recordings (those with landmarks and metadata written) of a study."""
    root = recordings_root(settings) / _safe(study_slug)
    if participant_code is not None:
        root = root / _safe(participant_code)
    if not root.is_dir():
        return []
    return sorted(p.with_suffix("") for p in root.rglob("*.json") if p.with_suffix(".npz").is_file())


def delete_participant_recordings(db: Session, settings: Any, *, study: Any, participant: Any, actor: str,
                                  experimenter_id: int | None = None, commit: bool = False) -> int:
    """Delete every recording (video, landmarks, metadata) of a participant; audited. Returns the
    number of files deleted. Commits the audit row if `commit`; else the caller's transaction holds
    it (a participant's deletion records it with the rest)."""
    folder = participant_dir(settings, study_slug=study.slug, participant_code=participant.code)
    files = [p for p in folder.rglob("*") if p.is_file()] if folder.is_dir() else []
    if folder.is_dir():
        shutil.rmtree(folder)
    record_audit(db, actor=actor, experimenter_id=experimenter_id, action="recordings.delete", study_id=study.id,
                 target=f"participant:{participant.code}", details={"files": len(files)})
    if commit:
        db.commit()
    return len(files)
