"""Deleting a whole study: a study with data goes only with its name typed, and then entirely (rows,
its event log, recordings) while another study's data and event chain stay; a running block refuses;
owners and admins only; a study with no participant goes at one click; audited."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import join_study, login, make_user

from study_app import recordings
from study_app.audit import Audit
from study_app.config import Settings
from study_app.devices.models import DevicePairing
from study_app.events.log import verify_chain
from study_app.events.models import Event
from study_app.questionnaire.models import Answer, Response
from study_app.studies import deletion, service
from study_app.studies.exceptions import ParticipantBusy, StudyError
from study_app.studies.models import Block, Participant, Study, Trial

from .test_delete_participant import count, demo  # noqa: F401  (demo: the fixture)


def test_a_study_with_data_goes_whole_and_only_when_named(db: Session, settings: Settings,
                                                          demo: Participant) -> None:  # noqa: F811
    study = demo.study
    other = service.create_study(db, design=service.load_preset("paper"), actor="t")
    kept = service.register_participant(db, study=other, actor="t", code="K01")
    study_id, other_id, slug = study.id, other.id, study.slug
    folder = recordings.study_dir(settings, study_id=study_id)
    assert any(p.is_file() for p in folder.rglob("*"))  # P01's recording
    before = {"participants": len(study.participants), "events": count(db, Event, Event.study_id == study_id),
              "responses": count(db, Response, Response.participant_id.in_([p.id for p in study.participants]))}
    assert before["participants"] == 4 and before["events"] > 0 and before["responses"] > 0
    assert count(db, Answer) > 0

    for wrong in ("", "Demo", "demo-study", f" {slug}x"):
        with pytest.raises(StudyError, match=f"type its name {slug}"):
            deletion.delete_study(db, settings, study=study, confirm=wrong, actor="alice")
    db.rollback()
    assert db.get(Study, study_id) is not None and folder.is_dir()

    counts = deletion.delete_study(db, settings, study=study, confirm=slug, actor="alice")
    assert counts["participants"] == 4 and counts["events"] == before["events"]
    assert counts["responses"] == before["responses"] and counts["recording_files"] > 0
    assert counts["device_pairings"] == 1
    db.expire_all()
    assert db.get(Study, study_id) is None
    assert count(db, Participant, Participant.study_id == study_id) == 0
    assert count(db, Event, Event.study_id == study_id) == 0
    assert count(db, DevicePairing, DevicePairing.study_id == study_id) == 0
    assert count(db, Response) == count(db, Response, Response.participant_id == kept.id)
    assert count(db, Answer) == 0  # the demo's answers (K01 has none)
    orphans = select(Block.id).where(~Block.participant_id.in_(select(Participant.id)))
    assert db.scalars(orphans).all() == [] and count(db, Trial, Trial.block_id.in_(orphans)) == 0
    assert not folder.exists()
    # The other study: untouched, its chain still verifies.
    assert db.get(Study, other_id) is not None and count(db, Event, Event.study_id == other_id) > 0
    assert verify_chain(db, study_id=other_id) is None
    audit = db.scalars(select(Audit).where(Audit.action == "study.delete")).one()
    assert audit.target == f"study:{slug}" and audit.details["participants"] == 4 and audit.actor == "alice"
    removed = db.scalars(select(Audit).where(Audit.action == "recordings.delete")).all()
    assert len(removed) == 4 and all(a.study_id is None for a in removed)  # kept, the study's id emptied


def test_a_running_block_or_camera_refuses(db: Session, settings: Settings) -> None:
    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    participant = service.register_participant(db, study=study, actor="t", code="P01")
    block = participant.blocks[0]
    with pytest.raises(ParticipantBusy, match="camera of P01's part 1 is on"):
        deletion.delete_study(db, settings, study=study, confirm=study.slug, actor="t",
                              busy_block_ids={block.id})
    block.status = "running"
    db.commit()
    with pytest.raises(ParticipantBusy, match="Part 1 of P01 is running"):
        deletion.delete_study(db, settings, study=study, confirm=study.slug, actor="t")
    db.rollback()
    assert db.get(Study, study.id) is not None


def test_the_route_owners_admins_and_confirmation(client: TestClient, db: Session) -> None:
    make_user(db, "olivia", "experimenter")
    make_user(db, "eric", "experimenter")
    make_user(db, "root", "admin")
    empty = service.create_study(db, design=service.load_preset("paper").model_copy(update={"slug": "trial-run"}),
                                 actor="t")
    used = service.create_study(db, design=service.load_preset("paper").model_copy(update={"slug": "pilot"}),
                                actor="t")
    service.register_participant(db, study=used, actor="t", code="P01")
    for study in (empty, used):
        join_study(db, study, "olivia", role="owner")
        join_study(db, study, "eric", role="experimenter")

    csrf = login(client, "eric")
    refused = client.post("/studies/trial-run/delete", data={"csrf_token": csrf}, follow_redirects=False)
    assert refused.status_code == 403 and "owner" in refused.text
    page = client.get("/studies/trial-run")
    assert 'id="delete-study"' not in page.text  # nothing offered to a non-owner

    csrf = login(client, "olivia")
    page = client.get("/studies/trial-run")
    assert 'action="/studies/trial-run/delete"' in page.text and 'name="confirm"' not in page.text.split(
        'id="delete-study"')[1]
    gone = client.post("/studies/trial-run/delete", data={"csrf_token": csrf}, follow_redirects=False)
    assert gone.status_code == 303 and gone.headers["location"] == "/studies"
    assert "Deleted the study" in client.get("/studies").text
    assert client.get("/studies/trial-run").status_code == 404

    unconfirmed = client.post("/studies/pilot/delete", data={"csrf_token": csrf, "confirm": "pilo"})
    assert unconfirmed.status_code == 400 and "type its name pilot to confirm" in unconfirmed.text
    assert client.get("/studies/pilot").status_code == 200

    csrf = login(client, "root")
    done = client.post("/studies/pilot/delete", data={"csrf_token": csrf, "confirm": "pilot"}, follow_redirects=False)
    assert done.status_code == 303
    db.expire_all()
    assert db.scalar(select(Study).where(Study.slug == "pilot")) is None
    assert [a.actor for a in db.scalars(select(Audit).where(Audit.action == "study.delete").order_by(Audit.id))] == [
        "olivia", "root"]
