"""The trial state machine: every allowed transition, every refused one with its message, and
properties over random action sequences (never two running trials; done trials stay done); and the
outcomes with their reasons through the console socket."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import login, socket_protocols

from study_app.events.models import Event
from study_app.studies.models import Block
from study_app.wizard import trials as sm
from study_app.wizard.exceptions import BlockNotRunning, TrialStateError

from .test_socket import _participant, is_event, is_type, receive


def block(*statuses: str) -> list[sm.TrialView]:
    return [sm.TrialView(i, f"task{i}", s) for i, s in enumerate(statuses, start=1)]


def test_current_trial_is_running_else_first_pending() -> None:
    assert sm.current_trial(block("completed", "pending", "pending")).position == 2  # type: ignore[union-attr]
    assert sm.current_trial(block("completed", "pending", "running")).position == 3  # type: ignore[union-attr]
    assert sm.current_trial(block("completed", "skipped")) is None


def test_start_complete_skip_flag() -> None:
    trials = block("pending", "pending")
    started = sm.transition("running", trials, "start")
    assert (started.position, started.status) == (1, "running")
    trials[0] = started
    done = sm.transition("running", trials, "complete", outcome="partial", note="hesitated")
    assert (done.status, done.outcome, done.note) == ("completed", "partial", "hesitated")
    assert sm.transition("running", trials, "complete").outcome == "success"
    skipped = sm.transition("running", block("completed", "pending"), "skip", note="robot fell over")
    assert (skipped.position, skipped.status, skipped.outcome) == (2, "skipped", "skipped")
    flagged = sm.transition("running", block("completed", "pending"), "flag", position=1,
                            note="participant confused")
    assert flagged.flagged and flagged.status == "completed" and flagged.note == "participant confused"


def test_notes_accumulate() -> None:
    trials = [sm.TrialView(1, "t", "running", note="first")]
    assert sm.transition("running", trials, "flag", note="second").note == "first\nsecond"


@pytest.mark.parametrize(("statuses", "action", "kwargs", "message"), [
    (("running", "pending"), "start", {"position": 2}, "Trial 1 is still running"),
    (("completed", "pending"), "start", {"position": 1}, "only a pending trial starts"),
    (("pending",), "complete", {}, "start it before completing it"),
    (("running",), "complete", {"outcome": "great"}, "Unknown outcome"),
    (("completed",), "skip", {"position": 1}, "cannot be skipped"),
    (("pending",), "flag", {"note": "  "}, "needs a note"),
    (("completed", "skipped"), "start", {}, "Every trial of this block is done"),
    (("pending",), "start", {"position": 7}, "has no trial 7"),
    (("pending",), "jump", {}, "Unknown trial action"),
])
def test_refused_transitions(statuses: tuple[str, ...], action: str, kwargs: dict[str, object],
                             message: str) -> None:
    with pytest.raises(TrialStateError, match=message):
        sm.transition("running", block(*statuses), action, **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("status", ["pending", "completed"])
def test_nothing_happens_outside_a_running_block(status: str) -> None:
    with pytest.raises(BlockNotRunning, match=f"The block is {status}"):
        sm.transition(status, block("pending"), "start")


def test_block_completes_only_when_every_trial_is_done() -> None:
    assert sm.can_complete_block(block("completed", "skipped"))
    assert not sm.can_complete_block(block("completed", "running"))
    assert not sm.can_complete_block(block("pending"))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(sm.TRIAL_ACTIONS), st.one_of(st.none(), st.integers(1, 4))),
                max_size=30))
def test_random_sequences_keep_the_invariants(actions: list[tuple[str, int | None]]) -> None:
    trials = block("pending", "pending", "pending", "pending")
    for action, position in actions:
        before = {t.position: t for t in trials}
        try:
            new = sm.transition("running", trials, action, position=position, note="n")
        except TrialStateError:
            continue
        old = before[new.position]
        if old.status in ("completed", "skipped"):
            assert new.status == old.status  # a finished trial only ever gains a flag
        trials = [new if t.position == new.position else t for t in trials]
        assert sum(t.status == "running" for t in trials) <= 1


def test_outcomes_and_reasons_reach_the_trials_and_the_log(client: TestClient, db: Session) -> None:
    """Through the console socket: failure and partial with a reason, success without one, a skip
    with a reason; each lands on its trial row and in its event, and a bad outcome is refused."""
    _, _, blocks = _participant(db)
    token = login(client, "alice")
    wanted = [("failure", "robot turned the wrong way"), ("partial", "needed a second try"), ("success", None)]
    with client.websocket_connect(f"/ws/blocks/{blocks[0]}", subprotocols=socket_protocols(token)) as ws:
        receive(ws, is_type("hello"))
        ws.send_text(json.dumps({"type": "block", "action": "start"}))
        receive(ws, is_type("snapshot"))
        for position, (outcome, reason) in enumerate(wanted, start=1):
            ws.send_text(json.dumps({"type": "trial", "action": "start"}))
            receive(ws, is_event("trial.started", position=position))
            message = {"type": "trial", "action": "complete", "outcome": outcome, **({"note": reason} if reason else {})}
            ws.send_text(json.dumps(message))
            done = receive(ws, is_event("trial.completed", position=position))["event"]["payload"]
            assert done["outcome"] == outcome and done.get("note") == reason and done["duration_s"] >= 0
        ws.send_text(json.dumps({"type": "trial", "action": "start"}))
        receive(ws, is_event("trial.started", position=4))
        ws.send_text(json.dumps({"type": "trial", "action": "complete", "outcome": "great"}))
        assert "Unknown outcome 'great'" in receive(ws, is_type("error"))["message"]
        ws.send_text(json.dumps({"type": "trial", "action": "skip", "note": "participant left the room"}))
        skipped = receive(ws, is_event("trial.skipped", position=4))["event"]["payload"]
        assert skipped["outcome"] == "skipped" and skipped["note"] == "participant left the room"
    db.expire_all()
    block = db.get(Block, blocks[0])
    assert block is not None
    assert [(t.status, t.outcome, t.note) for t in block.trials[:4]] == [
        ("completed", "failure", "robot turned the wrong way"), ("completed", "partial", "needed a second try"),
        ("completed", "success", None), ("skipped", "skipped", "participant left the room")]
    rejected = db.scalars(select(Event).where(Event.block_id == blocks[0], Event.type == "input.rejected")).all()
    assert len(rejected) == 1 and rejected[0].payload["code"] == "TrialStateError"
