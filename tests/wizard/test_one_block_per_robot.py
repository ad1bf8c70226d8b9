"""One running block per robot: a second block, of any participant or study, cannot start on the
robot while one runs (the refusal names the running block and where to end it); the database's
own index refuses a second running block that got past the check; other robots are not held."""

from __future__ import annotations

import pytest
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from support import make_user

from study_app.studies import service as studies
from study_app.studies.models import Block
from study_app.wizard import service
from study_app.wizard.exceptions import RobotBusy


def _two_participants(db: Session) -> tuple[list[int], list[int], str]:
    make_user(db, "alice", "experimenter")
    first = studies.create_study(db, design=studies.load_preset("paper"), actor="alice")
    second = studies.create_study(db, design=studies.load_preset("paper").model_copy(update={"slug": "pilot"}),
                                  actor="alice")
    p1 = studies.register_participant(db, study=first, actor="alice", code="P01")
    p2 = studies.register_participant(db, study=second, actor="alice", code="P01")
    return [b.id for b in p1.blocks], [b.id for b in p2.blocks], first.slug


def test_a_second_block_waits_for_the_robot(db: Session) -> None:
    mine, theirs, slug = _two_participants(db)
    service.start_block(db, block_id=mine[0], actor="alice")
    db.commit()
    with pytest.raises(RobotBusy) as refused:
        service.start_block(db, block_id=theirs[0], actor="alice")
    db.rollback()
    message = str(refused.value)
    assert f"Part 1 of P01 in study {slug!r}" in message and "robot 'robot'" in message
    assert f"/studies/{slug}/participants/P01/blocks/1" in message
    assert db.get(Block, theirs[0]).status == "pending"  # type: ignore[union-attr]

    # Another robot (another lab's server on the same database) is not held.
    service.start_block(db, block_id=theirs[0], actor="alice", robot="lab-2")
    db.commit()
    service.complete_block(db, block_id=theirs[0], actor="alice", force=True)
    service.complete_block(db, block_id=mine[0], actor="alice", force=True)
    db.commit()
    service.start_block(db, block_id=theirs[1], actor="alice")  # the robot is free again
    db.commit()
    assert db.get(Block, theirs[1]).robot == "robot"  # type: ignore[union-attr]


def test_the_database_refuses_two_running_blocks_on_one_robot(db: Session) -> None:
    mine, theirs, _ = _two_participants(db)
    service.start_block(db, block_id=mine[0], actor="alice")
    db.commit()
    # As if a second server had started its block in the same instant, past the check.
    other = db.get(Block, theirs[0])
    assert other is not None
    other.status, other.robot = "running", "robot"
    with pytest.raises(IntegrityError):
        db.commit()
    db.rollback()
