from __future__ import annotations

from sqlalchemy import update
from sqlalchemy.orm import Session

from study_app.events.log import append_event, verify_chain
from study_app.events.models import Event
from study_app.studies import service


def _study_with_events(db: Session, n: int) -> int:
    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    for i in range(n):
        append_event(db, study_id=study.id, type="test.tick", actor="t", payload={"i": i, "text": "ñ"})
    db.commit()
    return study.id


def test_sequence_numbers_and_chain(db: Session) -> None:
    study_id = _study_with_events(db, 5)
    events = db.query(Event).filter_by(study_id=study_id).order_by(Event.seq).all()
    assert [e.seq for e in events] == list(range(1, 7))  # study.created + 5
    assert all(later.prev_hash == earlier.hash for earlier, later in zip(events, events[1:], strict=False))
    assert verify_chain(db, study_id=study_id) is None


def test_edited_payload_is_detected(db: Session) -> None:
    study_id = _study_with_events(db, 5)
    db.execute(update(Event).where(Event.study_id == study_id, Event.seq == 4).values(payload={"i": 99}))
    db.commit()
    broken = verify_chain(db, study_id=study_id)
    assert broken is not None and broken.seq == 4 and "changed" in broken.reason


def test_deleted_row_is_detected(db: Session) -> None:
    study_id = _study_with_events(db, 5)
    db.query(Event).filter_by(study_id=study_id, seq=3).delete()
    db.commit()
    broken = verify_chain(db, study_id=study_id)
    assert broken is not None and broken.seq == 3 and "missing" in broken.reason


def test_rehashed_row_breaks_the_next_link(db: Session) -> None:
    """Editing a row and recomputing its own hash still breaks the following row's link."""
    from study_app.events.log import event_hash

    study_id = _study_with_events(db, 3)
    event = db.query(Event).filter_by(study_id=study_id, seq=2).one()
    event.actor = "mallory"
    event.hash = event_hash(
        prev_hash=event.prev_hash,
        study_id=event.study_id,
        seq=event.seq,
        wall_time=event.wall_time,
        mono_ns=event.mono_ns,
        actor=event.actor,
        type=event.type,
        participant_id=None,
        block_id=None,
        trial_id=None,
        payload=event.payload,
    )
    db.commit()
    broken = verify_chain(db, study_id=study_id)
    assert broken is not None and broken.seq == 3
