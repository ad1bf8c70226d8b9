"""One storage place per participant: recordings are kept by study and participant id, so codes that an
old sanitiser folded together (`P01`, `P01_`, `_P01`) never read or delete each other's data; and
recordings of the old `<slug>/<code>/` layout move to the new one once."""

from __future__ import annotations

import html
import logging
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import LiveServer, http_login, make_user

from study_app import recordings
from study_app.audit import Audit
from study_app.config import Settings
from study_app.live.recorder import BlockRecorder
from study_app.studies import service
from study_app.studies.models import Block, Participant, Study


def legacy_participant(db: Session, study: Study, code: str, slot: int) -> Participant:
    """A participant with a code from before the rules (`P01_`), written directly as an earlier version
    could have: register_participant refuses such codes now."""
    conditions = study.conditions
    participant = Participant(study_id=study.id, code=code, slot=slot, condition_order=[c.code for c in conditions],
                              blocks=[Block(condition=c, period=i, task_order=[])
                                      for i, c in enumerate(conditions, start=1)])
    db.add(participant)
    db.commit()
    return participant


def record(stem: Path, participant: Participant, shade: int, frames: int = 5) -> Path:
    """A finished recording at `stem` with the real recorder; each participant's video has its own shade."""
    block = participant.blocks[0]
    recorder = BlockRecorder(stem, {"block_id": block.id, "study_id": participant.study_id,
                                    "participant_id": participant.id, "participant": participant.code}, fps=10.0)
    for index in range(frames):
        recorder.write(np.full((48, 64, 3), shade, np.uint8), 10**12 + index * 10**8,
                       np.full((33, 4), 0.5, np.float32), True)
    recorder.close()
    return stem


def record_for(settings: Settings, participant: Participant, shade: int) -> Path:
    block = participant.blocks[0]
    stem = recordings.recording_stem(settings, study_id=participant.study_id, participant_id=participant.id,
                                     period=block.period, block_id=block.id)
    return record(stem, participant, shade)


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_p01_p01_and_legacy_codes_never_reach_each_others_data(settings: Settings, db: Session) -> None:
    make_user(db, "root", "admin")
    study = service.create_study(db, design=service.load_preset("paper"), actor="root")
    slug = study.slug
    with LiveServer(settings) as server:
        cookie, csrf = http_login(server.url, "root")
        with httpx.Client(base_url=server.url, headers={"Cookie": cookie}, timeout=30) as http:
            register = f"/studies/{slug}/participants"
            assert http.post(register, data={"code": "P01", "csrf_token": csrf}).status_code == 303
            # With the rules, p01 is P01 and the separator forms cannot be registered.
            for typed, rule in [("p01", "P01 is already registered in this study (codes ignore case"),
                                ("P01_", "cannot start or end with"), ("_P01", "cannot start or end with")]:
                refused = http.post(register, data={"code": typed, "csrf_token": csrf})
                assert refused.status_code == 400 and rule in html.unescape(refused.text)
            db.expire_all()
            assert list(db.scalars(select(Participant.code))) == ["P01"]

            # A database from before migration 0005 can hold such codes: each gets its own folder.
            people = {"P01": service.get_participant(db, study=study, code="P01"),
                      "P01_": legacy_participant(db, study, "P01_", slot=2),
                      "_P01": legacy_participant(db, study, "_P01", slot=3)}
            stems = {code: record_for(settings, p, shade) for (code, p), shade in zip(people.items(), (40, 120, 200),
                                                                                       strict=True)}
            folders = {code: stem.parent for code, stem in stems.items()}
            assert len(set(folders.values())) == 3
            assert folders["_P01"] == settings.data_dir / "recordings" / f"study-{study.id}" / \
                f"participant-{people['_P01'].id}"

            def video(code: str, name: str) -> httpx.Response:
                return http.get(f"/api/live/recordings/{slug}/{code}/{name}/video")

            for code, participant in people.items():
                page = http.get(f"/studies/{slug}/participants/{code}/recordings")
                assert page.status_code == 200
                assert stems[code].name in page.text
                assert not any(stems[o].name in page.text for o in people if o != code)
                replay = http.get(f"/api/live/recordings/{slug}/{code}/{stems[code].name}").json()
                assert replay["meta"]["participant_id"] == participant.id
                assert video(code, stems[code].name).content == stems[code].with_suffix(".avi").read_bytes()
                for other in people:
                    if other != code:  # another participant's recording through this one's URL: not found
                        assert video(code, stems[other].name).status_code == 404
                        assert http.get(f"/api/live/recordings/{slug}/{code}/{stems[other].name}").status_code == 404
            # p01 in a URL is P01 (one participant, one folder), never another's.
            assert video("p01", stems["P01"].name).content == stems["P01"].with_suffix(".avi").read_bytes()

            kept = {code: folder_bytes(folders[code]) for code in ("P01", "P01_")}
            served = {code: video(code, stems[code].name).content for code in kept}
            deleted = http.post(f"/studies/{slug}/participants/_P01/delete",
                                data={"confirm": "_P01", "csrf_token": csrf}, follow_redirects=True)
            assert deleted.status_code == 200 and "Deleted the personal data of _P01: 3 recording files" in deleted.text

            assert not folders["_P01"].exists()
            assert video("_P01", stems["_P01"].name).status_code == 404
            for code in kept:
                assert folder_bytes(folders[code]) == kept[code]
                assert video(code, stems[code].name).content == served[code]
                assert http.get(f"/studies/{slug}/participants/{code}/recordings").text.count(stems[code].name) >= 1

    db.expire_all()
    statuses = {p.code: p.status for p in db.scalars(select(Participant))}
    assert statuses["_P01"] == "deleted" and statuses["P01"] != "deleted" and statuses["P01_"] != "deleted"
    removal = db.scalars(select(Audit).where(Audit.action == "recordings.delete")).one()
    assert removal.target == "participant:_P01" and removal.actor == "root"
    assert removal.details == {"participant_id": people["_P01"].id, "code": "_P01", "files": 3,
                               "folder": f"study-{study.id}/participant-{people['_P01'].id}"}
    assert db.scalars(select(Audit.target).where(Audit.action == "participant.delete")).one() == "participant:_P01"


def test_ids_only_name_a_folder(settings: Settings) -> None:
    for bad in ("1", "../1", 0, -3, True, 1.0):
        with pytest.raises(ValueError, match="positive integer"):
            recordings.participant_dir(settings, study_id=1, participant_id=bad)  # type: ignore[arg-type]


# ---------------------------------------------------------------- the layout before ids


def old_stem(settings: Settings, slug: str, folder: str, participant: Participant) -> Path:
    """Where an earlier version put a recording: `<slug>/<sanitised code>/block<period>-<block id>-<time>`."""
    block = participant.blocks[0]
    return settings.data_dir / "recordings" / slug / folder / f"block{block.period}-{block.id}-20260101T000000000000"


def test_recordings_of_the_old_layout_move_once_at_start(settings: Settings, db: Session,
                                                         caplog: pytest.LogCaptureFixture) -> None:
    from study_app.main import create_app

    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    p01 = service.register_participant(db, study=study, actor="t", code="P01")
    p02 = service.register_participant(db, study=study, actor="t", code="P02")
    p01_ = legacy_participant(db, study, "P01_", slot=3)
    withdrawn = service.register_participant(db, study=study, actor="t", code="P04")
    service.delete_participant(db, settings, participant=withdrawn, actor="t")
    old = settings.data_dir / "recordings" / study.slug
    # The bug's case: P01 and P01_ both recorded into the folder "P01"; the block id tells them apart.
    mine = record(old_stem(settings, study.slug, "P01", p01), p01, 40)
    theirs = record(old_stem(settings, study.slug, "P01", p01_), p01_, 120)
    second = record(old_stem(settings, study.slug, "P02", p02), p02, 200)
    (old / "P02" / "notes.txt").write_text("only P02 maps to this folder")
    (old / "P01" / "stray.txt").write_text("P01 or P01_? nobody can tell")
    kept_back = record(old_stem(settings, study.slug, "P04", withdrawn), withdrawn, 90)
    unknown = settings.data_dir / "recordings" / "no-such-study" / "P09" / "clip.avi"
    unknown.parent.mkdir(parents=True)
    unknown.write_bytes(b"kept")
    before = {p: p.read_bytes() for p in [*(mine.with_suffix(s) for s in recordings.RECORDING_SUFFIXES),
                                          theirs.with_suffix(".avi"), second.with_suffix(".avi")]}

    with caplog.at_level(logging.INFO, logger="study_app.recordings"), TestClient(create_app(settings)):
        pass  # the app's start moves them

    def names(participant: Participant) -> list[str]:
        return [s.name for s in recordings.list_recordings(settings, study_id=study.id, participant_id=participant.id)]

    assert names(p01) == [mine.name] and names(p01_) == [theirs.name] and names(p02) == [second.name]
    new_p01 = recordings.participant_dir(settings, study_id=study.id, participant_id=p01.id)
    for path, content in before.items():
        owner = {mine.name: p01, theirs.name: p01_, second.name: p02}[path.stem]
        target = recordings.participant_dir(settings, study_id=study.id, participant_id=owner.id) / path.name
        assert target.read_bytes() == content
    assert (recordings.participant_dir(settings, study_id=study.id, participant_id=p02.id) / "notes.txt").exists()
    left_over = sorted(p.name for p in old.rglob("*") if p.is_file())
    assert left_over == sorted(["stray.txt", *(kept_back.name + s for s in recordings.RECORDING_SUFFIXES)])
    assert names(withdrawn) == []  # never given back to a participant who withdrew
    assert not (old / "P02").exists() and unknown.read_bytes() == b"kept"
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert f"moved 3 files of participant P01 (id {p01.id})" in logged and str(new_p01) in logged
    assert f"moved 3 files of participant P01_ (id {p01_.id})" in logged
    warning = next(r.getMessage() for r in caplog.records
                   if r.levelno == logging.WARNING and f"1 files in {old / 'P01'} stay" in r.getMessage())
    assert f"P01 (id {p01.id}), P01_ (id {p01_.id})" in warning and "by hand" in warning
    assert any("no study 'no-such-study'" in r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert f"of participant P04 (id {withdrawn.id}), whose personal data was deleted" in logged

    again = recordings.move_legacy_recordings(db, settings)  # idempotent: nothing more to move, nothing lost
    assert again.moved == [] and sorted(p.name for p in again.left) == sorted(["clip.avi", *left_over])
    assert names(p01) == [mine.name]


def test_a_slug_that_looks_like_a_new_folder_is_still_moved(settings: Settings, db: Session) -> None:
    first = service.create_study(db, design=service.load_preset("paper"), actor="t")
    mine = service.register_participant(db, study=first, actor="t", code="P01")
    design = service.load_preset("paper").model_copy(update={"slug": f"study-{first.id}"})
    other = service.create_study(db, design=design, actor="t")
    theirs = service.register_participant(db, study=other, actor="t", code="P01")
    kept = record_for(settings, mine, 40)  # new layout: recordings/study-<first id>/participant-<id>/
    old = record(old_stem(settings, other.slug, "P01", theirs), theirs, 120)  # old: recordings/study-<first id>/P01/
    assert kept.parent.parent == old.parent.parent
    assert [s.name for s in recordings.list_recordings(settings, study_id=first.id)] == [kept.name]

    moved = recordings.move_legacy_recordings(db, settings)

    assert len(moved.moved) == 3 and moved.left == []
    assert [s.name for s in recordings.list_recordings(settings, study_id=other.id)] == [old.name]
    assert [s.name for s in recordings.list_recordings(settings, study_id=first.id)] == [kept.name]


def test_db_upgrade_moves_old_recordings_too(settings: Settings, db: Session, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from study_app import cli
    from study_app.config import get_settings

    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    p01 = service.register_participant(db, study=study, actor="t", code="P01")
    stem = record(old_stem(settings, study.slug, "P01", p01), p01, 40)
    monkeypatch.setenv("STUDY_APP_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("STUDY_APP_DATABASE_URL", settings.resolved_database_url())
    get_settings.cache_clear()
    try:
        assert cli.main(["db", "upgrade"]) == 0
    finally:
        get_settings.cache_clear()
    assert "Recordings: 3 files moved to the layout by ids." in capsys.readouterr().out
    assert [s.name for s in recordings.list_recordings(settings, study_id=study.id, participant_id=p01.id)] == \
        [stem.name]
    assert not (settings.data_dir / "recordings" / study.slug).exists()
