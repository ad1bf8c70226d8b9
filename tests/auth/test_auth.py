from __future__ import annotations

import re

from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from support import PASSWORD, csrf_from, login, make_user

from study_app.audit import Audit
from study_app.auth.models import Experimenter


def test_password_is_stored_as_argon2_hash(db: Session) -> None:
    make_user(db)
    stored = db.scalar(select(Experimenter.password_hash))
    assert stored and stored.startswith("$argon2id$") and PASSWORD not in stored


def test_console_needs_login(client: TestClient) -> None:
    response = client.get("/studies", headers={"accept": "text/html"}, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"].startswith("/login")
    assert client.get("/studies", headers={"accept": "application/json"}).status_code == 401


def test_login_and_logout(client: TestClient, db: Session) -> None:
    make_user(db)
    token = login(client)
    assert "alice" in client.get("/studies").text
    cookie = client.cookies.get("study_app_session")
    assert cookie
    client.post("/logout", data={"csrf_token": token}, follow_redirects=False)
    response = client.get("/studies", headers={"accept": "text/html"}, follow_redirects=False)
    assert response.status_code == 303


def test_session_cookie_is_httponly_and_samesite(client: TestClient, db: Session) -> None:
    make_user(db)
    token = csrf_from(client.get("/login").text)
    response = client.post(
        "/login",
        data={"username": "alice", "password": PASSWORD, "csrf_token": token},
        follow_redirects=False,
    )
    header = response.headers["set-cookie"].lower()
    assert "httponly" in header and "samesite=strict" in header


def test_wrong_password_is_refused(client: TestClient, db: Session) -> None:
    make_user(db)
    token = csrf_from(client.get("/login").text)
    response = client.post(
        "/login", data={"username": "alice", "password": "wrong password!", "csrf_token": token}
    )
    assert response.status_code == 401
    assert "Wrong username or password" in response.text
    response = client.post("/login", data={"username": "nobody", "password": PASSWORD, "csrf_token": token})
    assert response.status_code == 401


def test_missing_or_wrong_csrf_token_is_refused(client: TestClient, db: Session) -> None:
    make_user(db)
    client.get("/login")
    response = client.post("/login", data={"username": "alice", "password": PASSWORD})
    assert response.status_code == 403 and "CSRF" in response.text
    token = login(client)
    assert client.post("/studies", data={"preset": "paper"}).status_code == 403
    assert client.post("/studies", data={"preset": "paper", "csrf_token": token + "x"}).status_code == 403
    ok = client.post("/studies", data={"preset": "paper", "csrf_token": token}, follow_redirects=False)
    assert ok.status_code == 303


def test_analyst_can_read_but_not_change(client: TestClient, db: Session) -> None:
    make_user(db, "ana", role="analyst")
    token = login(client, "ana")
    assert client.get("/studies").status_code == 200
    response = client.post("/studies", data={"preset": "paper", "csrf_token": token})
    assert response.status_code == 403 and "analyst" in response.text


def test_login_is_slowed_after_repeated_failures(client: TestClient, db: Session) -> None:
    make_user(db)
    token = csrf_from(client.get("/login").text)
    statuses = [
        client.post(
            "/login", data={"username": "alice", "password": "nope nope nope", "csrf_token": token}
        ).status_code
        for _ in range(3)
    ]
    assert statuses == [401] * 3
    # The next attempt from this client for this account must wait: refused without checking the password.
    response = client.post("/login", data={"username": "alice", "password": PASSWORD, "csrf_token": token})
    assert response.status_code == 429
    assert int(response.headers["retry-after"]) == 1
    assert re.search(r"Try again in \d+ seconds", response.text)


def test_login_is_audited(client: TestClient, db: Session) -> None:
    make_user(db)
    login(client)
    actions = db.scalars(select(Audit.action)).all()
    assert "user.create" in actions and "auth.login" in actions


def test_open_redirect_is_not_followed(client: TestClient, db: Session) -> None:
    make_user(db)
    token = csrf_from(client.get("/login").text)
    response = client.post(
        "/login",
        data={"username": "alice", "password": PASSWORD, "csrf_token": token, "next": "//evil.example/"},
        follow_redirects=False,
    )
    assert response.headers["location"] == "/studies"
