"""The tablet over HTTP: pairing from the console, the push channel, answers, 422s, isolation."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import end_blocks, join_study, socket_protocols

from study_app.audit import Audit
from study_app.questionnaire.library import get_instrument
from study_app.questionnaire.models import Answer, Response
from study_app.questionnaire.router import TABLET_COOKIE
from study_app.studies import service as studies

KIRBY_KEYS = get_instrument("kirby_hri").item_keys


def _study(db: Session) -> None:
    """The paper study with P01 and P02, both of whose blocks have run (their questionnaires may go out)."""
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="t")
    join_study(db, study, "alice")  # the `logged_in` account
    for _ in range(2):
        end_blocks(db, studies.register_participant(db, study=study, actor="t"))


def _pair(console: TestClient, csrf: str, tablet: TestClient, participant: str = "P01") -> str:
    page = tablet.get("/t")
    assert page.status_code == 200 and TABLET_COOKIE in tablet.cookies
    code = re.search(r'id="pair-code">(\d{3}) (\d{3})<', page.text)
    assert code, "the tablet page shows a 6-digit code"
    assert '<div id="pair-qr" class="pair-qr" aria-hidden="true"><svg' in page.text  # server-rendered QR
    response = console.post(
        f"/studies/paper/participants/{participant}/tablet",
        data={"pairing_code": code.group(1) + code.group(2), "csrf_token": csrf},
        follow_redirects=False,
    )
    assert response.status_code == 303, response.text
    return code.group(1) + code.group(2)


def _push(console: TestClient, csrf: str, moment: str = "block-1", participant: str = "P01") -> None:
    response = console.post(
        f"/studies/paper/participants/{participant}/questionnaires",
        data={"moment": moment, "csrf_token": csrf},
        follow_redirects=False,
    )
    assert response.status_code == 303, response.text


def test_pair_push_answer_submit(logged_in: tuple[TestClient, str], app, db: Session) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _study(db)
    tablet = TestClient(app)
    assert tablet.get("/api/tablet/state").status_code == 401
    code = _pair(console, csrf, tablet)
    assert tablet.get("/api/tablet/state").json()["state"] == "waiting"
    with tablet.websocket_connect("/t/ws") as socket:
        assert socket.receive_json() == {"type": "hello"}
        _push(console, csrf)
        assert socket.receive_json() == {"type": "refresh", "reason": "questionnaire"}
    state = tablet.get("/api/tablet/state").json()
    assert state["state"] == "questionnaire" and state["part"] == "Part 1"
    assert [i["key"] for i in state["instrument"]["items"]] == list(KIRBY_KEYS)
    rid = state["response_id"]
    for rev, value in enumerate([2, 6], start=1):
        put = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": value, "rev": rev})
        assert put.status_code == 200 and put.json()["rev"] == rev
    bad = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_calm", json={"value": 9})
    assert bad.status_code == 422
    assert bad.json()["item"] == "sec_calm" and "out of range" in bad.json()["reason"]
    incomplete = tablet.post(f"/api/tablet/responses/{rid}/submit", json={"submission_id": "x" * 24})
    assert incomplete.status_code == 422 and "sec_calm" in incomplete.json()["missing"]
    body = {"submission_id": "y" * 24, "answers": {k: {"value": 4} for k in KIRBY_KEYS if k != "sec_safe"}}
    first = tablet.post(f"/api/tablet/responses/{rid}/submit", json=body)
    second = tablet.post(f"/api/tablet/responses/{rid}/submit", json=body)
    assert first.json()["first_time"] is True and second.json()["first_time"] is False
    assert tablet.get("/api/tablet/state").json()["state"] == "waiting"
    db.expire_all()
    response = db.scalar(select(Response))
    assert response is not None and response.status == "submitted"
    safe = db.scalar(select(Answer).where(Answer.item_key == "sec_safe"))
    assert safe is not None and safe.value == {"v": 6} and safe.change_count == 1
    assert {a.action for a in db.scalars(select(Audit))} >= {"tablet.pair", "questionnaire.open"}
    # The console page shows the response; the used code cannot pair again.
    page = console.get("/studies/paper/participants/P01/questionnaires")
    assert 'data-status="submitted"' in page.text
    again = console.post(
        "/studies/paper/participants/P02/tablet", data={"pairing_code": code, "csrf_token": csrf}
    )
    assert again.status_code == 400 and "No tablet is waiting" in again.text


def test_the_tablet_token_reaches_nothing_else(logged_in: tuple[TestClient, str], app, db: Session) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _study(db)
    tablet = TestClient(app)
    _pair(console, csrf, tablet, "P01")
    _push(console, csrf, "block-1", "P02")
    others = db.scalar(select(Response))
    assert others is not None
    assert tablet.get("/api/tablet/state").json()["state"] == "waiting"
    put = tablet.put(f"/api/tablet/responses/{others.id}/answers/sec_safe", json={"value": 1})
    assert put.status_code == 404
    submit = tablet.post(f"/api/tablet/responses/{others.id}/submit", json={"submission_id": "z" * 24})
    assert submit.status_code == 404
    for path in (
        "/studies",
        "/studies/paper",
        "/studies/paper/participants/P02",
        "/studies/paper/participants/P01/questionnaires",
        "/pair",
    ):
        page = tablet.get(path, headers={"accept": "text/html"}, follow_redirects=False)
        assert page.status_code == 303 and page.headers["location"].startswith("/login"), path
    refused = tablet.post("/studies/paper/participants/P01/questionnaires", data={"moment": "block-1"})
    assert refused.status_code in (401, 403)
    db.expire_all()
    assert db.scalar(select(Answer)) is None


def test_pairing_page_from_the_qr_code_and_unpair(
    logged_in: tuple[TestClient, str], app, db: Session
) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _study(db)
    tablet = TestClient(app)
    page = tablet.get("/t").text
    code = "".join(re.search(r'id="pair-code">(\d{3}) (\d{3})<', page).groups())  # type: ignore[union-attr]
    form = console.get(f"/pair?code={code}")
    assert form.status_code == 200 and f'value="{code}"' in form.text
    participant_id = re.search(r'<option value="(\d+)">paper · P02</option>', form.text)
    assert participant_id
    done = console.post(
        "/pair",
        data={"code": code, "participant_id": participant_id.group(1), "csrf_token": csrf},
        follow_redirects=False,
    )
    assert done.status_code == 303 and done.headers["location"].endswith("/P02/questionnaires")
    assert tablet.get("/api/tablet/state").json()["state"] == "waiting"
    console.post("/studies/paper/participants/P02/tablet/unpair", data={"csrf_token": csrf})
    assert tablet.get("/api/tablet/state").status_code == 401
    # Reloading /t gives the tablet a new code and token.
    assert re.search(r'id="pair-code">\d{3} \d{3}<', tablet.get("/t").text)
    assert tablet.get("/api/tablet/state").json()["state"] == "unpaired"


def test_the_console_page_is_nudged_and_the_tablet_cannot_watch(
    logged_in: tuple[TestClient, str],
    app,
    db: Session,  # type: ignore[no-untyped-def]
) -> None:
    from starlette.websockets import WebSocketDisconnect

    console, csrf = logged_in
    _study(db)
    tablet = TestClient(app)
    _pair(console, csrf, tablet)
    _push(console, csrf)
    rid = tablet.get("/api/tablet/state").json()["response_id"]
    watch = "/studies/paper/participants/P01/questionnaires/ws"
    with pytest.raises(WebSocketDisconnect) as refused, tablet.websocket_connect(watch) as socket:
        socket.receive_json()
    assert refused.value.code == 4403
    with pytest.raises(WebSocketDisconnect) as refused, console.websocket_connect(watch) as socket:
        socket.receive_json()
    assert refused.value.code == 4403  # logged in, but the page did not offer the CSRF token
    with console.websocket_connect(watch, subprotocols=socket_protocols(csrf)) as socket:
        assert socket.accepted_subprotocol == "study-app"
        tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": 3})
        assert socket.receive_json() == {"type": "refresh", "reason": "answer"}


def test_an_expired_code_is_renewed_for_the_same_tablet(client: TestClient, db: Session) -> None:
    from datetime import timedelta

    from study_app.devices.models import DevicePairing

    page = client.get("/t").text
    code = "".join(re.search(r'id="pair-code">(\d{3}) (\d{3})<', page).groups())  # type: ignore[union-attr]
    device = db.scalar(select(DevicePairing).where(DevicePairing.code == code))
    assert device is not None
    device.code_expires_at -= timedelta(hours=1)
    db.commit()
    state = client.get("/api/tablet/state").json()
    assert state["state"] == "unpaired" and state["code"] != code and state["expires_in_s"] > 500
    assert state["qr_svg"].startswith("<svg")
    db.expire_all()
    assert db.get(DevicePairing, device.id).code == state["code"]  # type: ignore[union-attr]
