"""The tablet flow: opening questionnaires, saving answers, submitting (pairing is study_app.devices).

Keyword-only functions taking a DB session. Console actions (open) commit together with their audit
row; questionnaire openings and submissions are events in the study's log. Tablet actions
authorise from the DevicePairing alone: a response is reachable only through the participant the
tablet is paired to.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import CursorResult, and_, bindparam, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from study_app.audit import record_audit
from study_app.clock import utcnow
from study_app.devices import service as pairing_service
from study_app.devices.models import DevicePairing
from study_app.events.log import append_event
from study_app.questionnaire.definitions import Instrument
from study_app.questionnaire.exceptions import (
    AnswerInvalid,
    QuestionnaireConflict,
    ResponseClosed,
    ResponseNotFound,
    SubmissionMissingAnswers,
)
from study_app.questionnaire.library import get_instrument
from study_app.questionnaire.models import Answer, Response
from study_app.questionnaire.schemas import AnswerIn, instrument_view
from study_app.questionnaire.validation import validate_answer, validate_complete
from study_app.studies.models import Block, Participant, Study

TABLET = "tablet"
END_MOMENT = "end"
_BLOCK_MOMENT = re.compile(r"^block-(\d{1,3})$")
# A tablet clock this far ahead of the server is wrong; its answer times are replaced by the server's.
_CLOCK_SLACK = timedelta(minutes=5)


# ------------------------------------------------------------------------------------------- moments


def block_moment(period: int) -> str:
    return f"block-{period}"


def moment_label(moment: str) -> str:
    """What the participant sees: "Part 2", never the condition (the tablet must not reveal it)."""
    match = _BLOCK_MOMENT.match(moment)
    if match:
        return f"Part {int(match.group(1))}"
    return "Final questions"


def part_number(moment: str) -> int | None:
    """The N of "Part N" (the block's period), None for the end of the study."""
    match = _BLOCK_MOMENT.match(moment)
    return int(match.group(1)) if match else None


def instruments_for_moment(study: Study, moment: str) -> list[str]:
    """The study design decides: `instruments.after_each_block` for a block, `instruments.end` at the end."""
    plan = (study.design or {}).get("instruments", {})
    if moment == END_MOMENT:
        return list(plan.get("end", []))
    if _BLOCK_MOMENT.match(moment):
        return list(plan.get("after_each_block", []))
    raise QuestionnaireConflict(f"Unknown moment {moment!r}: use 'block-<period>' or 'end'.")


def _block_for(participant: Participant, moment: str) -> Block | None:
    match = _BLOCK_MOMENT.match(moment)
    if not match:
        return None
    period = int(match.group(1))
    for block in participant.blocks:
        if block.period == period:
            return block
    raise QuestionnaireConflict(
        f"Participant {participant.code} has no block {period}; blocks: "
        f"{', '.join(str(b.period) for b in participant.blocks)}."
    )


def offered_languages(instrument_ids: list[str]) -> list[str]:
    """Languages any of the instruments has, the first instrument's first (the console's choice list)."""
    languages: list[str] = []
    for instrument_id in instrument_ids:
        languages += [lang for lang in get_instrument(instrument_id).languages if lang not in languages]
    return languages


def language_for(instrument: Instrument, wanted: str | None) -> str:
    """The wanted language where the instrument has it, else its own first language (e.g. the raw
    NASA-TLX exists in English only: a Spanish session gets it in English)."""
    return wanted if wanted in instrument.languages else instrument.default_language


# ------------------------------------------------------------------------------------------- console


def tablet_of(db: Session, *, participant: Participant) -> DevicePairing | None:
    """The participant's live paired tablet, if any."""
    return pairing_service.device_of(db, kind=TABLET, participant=participant)


@dataclass(frozen=True)
class Opened:
    moment: str
    created: list[Response]  # opened now
    already_open: list[Response]
    already_submitted: list[Response]


def open_questionnaires(
    db: Session,
    *,
    study: Study,
    participant: Participant,
    moment: str,
    language: str | None = None,
    actor: str,
    experimenter_id: int | None = None,
) -> Opened:
    """Open the design's instruments for this moment ("block-<period>" or "end") for the participant.

    Idempotent: an instrument already open or submitted for this moment is left as it is (the database
    holds one response per participant, moment and instrument; a double click that races another
    opening loses on that constraint and starts over). Each new response is a `questionnaire.opened`
    event; the console action is one audit row.
    """
    try:
        return _open_once(db, study, participant, moment, language, actor, experimenter_id)
    except IntegrityError:
        db.rollback()
        return _open_once(db, study, participant, moment, language, actor, experimenter_id)


def _open_once(
    db: Session,
    study: Study,
    participant: Participant,
    moment: str,
    language: str | None,
    actor: str,
    experimenter_id: int | None,
) -> Opened:
    if participant.excluded:
        raise QuestionnaireConflict(f"Participant {participant.code} is excluded; open no questionnaire.")
    instrument_ids = instruments_for_moment(study, moment)
    if not instrument_ids:
        where = "at the end" if moment == END_MOMENT else "after each block"
        raise QuestionnaireConflict(f"The study design gives no instrument {where} (see its 'instruments').")
    block = _block_for(participant, moment)
    languages = offered_languages(instrument_ids)
    if language is not None and language not in languages:
        raise QuestionnaireConflict(
            f"No instrument of this moment has {language!r} texts; choose one of: {', '.join(languages)}."
        )
    existing = {
        r.instrument_id: r
        for r in db.scalars(
            select(Response).where(Response.participant_id == participant.id, Response.moment == moment)
        )
    }
    created: list[Response] = []
    for instrument_id in instrument_ids:
        if instrument_id in existing:
            continue
        instrument = get_instrument(instrument_id)
        chosen = language_for(instrument, language)
        response = Response(
            participant_id=participant.id,
            block_id=block.id if block else None,
            moment=moment,
            instrument_id=instrument.id,
            instrument_version=instrument.version,
            language=chosen,
            status="open",
            opened_at=utcnow(),
        )
        db.add(response)
        db.flush()
        append_event(
            db,
            study_id=study.id,
            type="questionnaire.opened",
            actor=actor,
            participant_id=participant.id,
            block_id=response.block_id,
            payload={
                "response_id": response.id,
                "moment": moment,
                "instrument": instrument.id,
                "version": instrument.version,
                "language": chosen,
            },
        )
        created.append(response)
    record_audit(
        db,
        actor=actor,
        experimenter_id=experimenter_id,
        action="questionnaire.open",
        study_id=study.id,
        target=f"participant:{participant.code}",
        details={"moment": moment, "opened": {r.instrument_id: r.language for r in created}},
    )
    db.commit()
    return Opened(
        moment=moment,
        created=created,
        already_open=[r for r in existing.values() if r.status == "open"],
        already_submitted=[r for r in existing.values() if r.status == "submitted"],
    )


def responses_of(db: Session, *, participant: Participant) -> list[Response]:
    return list(
        db.scalars(
            select(Response)
            .where(Response.participant_id == participant.id)
            .order_by(Response.opened_at, Response.id)
        )
    )


# -------------------------------------------------------------------------------------------- tablet


def _open_responses(db: Session, participant_id: int) -> list[Response]:
    return list(
        db.scalars(
            select(Response)
            .where(Response.participant_id == participant_id, Response.status == "open")
            .order_by(Response.opened_at, Response.id)
        )
    )


def tablet_state(db: Session, *, device: DevicePairing, ttl_s: int) -> dict[str, Any]:
    """Everything the tablet shows now: its pairing code, the waiting screen, or the open questionnaire.

    Never names a condition, a study or a participant code: the participant sees "Part N" only.
    """
    if device.paired_at is None:
        if device.code is None or device.code_expires_at <= utcnow():
            pairing_service.renew_code(db, device, ttl_s=ttl_s)
            db.commit()
        remaining = max(0, int((device.code_expires_at - utcnow()).total_seconds()))
        return {"state": "unpaired", "code": device.code, "expires_in_s": remaining}
    assert device.participant_id is not None  # a paired tablet always belongs to a participant
    open_responses = _open_responses(db, device.participant_id)
    if not open_responses:
        return {"state": "waiting"}
    response = open_responses[0]
    same_moment = [r for r in open_responses if r.moment == response.moment]
    in_moment = list(
        db.scalars(
            select(Response.id).where(
                Response.participant_id == device.participant_id, Response.moment == response.moment
            )
        )
    )
    instrument = get_instrument(response.instrument_id)
    return {
        "state": "questionnaire",
        "response_id": response.id,
        "part": moment_label(response.moment),
        "part_number": part_number(response.moment),
        # "Questionnaire 2 of 3" when a moment has several instruments.
        "questionnaire_index": len(in_moment) - len(same_moment) + 1,
        "questionnaire_count": len(in_moment),
        "instrument": instrument_view(instrument, response.language),
        "answers": {
            a.item_key: {"value": a.value.get("v"), "rev": a.change_count + 1} for a in response.answers
        },
    }


def tablet_response(db: Session, *, device: DevicePairing, response_id: int, lock: bool = False) -> Response:
    """The response, if it belongs to the tablet's participant; ResponseNotFound otherwise (also for
    other participants' responses, so a tablet cannot even learn that they exist).

    lock: hold the row (FOR UPDATE on PostgreSQL) so that a submission cannot close it between the
    status check and the write of an answer; SQLite's single writer gives the same guarantee.
    """
    response = db.get(Response, response_id, with_for_update=lock, populate_existing=lock)
    if response is None or device.participant_id is None or response.participant_id != device.participant_id:
        raise ResponseNotFound(f"This tablet has no questionnaire {response_id}.")
    return response


def _answer_time(response: Response, answered_at_ms: int | None) -> datetime:
    """The tablet's time of the tap, kept within [opened, now] so a wrong tablet clock cannot mislead."""
    now = utcnow()
    if answered_at_ms is None:
        return now
    given = datetime.fromtimestamp(answered_at_ms / 1000, tz=UTC).replace(tzinfo=None)
    if given > now + _CLOCK_SLACK or given < response.opened_at - _CLOCK_SLACK:
        return now
    return min(max(given, response.opened_at), now)


# Built once: the tablets' answers are the busiest write path (building a statement costs more than
# SQLAlchemy's cached compiled form of it).
_ANSWER_OF_ITEM = select(Answer).where(Answer.response_id == bindparam("response_id"),
                                       Answer.item_key == bindparam("item_key"))
# One query for a tablet's answer: its live pairing, its participant's response (held on PostgreSQL,
# so that a submission cannot close it between the status check and the write) and the item's
# stored answer, if any. Three round trips were a third of the writer's time.
_TABLET_ANSWER = (
    select(DevicePairing, Response, Answer)
    .join(Response, and_(Response.id == bindparam("response_id"),
                         Response.participant_id == DevicePairing.participant_id))
    .outerjoin(Answer, and_(Answer.response_id == Response.id, Answer.item_key == bindparam("item_key")))
    .where(DevicePairing.token_hash == bindparam("token_hash"), DevicePairing.revoked_at.is_(None),
           DevicePairing.kind == TABLET, DevicePairing.paired_at.is_not(None))
    .with_for_update(of=Response)
)
_LOOK_UP = object()  # _apply_answer's `stored` when the caller has not read the answer


def _apply_answer(
    db: Session, response: Response, instrument: Instrument, item_key: str, given: AnswerIn, *, flush: bool = True,
    stored: Answer | None | object = _LOOK_UP,
) -> Answer:
    """Store one answer. `rev` makes resending harmless: a revision already stored changes nothing.

    change_count is the number of times the value was changed after the first answer (rev - 1).
    flush=False leaves the row to the caller's flush (one flush, and one INSERT of many rows, for a
    batch of answers); an answer added earlier in the same unflushed transaction is found in the
    session. `stored`: the item's stored answer (or None), when the caller has read it already.
    """
    value = validate_answer(instrument, item_key, given.value)
    at = _answer_time(response, given.answered_at_ms)
    if flush:
        answer = db.scalar(_ANSWER_OF_ITEM, {"response_id": response.id, "item_key": item_key})
    else:
        answer = next((a for a in db.new if isinstance(a, Answer) and a.response_id == response.id
                       and a.item_key == item_key), None)
        if answer is None and stored is not _LOOK_UP:
            answer = stored
        elif answer is None:
            with db.no_autoflush:
                answer = db.scalar(_ANSWER_OF_ITEM, {"response_id": response.id, "item_key": item_key})
    if answer is None:
        answer = Answer(
            response_id=response.id,
            item_key=item_key,
            value={"v": value},
            first_answered_at=at,
            answered_at=at,
            change_count=given.rev - 1,
        )
        db.add(answer)
    elif given.rev - 1 > answer.change_count:
        answer.value = {"v": value}
        answer.answered_at = max(at, answer.answered_at)
        answer.change_count = given.rev - 1
    if flush:
        db.flush()
    return answer


def store_answer(
    db: Session, *, device: DevicePairing, response_id: int, item_key: str, given: AnswerIn
) -> Answer:
    """record_answer without the commit, for a caller that commits many answers at once (the
    tablet's answers go through one batching writer: study_app.events.batch_writer). Checks
    everything before it writes, so a refusal leaves the transaction as it was."""
    with db.no_autoflush:  # the batch's earlier answers are flushed together, at its commit
        response = tablet_response(db, device=device, response_id=response_id, lock=True)
    if response.status != "open":
        raise ResponseClosed("This questionnaire was submitted already; its answers cannot change.")
    return _apply_answer(db, response, get_instrument(response.instrument_id), item_key, given, flush=False)


def store_tablet_answer(
    db: Session, *, token: str | None, response_id: int, item_key: str, given: AnswerIn
) -> tuple[int | None, Answer]:
    """store_answer for the tablet's answer route, from its device token, in one query; returns the
    participant's id and the answer. Refusals as require_paired and store_answer give them."""
    row = None
    if token:
        with db.no_autoflush:  # the batch's earlier answers are flushed together, at its commit
            row = db.execute(_TABLET_ANSWER, {"token_hash": pairing_service.hash_token(token),
                                              "response_id": response_id, "item_key": item_key}).one_or_none()
    if row is None:  # not paired, or not its participant's response: the two steps say which
        device = pairing_service.require_paired(db, token, kind=TABLET)
        return device.participant_id, store_answer(db, device=device, response_id=response_id,
                                                   item_key=item_key, given=given)
    device, response, stored = row
    if response.status != "open":
        raise ResponseClosed("This questionnaire was submitted already; its answers cannot change.")
    answer = _apply_answer(db, response, get_instrument(response.instrument_id), item_key, given, flush=False,
                           stored=stored)
    return device.participant_id, answer


def record_answer(
    db: Session, *, device: DevicePairing, response_id: int, item_key: str, given: AnswerIn
) -> Answer:
    """Save one answer as it is given (AnswerInvalid names the item and the reason)."""
    response = tablet_response(db, device=device, response_id=response_id, lock=True)
    if response.status != "open":
        raise ResponseClosed("This questionnaire was submitted already; its answers cannot change.")
    instrument = get_instrument(response.instrument_id)
    for attempt in range(2):
        try:
            answer = _apply_answer(db, response, instrument, item_key, given)
            db.commit()
            return answer
        except IntegrityError:
            # The same item's first answer arrived twice at once: the other request stored it; update it.
            db.rollback()
            if attempt:
                raise
            response = tablet_response(db, device=device, response_id=response_id, lock=True)
            if response.status != "open":
                raise ResponseClosed(
                    "This questionnaire was submitted already; its answers cannot change."
                ) from None
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class Submitted:
    response: Response
    first_time: bool  # False when this was a resend of a submission already stored


def submit_response(
    db: Session,
    *,
    device: DevicePairing,
    response_id: int,
    submission_id: str,
    answers: dict[str, AnswerIn],
) -> Submitted:
    """Close a response exactly once. Resending the same submission id returns the stored result.

    The answers the tablet sends along are stored first (those already stored change nothing), so an
    answer whose own request was lost still arrives. The status change is a conditional UPDATE, so two
    submissions racing each other write one `questionnaire.submitted` event between them. When they
    collide on a unique constraint instead (SQLite checks before it waits for the writer lock), the
    loser starts over and finds the response submitted.
    """
    for attempt in range(_SUBMIT_ATTEMPTS):
        try:
            return _submit_once(db, device, response_id, submission_id, answers)
        except IntegrityError:
            db.rollback()
            if attempt == _SUBMIT_ATTEMPTS - 1:
                raise ResponseClosed("This questionnaire could not be closed; send it again.") from None
    raise AssertionError("unreachable")


_SUBMIT_ATTEMPTS = 3


def _submit_once(
    db: Session, device: DevicePairing, response_id: int, submission_id: str, answers: dict[str, AnswerIn]
) -> Submitted:
    response = tablet_response(db, device=device, response_id=response_id, lock=True)
    if response.status == "submitted":
        if response.submission_id == submission_id:
            return Submitted(response, first_time=False)
        raise ResponseClosed("This questionnaire was submitted already.")
    instrument = get_instrument(response.instrument_id)
    for item_key, given in answers.items():
        _apply_answer(db, response, instrument, item_key, given)
    stored = {
        a.item_key: a.value.get("v")
        for a in db.scalars(select(Answer).where(Answer.response_id == response.id))
    }
    missing = validate_complete(instrument, stored)
    reused = db.scalar(
        select(Response.id).where(Response.submission_id == submission_id, Response.id != response.id)
    )
    if missing or reused is not None:
        db.commit()  # keep the answers that came along
        if missing:
            raise SubmissionMissingAnswers(missing)
        raise ResponseClosed("This submission id was used for another questionnaire already.")
    result: CursorResult[Any] = db.execute(  # type: ignore[assignment]
        update(Response)
        .where(Response.id == response.id, Response.status == "open")
        .values(status="submitted", submitted_at=utcnow(), submission_id=submission_id, device_id=device.id)
    )
    if result.rowcount:
        study_id = db.scalar(select(Participant.study_id).where(Participant.id == response.participant_id))
        if study_id is None:  # unreachable: a response always belongs to a participant of a study
            raise QuestionnaireConflict("The questionnaire's participant is gone.")
        append_event(
            db,
            study_id=study_id,
            type="questionnaire.submitted",
            actor=f"tablet:{device.id}",
            participant_id=response.participant_id,
            block_id=response.block_id,
            payload={
                "response_id": response.id,
                "moment": response.moment,
                "instrument": response.instrument_id,
                "submission_id": submission_id,
                "answers": len(stored),
            },
        )
    db.commit()
    db.refresh(response)
    if response.submission_id != submission_id:
        raise ResponseClosed("This questionnaire was submitted already.")
    return Submitted(response, first_time=bool(result.rowcount))


__all__ = [
    "END_MOMENT",
    "AnswerInvalid",
    "Opened",
    "Submitted",
    "block_moment",
    "language_for",
    "offered_languages",
    "instruments_for_moment",
    "moment_label",
    "open_questionnaires",
    "record_answer",
    "responses_of",
    "store_answer",
    "submit_response",
    "tablet_of",
    "tablet_response",
    "tablet_state",
]
