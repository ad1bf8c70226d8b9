"""Server-side login sessions: logout, lifetimes, disabled accounts, WebSockets and the cookie."""

from __future__ import annotations

import base64
import hashlib
import json
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from sqlalchemy.orm import Session
from starlette.websockets import WebSocketDisconnect
from support import login, make_user, socket_protocols

from study_app.auth.dependencies import session_has_login
from study_app.auth.models import LoginSession
from study_app.auth.sessions import SEEN_RESOLUTION
from study_app.clock import utcnow
from study_app.studies.models import Participant

COOKIE = "study_app_session"


def copy_of(app, client: TestClient) -> TestClient:  # type: ignore[no-untyped-def]
    """Another browser holding a copy of `client`'s session cookie (as an attacker who copied it)."""
    other = TestClient(app)
    other.cookies.set(COOKIE, client.cookies[COOKIE])
    return other


def decoded_cookie(client: TestClient) -> dict[str, object]:
    payload = client.cookies[COOKIE].split(".")[0]
    return json.loads(base64.b64decode(payload + "=" * (-len(payload) % 4)))


def refused(client: TestClient) -> bool:
    page = client.get("/studies", headers={"accept": "text/html"}, follow_redirects=False)
    api = client.get("/studies", headers={"accept": "application/json"})
    assert (page.status_code == 303) == (api.status_code == 401)
    return page.status_code == 303 and page.headers["location"].startswith("/login")


def test_a_cookie_copied_before_logout_is_refused_after_it(app, client: TestClient, db: Session) -> None:  # type: ignore[no-untyped-def]
    make_user(db)
    token = login(client)
    assert client.post("/studies", data={"preset": "paper", "csrf_token": token},
                       follow_redirects=False).status_code == 303
    stolen = copy_of(app, client)
    # The copy works while the login lasts (it is the same session)...
    assert stolen.post("/studies/paper/participants", data={"code": "P01", "csrf_token": token},
                       follow_redirects=False).status_code == 303
    client.post("/logout", data={"csrf_token": token}, follow_redirects=False)
    # ...and not a request longer once its owner logged out: the finding of issue 15.
    response = stolen.post("/studies/paper/participants", data={"code": "P02", "csrf_token": token},
                           follow_redirects=False)
    assert response.status_code == 401
    assert refused(stolen) and refused(client)
    assert db.scalars(select(Participant.code)).all() == ["P01"]
    ended = db.scalars(select(LoginSession)).one()
    assert ended.revoked_at is not None and ended.revoked_reason == "logout"


def test_the_cookie_holds_a_random_token_and_the_database_only_its_hash(client: TestClient, db: Session) -> None:
    make_user(db)
    login(client)
    cookie = decoded_cookie(client)
    assert set(cookie) == {"sid", "csrf"} and session_has_login(cookie)
    row = db.scalars(select(LoginSession)).one()
    assert row.token_hash == hashlib.sha256(str(cookie["sid"]).encode()).hexdigest()
    assert str(cookie["sid"]) not in row.token_hash and row.client == "testclient"
    login(client)  # a second login is a second session, the first one stays what it was
    assert len(db.scalars(select(LoginSession)).all()) == 2


def test_session_has_login_reads_only_the_cookie() -> None:
    assert session_has_login({"sid": "abc", "csrf": "x"})
    for claims_nothing in ({}, {"csrf": "x"}, {"sid": ""}, {"sid": 7}, {"uid": 1}):
        assert not session_has_login(claims_nothing)


@pytest.mark.parametrize("lifetime", ["idle", "absolute"])
def test_idle_and_absolute_lifetimes(client: TestClient, db: Session, settings, lifetime: str) -> None:  # type: ignore[no-untyped-def]
    make_user(db)
    login(client)
    assert not refused(client)
    row = db.scalars(select(LoginSession)).one()
    if lifetime == "idle":  # not seen for longer than the idle lifetime
        row.last_seen_at -= timedelta(seconds=settings.session_idle_s + 1)
    else:  # active all along (seen just now), but older than the absolute lifetime
        row.created_at -= timedelta(seconds=settings.session_max_age_s + 1)
    db.commit()
    assert refused(client)


def test_last_seen_is_written_at_most_once_a_minute(client: TestClient, db: Session) -> None:
    make_user(db)
    login(client)
    first = db.scalars(select(LoginSession.last_seen_at)).one()
    for _ in range(5):
        client.get("/studies")
    db.expire_all()
    assert db.scalars(select(LoginSession.last_seen_at)).one() == first
    row = db.scalars(select(LoginSession)).one()
    row.last_seen_at -= SEEN_RESOLUTION
    db.commit()
    client.get("/studies")
    db.expire_all()
    assert db.scalars(select(LoginSession.last_seen_at)).one() >= first


def test_a_revoked_session_cannot_open_a_console_socket(client: TestClient, db: Session) -> None:
    from study_app.studies import service as studies

    make_user(db)
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="alice", experimenter_id=1)
    block = studies.register_participant(db, study=study, actor="alice", code="P07").blocks[0].id
    token = login(client)
    with client.websocket_connect(f"/ws/blocks/{block}", subprotocols=socket_protocols(token)) as ws:
        assert ws.receive_json()["type"] == "hello"
    db.execute(update(LoginSession).values(revoked_at=utcnow()))
    db.commit()
    with pytest.raises(WebSocketDisconnect) as closed, client.websocket_connect(
        f"/ws/blocks/{block}", subprotocols=socket_protocols(token)
    ):
        pass
    assert closed.value.code == 4403


def test_a_login_from_before_server_sessions_is_not_accepted(app, db: Session) -> None:  # type: ignore[no-untyped-def]
    """A cookie of the old kind (the account id, signed with the same key) logs nobody in."""
    from itsdangerous import TimestampSigner

    make_user(db)
    forged = TestClient(app)
    payload = base64.b64encode(json.dumps({"uid": 1, "csrf": "x"}).encode())
    forged.cookies.set(COOKIE, TimestampSigner(app.state.settings.resolved_secret_key()).sign(payload).decode())
    assert refused(forged)
