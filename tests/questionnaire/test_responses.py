"""Opening questionnaires, saving answers (time, change count), idempotent submission, events and audit."""

from __future__ import annotations

from datetime import UTC

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from support import end_blocks

from study_app.audit import Audit
from study_app.clock import utcnow
from study_app.devices import service as pairing
from study_app.events.log import verify_chain
from study_app.events.models import Event
from study_app.questionnaire import service
from study_app.questionnaire.exceptions import (
    AnswerInvalid,
    QuestionnaireConflict,
    ResponseClosed,
    ResponseNotFound,
    SubmissionMissingAnswers,
)
from study_app.questionnaire.library import get_instrument
from study_app.questionnaire.models import Answer, Response
from study_app.questionnaire.schemas import AnswerIn
from study_app.studies import service as studies

KIRBY = get_instrument("kirby_hri")


def _setup(db: Session, *, ended: bool = True):  # type: ignore[no-untyped-def]
    """A paper study, two participants (their blocks run, unless `ended` is False) and a tablet
    paired to the first."""
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="t")
    first = studies.register_participant(db, study=study, actor="t")
    second = studies.register_participant(db, study=study, actor="t")
    if ended:
        end_blocks(db, first)
        end_blocks(db, second)
    new = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    device = pairing.pair_to_participant(
        db, kind="tablet", study=study, participant=first, code=new.pairing.code or "", actor="alice"
    )
    return study, first, second, device


def _events(db: Session, type_: str) -> list[Event]:
    return list(db.scalars(select(Event).where(Event.type == type_).order_by(Event.seq)))


def test_opening_follows_the_design_and_is_idempotent(db: Session) -> None:
    study, first, _, device = _setup(db)
    opened = service.open_questionnaires(db, study=study, participant=first, moment="block-1", actor="alice")
    assert [r.instrument_id for r in opened.created] == ["kirby_hri"]
    again = service.open_questionnaires(db, study=study, participant=first, moment="block-1", actor="alice")
    assert again.created == [] and [r.id for r in again.already_open] == [opened.created[0].id]
    end = service.open_questionnaires(db, study=study, participant=first, moment="end", actor="alice")
    assert [r.instrument_id for r in end.created] == ["demographics"] and end.created[0].block_id is None
    assert opened.created[0].block_id == first.blocks[0].id
    assert len(_events(db, "questionnaire.opened")) == 2
    assert db.scalar(select(func.count()).select_from(Audit).where(Audit.action == "questionnaire.open")) == 3
    with pytest.raises(QuestionnaireConflict, match="no block 3"):
        service.open_questionnaires(db, study=study, participant=first, moment="block-3", actor="alice")
    with pytest.raises(QuestionnaireConflict, match="Unknown moment"):
        service.open_questionnaires(db, study=study, participant=first, moment="lunch", actor="alice")
    with pytest.raises(QuestionnaireConflict, match="'de' texts"):
        service.open_questionnaires(
            db, study=study, participant=first, moment="block-2", language="de", actor="a"
        )


def test_the_tablet_state_says_part_n_and_never_the_condition(db: Session) -> None:
    study, first, _, device = _setup(db)
    assert service.tablet_state(db, device=device, ttl_s=60)["state"] == "waiting"
    service.open_questionnaires(
        db, study=study, participant=first, moment="block-2", language="ca", actor="a"
    )
    state = service.tablet_state(db, device=device, ttl_s=60)
    assert state["state"] == "questionnaire" and state["part"] == "Part 2"
    assert state["instrument"]["language"] == "ca"
    text = str(state).lower()
    for condition in study.conditions:
        assert condition.code.lower() not in text and condition.label.lower() not in text
    assert "sociability" not in text  # scale names are not shown either


def test_every_answer_is_kept_with_its_time_and_change_count(db: Session) -> None:
    study, first, _, device = _setup(db)
    response = service.open_questionnaires(
        db, study=study, participant=first, moment="block-1", actor="a"
    ).created[0]
    tapped = utcnow()
    ms = int(tapped.replace(tzinfo=UTC).timestamp() * 1000)
    service.record_answer(
        db,
        device=device,
        response_id=response.id,
        item_key="sec_safe",
        given=AnswerIn(value=3, rev=1, answered_at_ms=ms),
    )
    service.record_answer(
        db, device=device, response_id=response.id, item_key="sec_safe", given=AnswerIn(value="5", rev=2)
    )
    # A resend of an older revision (the tablet never heard back) changes nothing.
    service.record_answer(
        db, device=device, response_id=response.id, item_key="sec_safe", given=AnswerIn(value=3, rev=1)
    )
    answer = db.scalar(select(Answer).where(Answer.response_id == response.id))
    assert answer is not None
    assert answer.value == {"v": 5} and answer.change_count == 1
    assert abs((answer.first_answered_at - tapped).total_seconds()) < 0.01
    assert answer.answered_at >= answer.first_answered_at
    # A tablet clock far in the future is not believed.
    service.record_answer(
        db,
        device=device,
        response_id=response.id,
        item_key="com_near",
        given=AnswerIn(value=2, answered_at_ms=ms + 86_400_000),
    )
    near = db.scalar(select(Answer).where(Answer.item_key == "com_near"))
    assert near is not None and near.answered_at <= utcnow()


def test_bad_values_name_the_item_and_the_reason(db: Session) -> None:
    study, first, _, device = _setup(db)
    response = service.open_questionnaires(
        db, study=study, participant=first, moment="block-1", actor="a"
    ).created[0]
    with pytest.raises(AnswerInvalid) as caught:
        service.record_answer(
            db, device=device, response_id=response.id, item_key="sec_safe", given=AnswerIn(value=8)
        )
    assert caught.value.item_key == "sec_safe" and "out of range" in caught.value.reason
    with pytest.raises(AnswerInvalid, match="no such item"):
        service.record_answer(
            db, device=device, response_id=response.id, item_key="nope", given=AnswerIn(value=1)
        )


def _all_answers(value: int = 4) -> dict[str, AnswerIn]:
    return {key: AnswerIn(value=value) for key in KIRBY.item_keys}


def test_submitting_twice_stores_one_response_and_one_event(db: Session) -> None:
    study, first, _, device = _setup(db)
    response = service.open_questionnaires(
        db, study=study, participant=first, moment="block-1", actor="a"
    ).created[0]
    with pytest.raises(SubmissionMissingAnswers) as missing:
        service.submit_response(
            db, device=device, response_id=response.id, submission_id="s" * 20, answers={}
        )
    assert missing.value.missing == list(KIRBY.item_keys)
    done = service.submit_response(
        db, device=device, response_id=response.id, submission_id="a" * 20, answers=_all_answers()
    )
    assert done.first_time and done.response.status == "submitted" and done.response.device_id == device.id
    again = service.submit_response(
        db, device=device, response_id=response.id, submission_id="a" * 20, answers=_all_answers(1)
    )
    assert not again.first_time
    assert db.scalar(select(func.count()).select_from(Answer).where(Answer.response_id == response.id)) == 10
    assert {a.value["v"] for a in db.scalars(select(Answer))} == {4}  # the resend changed nothing
    with pytest.raises(ResponseClosed):
        service.submit_response(
            db, device=device, response_id=response.id, submission_id="b" * 20, answers={}
        )
    with pytest.raises(ResponseClosed):
        service.record_answer(
            db, device=device, response_id=response.id, item_key="sec_safe", given=AnswerIn(value=1)
        )
    submitted = _events(db, "questionnaire.submitted")
    assert len(submitted) == 1 and submitted[0].payload["response_id"] == response.id
    assert verify_chain(db, study_id=study.id) is None
    assert service.tablet_state(db, device=device, ttl_s=60)["state"] == "waiting"


def test_the_database_allows_one_response_per_moment_and_instrument(db: Session) -> None:
    from sqlalchemy.exc import IntegrityError

    study, first, _, _ = _setup(db)
    service.open_questionnaires(db, study=study, participant=first, moment="block-1", actor="a")
    db.add(
        Response(participant_id=first.id, moment="block-1", instrument_id="kirby_hri", instrument_version="1")
    )
    with pytest.raises(IntegrityError):
        db.commit()
    db.rollback()


def test_a_tablet_reaches_only_its_own_participant(db: Session) -> None:
    study, first, second, device = _setup(db)
    others = service.open_questionnaires(
        db, study=study, participant=second, moment="block-1", actor="a"
    ).created[0]
    with pytest.raises(ResponseNotFound):
        service.record_answer(
            db, device=device, response_id=others.id, item_key="sec_safe", given=AnswerIn(value=1)
        )
    with pytest.raises(ResponseNotFound):
        service.submit_response(db, device=device, response_id=others.id, submission_id="c" * 20, answers={})
    assert service.tablet_state(db, device=device, ttl_s=60)["state"] == "waiting"
    # Unpairing revokes the token at once.
    pairing.unpair_participant(db, kind="tablet", study=study, participant=first, actor="alice")
    assert pairing.resolve_token(db, "x") is None
    assert service.tablet_of(db, participant=first) is None


def test_several_instruments_of_a_moment_come_one_after_another(db: Session) -> None:
    paper = studies.load_preset("paper")
    plan = {"after_each_block": ["kirby_hri"], "end": ["demographics", "sus"]}
    design = type(paper).model_validate({**paper.model_dump(), "slug": "two-end", "instruments": plan})
    study = studies.create_study(db, design=design, actor="t")
    person = studies.register_participant(db, study=study, actor="t")
    end_blocks(db, person)
    new = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    device = pairing.pair_to_participant(db, kind="tablet", study=study, participant=person,
                                         code=new.pairing.code or "", actor="a")
    service.open_questionnaires(db, study=study, participant=person, moment="end", language="es", actor="a")
    state = service.tablet_state(db, device=device, ttl_s=60)
    assert state["instrument"]["id"] == "demographics" and state["part_number"] is None
    assert (state["questionnaire_index"], state["questionnaire_count"]) == (1, 2)
    answers = {
        "age": AnswerIn(value=30),
        "gender": AnswerIn(value=4),
        "occupation": AnswerIn(value="x"),
        "robot_experience": AnswerIn(value=1),
    }
    service.submit_response(
        db, device=device, response_id=state["response_id"], submission_id="d" * 20, answers=answers
    )
    state = service.tablet_state(db, device=device, ttl_s=60)
    assert state["instrument"]["id"] == "sus" and state["instrument"]["language"] == "en"  # SUS: English only
    assert (state["questionnaire_index"], state["questionnaire_count"]) == (2, 2)


def _twice_at_once(settings, work):  # type: ignore[no-untyped-def]
    """Run work(session) in two threads released together, each with its own session; the results
    (or the exceptions raised) in completion order."""
    import threading

    from study_app.db import make_engine, make_session_factory

    engine = make_engine(settings.resolved_database_url())
    factory = make_session_factory(engine)
    barrier = threading.Barrier(2)
    results: list[object] = []

    def run() -> None:
        with factory() as session:
            barrier.wait()
            try:
                results.append(work(session))
            except Exception as exc:  # noqa: BLE001 - the callers' assertions show what went wrong
                results.append(exc)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    engine.dispose()
    return results


def test_two_submissions_at_once_store_one(db: Session, settings) -> None:  # type: ignore[no-untyped-def]
    study, first, _, device = _setup(db)
    response = service.open_questionnaires(
        db, study=study, participant=first, moment="block-1", actor="a"
    ).created[0]

    def submit(session: Session) -> bool:
        own_device = session.get(type(device), device.id)
        done = service.submit_response(
            session,
            device=own_device,
            response_id=response.id,
            submission_id="e" * 20,
            answers=_all_answers(),
        )
        return done.first_time

    results = _twice_at_once(settings, submit)
    assert sorted(results, key=str) == [False, True], results
    db.expire_all()
    assert len(_events(db, "questionnaire.submitted")) == 1
    assert db.scalar(select(func.count()).select_from(Answer).where(Answer.response_id == response.id)) == 10


def test_the_same_first_answer_twice_at_once_is_stored_once(db: Session, settings) -> None:  # type: ignore[no-untyped-def]
    study, first, _, device = _setup(db)
    response = service.open_questionnaires(
        db, study=study, participant=first, moment="block-1", actor="a"
    ).created[0]

    def put(session: Session) -> str:
        own_device = session.get(type(device), device.id)
        given = AnswerIn(value=6)
        return service.record_answer(
            session, device=own_device, response_id=response.id, item_key="sec_safe", given=given
        ).item_key

    assert _twice_at_once(settings, put) == ["sec_safe", "sec_safe"]
    db.expire_all()
    stored = list(db.scalars(select(Answer).where(Answer.response_id == response.id)))
    assert [(a.item_key, a.value, a.change_count) for a in stored] == [("sec_safe", {"v": 6}, 0)]


def test_a_double_click_on_push_opens_one_response(db: Session, settings) -> None:  # type: ignore[no-untyped-def]
    study, first, _, _ = _setup(db)

    def push(session: Session) -> int:
        own_study = studies.get_study(session, slug=study.slug)
        person = studies.get_participant(session, study=own_study, code=first.code)
        opened = service.open_questionnaires(
            session, study=own_study, participant=person, moment="block-1", actor="a"
        )
        return len(opened.created)

    assert sorted(_twice_at_once(settings, push), key=str) == [0, 1]
    db.expire_all()
    assert db.scalar(select(func.count()).select_from(Response)) == 1
    assert len(_events(db, "questionnaire.opened")) == 1
