"""The console's JSON pairing route (what the wizard console's Devices panel fetches): each kind of
device paired by its code without a page change, audited and logged like the form routes; wrong
codes, missing CSRF, readers and bad bodies refused with a clear answer; the tablet's open page told."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import join_study, login, make_user

from study_app.audit import Audit
from study_app.devices import service as pairing
from study_app.devices.models import DevicePairing
from study_app.events.models import Event
from study_app.studies import service as studies


@pytest.fixture
def world(db: Session) -> dict[str, Any]:
    make_user(db, "alice", "experimenter")
    make_user(db, "olga", "analyst")
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="alice")
    join_study(db, study, "alice")
    join_study(db, study, "olga", role="analyst")
    participant = studies.register_participant(db, study=study, actor="alice", code="P07")
    return {"slug": study.slug, "study_id": study.id, "participant_id": participant.id,
            "url": f"/api/studies/{study.slug}/participants/P07/devices"}


def waiting_code(db: Session, kind: str) -> tuple[str, str]:
    """(pairing code, token) of a device page of `kind` that waits to be paired."""
    new = pairing.create_pairing(db, kind=kind, ttl_s=600)
    db.commit()
    assert new.pairing.code is not None
    return new.pairing.code, new.token


def post(client: TestClient, url: str, csrf: str | None, body: Any) -> Any:
    headers = {"Accept": "application/json"}
    if csrf is not None:
        headers["X-CSRF-Token"] = csrf
    return client.post(url, json=body, headers=headers)


@pytest.mark.parametrize("kind", ["tablet", "remote", "camera"])
def test_each_kind_pairs_by_its_code(client: TestClient, db: Session, world: dict[str, Any], kind: str) -> None:
    csrf = login(client, "alice")
    code, token = waiting_code(db, kind)
    answer = post(client, world["url"], csrf, {"kind": kind, "pairing_code": f"{code[:3]} {code[3:]}"})
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["kind"] == kind and body["participant"] == "P07" and body["paired_at"].endswith("Z")
    assert "P07" in body["message"]
    db.expire_all()
    device = pairing.resolve_token(db, token, kind=kind)
    assert device is not None and device.id == body["device_id"]
    assert device.participant_id == world["participant_id"] and device.paired_at is not None
    assert db.scalar(select(Audit).where(Audit.action == f"{kind}.pair")) is not None
    logged = db.scalars(select(Event).where(Event.type == "device.paired")).all()
    assert [e.payload for e in logged] == [{"kind": kind, "device_id": device.id}]


def test_refusals_are_clear_and_pair_nothing(client: TestClient, db: Session, world: dict[str, Any]) -> None:
    csrf = login(client, "alice")
    code, token = waiting_code(db, "remote")
    wrong = post(client, world["url"], csrf, {"kind": "remote", "pairing_code": "000000" if code != "000000" else "111111"})
    assert wrong.status_code == 400 and "No remote is waiting with code" in wrong.json()["detail"]
    other_kind = post(client, world["url"], csrf, {"kind": "camera", "pairing_code": code})  # a remote's code
    assert other_kind.status_code == 400 and "No camera is waiting" in other_kind.json()["detail"]
    short = post(client, world["url"], csrf, {"kind": "remote", "pairing_code": "12"})
    assert short.status_code == 400 and "6 digits" in short.json()["detail"]
    unknown_kind = post(client, world["url"], csrf, {"kind": "printer", "pairing_code": code})
    assert unknown_kind.status_code == 422 and "kind" in unknown_kind.json()["detail"]
    no_csrf = post(client, world["url"], None, {"kind": "remote", "pairing_code": code})
    assert no_csrf.status_code == 403
    no_participant = post(client, world["url"].replace("P07", "P99"), csrf, {"kind": "remote", "pairing_code": code})
    assert no_participant.status_code == 404
    db.expire_all()
    device = pairing.resolve_token(db, token, kind="remote")
    assert device is not None and device.paired_at is None  # still waiting: the right code still works
    assert post(client, world["url"], csrf, {"kind": "remote", "pairing_code": code}).status_code == 200


def test_an_analyst_may_not_pair(app: Any, client: TestClient, db: Session, world: dict[str, Any]) -> None:
    csrf = login(client, "olga")
    code, _ = waiting_code(db, "tablet")
    answer = post(client, world["url"], csrf, {"kind": "tablet", "pairing_code": code})
    assert answer.status_code == 403 and "owner or experimenter" in answer.json()["detail"]
    assert db.scalar(select(DevicePairing).where(DevicePairing.paired_at.is_not(None))) is None


def test_the_open_tablet_page_is_told_it_was_paired(client: TestClient, db: Session, world: dict[str, Any]) -> None:
    tablet = TestClient(client.app)  # the tablet: its own cookie jar, no login
    assert tablet.get("/t").status_code == 200
    state = tablet.get("/api/tablet/state").json()
    assert state["state"] == "unpaired"
    csrf = login(client, "alice")
    with tablet.websocket_connect("/t/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        answer = post(client, world["url"], csrf, {"kind": "tablet", "pairing_code": state["code"]})
        assert answer.status_code == 200 and answer.json()["listening"] == 1
        assert "waiting screen" in answer.json()["message"]
        assert ws.receive_json() == {"type": "refresh", "reason": "paired"}
    assert tablet.get("/api/tablet/state").json()["state"] != "unpaired"
