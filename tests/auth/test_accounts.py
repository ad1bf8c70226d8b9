"""Accounts in the console: own password, and the admins' page (create, disable, enable, reset, role);
the matching `study-app user` subcommands."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.websockets import WebSocketDisconnect
from support import PASSWORD, csrf_from, login, make_user, socket_protocols

from study_app.audit import Audit
from study_app.auth.models import Experimenter

NEW_PASSWORD = "a brand new passphrase"


def logged_in_as(app, username: str, password: str = PASSWORD) -> tuple[TestClient, str]:  # type: ignore[no-untyped-def]
    client = TestClient(app)
    return client, login(client, username, password)


def can_log_in(app, username: str, password: str) -> bool:  # type: ignore[no-untyped-def]
    client = TestClient(app)
    response = client.post("/login", data={"username": username, "password": password,
                                           "csrf_token": csrf_from(client.get("/login").text)},
                           follow_redirects=False)
    return response.status_code == 303


def is_logged_in(client: TestClient) -> bool:
    return client.get("/studies", headers={"accept": "application/json"}).status_code == 200


def audits(db: Session, action: str) -> list[Audit]:
    db.expire_all()
    return list(db.scalars(select(Audit).where(Audit.action == action)))


def test_a_user_changes_their_password_and_their_other_logins_end(app, client: TestClient, db: Session) -> None:  # type: ignore[no-untyped-def]
    make_user(db)
    token = login(client)
    laptop, _ = logged_in_as(app, "alice")
    assert client.get("/account").status_code == 200 and "Change my password" in client.get("/account").text
    wrong = client.post("/account/password", data={"current_password": "not it at all", "new_password": NEW_PASSWORD,
                                                   "new_password_again": NEW_PASSWORD, "csrf_token": token})
    assert wrong.status_code == 400 and "current password is not right" in wrong.text
    differ = client.post("/account/password", data={"current_password": PASSWORD, "new_password": NEW_PASSWORD,
                                                    "new_password_again": NEW_PASSWORD + "x", "csrf_token": token})
    assert differ.status_code == 400 and "differ" in differ.text
    short = client.post("/account/password", data={"current_password": PASSWORD, "new_password": "short",
                                                   "new_password_again": "short", "csrf_token": token})
    assert short.status_code == 400 and "at least 10 characters" in short.text
    assert can_log_in(app, "alice", PASSWORD) and is_logged_in(laptop)  # nothing changed so far
    done = client.post("/account/password", data={"current_password": PASSWORD, "new_password": NEW_PASSWORD,
                                                  "new_password_again": NEW_PASSWORD, "csrf_token": token})
    assert done.status_code == 200 and "Password changed" in done.text and "other session" in done.text
    assert is_logged_in(client) and not is_logged_in(laptop)
    assert not can_log_in(app, "alice", PASSWORD) and can_log_in(app, "alice", NEW_PASSWORD)
    [audit] = audits(db, "user.password_change")
    assert audit.actor == "alice" and audit.details["sessions_ended"] >= 1


def test_only_admins_see_the_accounts_page(client: TestClient, db: Session) -> None:
    make_user(db)
    token = login(client)
    assert client.get("/accounts").status_code == 403
    assert client.post("/accounts", data={"username": "eve", "role": "admin", "csrf_token": token}).status_code == 403
    assert 'href="/accounts"' not in client.get("/studies").text
    assert 'href="/account"' in client.get("/studies").text


def test_an_admin_manages_accounts_in_the_console(app, client: TestClient, db: Session) -> None:  # type: ignore[no-untyped-def]
    make_user(db, "root", role="admin")
    make_user(db, "alice")
    token = login(client, "root")
    assert 'href="/accounts"' in client.get("/studies").text
    page = client.get("/accounts").text
    assert 'data-username="alice"' in page and 'data-username="root"' in page

    created = client.post("/accounts", data={"username": "bob", "role": "analyst", "csrf_token": token})
    assert created.status_code == 200 and created.headers["cache-control"] == "no-store"
    generated = re.search(r"The password of <strong>bob</strong> is <code>([^<]+)</code>", created.text)
    assert generated and can_log_in(app, "bob", generated.group(1))
    assert "is shown only this once" in created.text and generated.group(1) not in client.get("/accounts").text
    taken = client.post("/accounts", data={"username": "BOB", "role": "analyst", "csrf_token": token})
    assert taken.status_code == 400 and "taken" in taken.text

    alice, _ = logged_in_as(app, "alice")
    disabled = client.post("/accounts/alice/disable", data={"csrf_token": token})
    assert disabled.status_code == 200 and "Disabled &#39;alice&#39;" in disabled.text
    assert not is_logged_in(alice) and not can_log_in(app, "alice", PASSWORD)
    assert client.post("/accounts/alice/enable", data={"csrf_token": token}).status_code == 200
    assert can_log_in(app, "alice", PASSWORD)

    alice, _ = logged_in_as(app, "alice")
    reset = client.post("/accounts/alice/reset-password", data={"csrf_token": token})
    fresh = re.search(r"The password of <strong>alice</strong> is <code>([^<]+)</code>", reset.text)
    assert fresh and not is_logged_in(alice)
    assert not can_log_in(app, "alice", PASSWORD) and can_log_in(app, "alice", fresh.group(1))

    assert client.post("/accounts/alice/role", data={"role": "admin", "csrf_token": token}).status_code == 200
    assert client.post("/accounts/alice/role", data={"role": "wizard", "csrf_token": token}).status_code == 400
    db.expire_all()
    assert db.scalar(select(Experimenter.role).where(Experimenter.username == "alice")) == "admin"
    assert client.post("/accounts/nobody/disable", data={"csrf_token": token}).status_code == 400

    for action in ("user.create", "user.disable", "user.enable", "user.password_reset", "user.role"):
        [row] = [a for a in audits(db, action) if a.actor == "root"]
        assert row.experimenter_id is not None and row.target in ("experimenter:bob", "experimenter:alice")
    assert "password" not in str([a.details for a in audits(db, "user.password_reset")]).replace("password_reset", "")


def test_the_last_active_admin_can_be_neither_disabled_nor_demoted(app, client: TestClient, db: Session) -> None:  # type: ignore[no-untyped-def]
    make_user(db, "root", role="admin")
    make_user(db, "boss", role="admin")
    token = login(client, "root")
    assert client.post("/accounts/root/disable", data={"csrf_token": token}).status_code == 400  # not oneself
    assert client.post("/accounts/boss/disable", data={"csrf_token": token}).status_code == 200
    demote = client.post("/accounts/root/role", data={"role": "experimenter", "csrf_token": token})
    assert demote.status_code == 400 and "last active admin" in demote.text
    from study_app.auth import service

    with pytest.raises(ValueError, match="last active admin"):
        service.set_active(db, username="root", active=False, actor="cli")
    db.expire_all()
    assert db.scalar(select(Experimenter.role).where(Experimenter.username == "root")) == "admin"


def test_disabling_an_account_closes_its_open_console_sockets(app, client: TestClient, db: Session) -> None:  # type: ignore[no-untyped-def]
    from study_app.studies import service as studies

    make_user(db, "root", role="admin")
    make_user(db, "alice", role="admin")  # an admin: she may open any study's block (per-study access aside)
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="root", experimenter_id=1)
    block = studies.register_participant(db, study=study, actor="root", code="P07").blocks[0].id
    token = login(client, "root")
    alice, alice_token = logged_in_as(app, "alice")
    url = f"/ws/blocks/{block}"
    with client.websocket_connect(url, subprotocols=socket_protocols(token)) as admin_ws, \
            alice.websocket_connect(url, subprotocols=socket_protocols(alice_token)) as ws:
        assert admin_ws.receive_json()["type"] == "hello" and ws.receive_json()["type"] == "hello"
        disabled = client.post("/accounts/alice/disable", data={"csrf_token": token})
        assert "1 open console(s) closed" in disabled.text
        with pytest.raises(WebSocketDisconnect) as closed:
            for _ in range(1000):
                ws.receive_json()
        assert closed.value.code == 4403
        admin_ws.send_json({"type": "heartbeat"})  # the admin's own console stays open
        assert admin_ws.receive_json() is not None


def run_cli(data_dir: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "STUDY_APP_DATA_DIR": str(data_dir)}
    env.pop("STUDY_APP_DATABASE_URL", None)
    return subprocess.run([sys.executable, "-m", "study_app.cli", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def test_the_cli_disables_enables_resets_and_changes_roles(tmp_path: Path) -> None:
    data = tmp_path / "data"
    assert run_cli(data, "db", "upgrade").returncode == 0
    assert run_cli(data, "user", "add", "root", "--role", "admin").returncode == 0
    assert run_cli(data, "user", "add", "bob").returncode == 0
    disabled = run_cli(data, "user", "disable", "bob")
    assert disabled.returncode == 0 and "Disabled 'bob'" in disabled.stdout
    assert "bob\texperimenter\tdisabled" in run_cli(data, "user", "list").stdout
    assert run_cli(data, "user", "enable", "bob").returncode == 0
    reset = run_cli(data, "user", "reset-password", "bob")
    assert reset.returncode == 0 and re.search(r"New password of 'bob' .*: \S{12,}", reset.stdout)
    assert run_cli(data, "user", "role", "bob", "analyst").returncode == 0
    assert "bob\tanalyst\tactive" in run_cli(data, "user", "list").stdout
    for refused, reason in ((("disable", "root"), "last active admin"), (("role", "root", "analyst"), "last active admin"),
                            (("disable", "nobody"), "no account 'nobody'")):
        result = run_cli(data, "user", *refused)
        assert result.returncode == 2 and reason in result.stderr and "Traceback" not in result.stderr
