"""Per-study membership: creators own their studies, the studies list shows one's own, owners and
admins manage members (audited, never the last owner), the 0004 migration gives existing studies to
their creators, and the `study-app members` command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, select, text
from sqlalchemy.orm import Session
from support import login, make_user

from study_app import migrate
from study_app.audit import Audit
from study_app.auth.models import Experimenter
from study_app.studies import membership, service
from study_app.studies.exceptions import StudyConflict
from study_app.studies.membership import MembershipError
from study_app.studies.models import StudyMember


def _user(db: Session, username: str) -> Experimenter:
    user = db.scalar(select(Experimenter).where(Experimenter.username == username))
    assert user is not None
    return user


def _create(client: TestClient, csrf: str, slug: str) -> None:
    answer = client.post("/studies", data={"preset": "paper", "slug": slug, "csrf_token": csrf},
                         follow_redirects=False)
    assert answer.status_code == 303, answer.text


def test_creator_owns_the_study_and_others_do_not_see_it(app: object, client: TestClient, db: Session) -> None:
    make_user(db, "alice")
    make_user(db, "bob")
    make_user(db, "root", "admin")
    _create(client, login(client, "alice"), "alices-study")
    member = db.scalar(select(StudyMember).where(StudyMember.experimenter_id == _user(db, "alice").id))
    assert member is not None and member.role == "owner"

    assert "alices-study" in client.get("/studies").text
    bob = TestClient(app)  # type: ignore[arg-type]
    login(bob, "bob")
    listing = bob.get("/studies").text
    assert "alices-study" not in listing and "No studies of yours yet" in listing
    assert bob.get("/studies/alices-study").status_code == 404
    root = TestClient(app)  # type: ignore[arg-type]
    login(root, "root")
    assert "alices-study" in root.get("/studies").text  # admins see every study


def test_members_are_managed_on_the_study_page_and_audited(app: object, client: TestClient, db: Session) -> None:
    for name in ("alice", "bob", "carol"):
        make_user(db, name)
    make_user(db, "ana", "analyst")
    csrf = login(client, "alice")
    _create(client, csrf, "shared")

    def post(path: str, **form: str) -> int:
        answer = client.post(f"/studies/shared/members{path}", data={**form, "csrf_token": csrf},
                             follow_redirects=False)
        return answer.status_code

    assert post("", username="bob", role="experimenter") == 303
    assert post("", username="ana", role="analyst") == 303
    page = client.get("/studies/shared").text
    assert 'data-username="bob"' in page and 'data-username="ana"' in page and "(analyst account)" in page
    assert "ana is now analyst of this study." in page  # the last change's notice

    # Refusals say why, change nothing, and are shown on the page.
    refused = client.post("/studies/shared/members", data={"username": "ana", "role": "owner", "csrf_token": csrf})
    assert refused.status_code == 400 and "analyst account" in refused.text
    refused = client.post("/studies/shared/members", data={"username": "nobody", "role": "analyst",
                                                          "csrf_token": csrf})
    assert refused.status_code == 400 and "There is no account &#39;nobody&#39;" in refused.text
    refused = client.post("/studies/shared/members", data={"username": "carol", "role": "boss", "csrf_token": csrf})
    assert refused.status_code == 400 and "not a study role" in refused.text
    last = client.post("/studies/shared/members/remove", data={"username": "alice", "csrf_token": csrf})
    assert last.status_code == 409 and "last owner" in last.text
    last = client.post("/studies/shared/members/role", data={"username": "alice", "role": "analyst",
                                                            "csrf_token": csrf})
    assert last.status_code == 409 and "last owner" in last.text

    assert post("/role", username="bob", role="owner") == 303
    assert post("/role", username="alice", role="experimenter") == 303  # bob owns it now
    # alice is no longer owner: she may still register participants, not manage members.
    forbidden = client.post("/studies/shared/members", data={"username": "carol", "role": "analyst",
                                                            "csrf_token": csrf})
    assert forbidden.status_code == 403
    assert "needs the study role owner; your role there is experimenter" in forbidden.text
    bob = TestClient(app)  # type: ignore[arg-type]
    bob_csrf = login(bob, "bob")
    assert bob.post("/studies/shared/members/remove", data={"username": "ana", "csrf_token": bob_csrf},
                    follow_redirects=False).status_code == 303

    study = service.get_study(db, slug="shared")
    rows = list(db.scalars(select(Audit).where(Audit.study_id == study.id, Audit.action.like("study.member%"))
                           .order_by(Audit.id)))
    assert [(a.actor, a.action, a.target, a.details) for a in rows] == [
        ("alice", "study.member_add", "experimenter:bob", {"role": "experimenter"}),
        ("alice", "study.member_add", "experimenter:ana", {"role": "analyst"}),
        ("alice", "study.member_role", "experimenter:bob", {"from": "experimenter", "to": "owner"}),
        ("alice", "study.member_role", "experimenter:alice", {"from": "owner", "to": "experimenter"}),
        ("bob", "study.member_remove", "experimenter:ana", {"role": "analyst"}),
    ]
    assert {(m.experimenter.username, m.role) for m in membership.members_of(db, study=study)} == {
        ("alice", "experimenter"), ("bob", "owner")}


def test_an_owner_who_leaves_goes_back_to_their_list(app: object, client: TestClient, db: Session) -> None:
    make_user(db, "alice")
    make_user(db, "bob")
    csrf = login(client, "alice")
    _create(client, csrf, "handover")
    client.post("/studies/handover/members", data={"username": "bob", "role": "owner", "csrf_token": csrf})
    left = client.post("/studies/handover/members/remove", data={"username": "alice", "csrf_token": csrf},
                       follow_redirects=False)
    assert left.status_code == 303 and left.headers["location"] == "/studies"
    assert "no longer a member of &#39;handover&#39;" in client.get("/studies").text
    assert client.get("/studies/handover").status_code == 404


def test_an_analyst_account_is_capped_whatever_its_row_says(db: Session) -> None:
    make_user(db, "alice")
    make_user(db, "ana", "analyst")
    study = service.create_study(db, design=service.load_preset("paper"), actor="alice",
                                 experimenter_id=_user(db, "alice").id)
    with pytest.raises(MembershipError, match="analyst account"):
        membership.add_member(db, study=study, username="ana", role="experimenter", actor=None)
    # A row written before the account was made an analyst still gives analyst access only.
    db.add(StudyMember(study_id=study.id, experimenter_id=_user(db, "ana").id, role="owner"))
    db.commit()
    access = membership.access_of(db, study=study, user=_user(db, "ana"))
    assert access is not None and access.role == "analyst" and not access.can_change and not access.can_manage
    assert "analyst account reads and exports only" in access.refusal("Changing data", ("owner",))
    with pytest.raises(StudyConflict, match="last owner"):
        membership.remove_member(db, study=study, username="alice", actor=None)


def test_the_migration_gives_studies_to_their_creators(database_url: str) -> None:
    migrate.upgrade(database_url, "0003")
    engine = create_engine(database_url)
    with engine.begin() as connection:
        connection.execute(text(
            "INSERT INTO experimenter (id, username, password_hash, role, active, created_at) VALUES "
            "(1, 'alice', 'x', 'experimenter', true, '2026-01-01'), (2, 'bob', 'x', 'experimenter', true, '2026-01-01')"
        ))
        for study_id, slug, creator in ((1, "alices", 1), (2, "bobs", 2), (3, "orphan", None)):
            connection.execute(text(
                "INSERT INTO study (id, slug, title, seed, design, design_version, status, created_at, created_by_id) "
                "VALUES (:id, :slug, :slug, 1, '{}', 1, 'draft', '2026-02-03 04:05:06', :creator)"
            ), {"id": study_id, "slug": slug, "creator": creator})
    migrate.upgrade(database_url)
    with engine.connect() as connection:
        rows = connection.execute(text(
            "SELECT study_id, experimenter_id, role, added_by_id FROM study_member ORDER BY study_id")).all()
    assert [tuple(r) for r in rows] == [(1, 1, "owner", None), (2, 2, "owner", None)]  # "orphan": admins only
    migrate.downgrade(database_url, "0003")
    with engine.connect() as connection:
        assert connection.execute(text("SELECT count(*) FROM study")).scalar() == 3  # studies kept
    engine.dispose()


def test_members_command(migrated_url: str, db: Session, tmp_path: Path) -> None:
    make_user(db, "alice")
    make_user(db, "bob")
    service.create_study(db, design=service.load_preset("paper"), actor="demo")  # no creator: admins only
    env = {**os.environ, "STUDY_APP_DATABASE_URL": migrated_url, "STUDY_APP_DATA_DIR": str(tmp_path / "data")}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "study_app.cli", "members", *args], env=env,
                              capture_output=True, text=True, timeout=120)

    slug = service.list_studies(db)[0].slug
    assert run("no-such-study").returncode == 2
    listed = run(slug)
    assert listed.returncode == 0 and "no members (admins only)" in listed.stdout
    added = run(slug, "--add", "alice", "--role", "owner")
    assert added.returncode == 0 and added.stdout.split() == ["alice", "owner"]
    assert run(slug, "--add", "bob", "--role", "analyst").returncode == 0
    assert run(slug, "--set-role", "bob", "--role", "experimenter").stdout.split() == [
        "alice", "owner", "bob", "experimenter"]
    refused = run(slug, "--remove", "alice")
    assert refused.returncode == 2 and "last owner" in refused.stderr and "Traceback" not in refused.stderr
    assert run(slug, "--add", "carol", "--role", "analyst").returncode == 2
    assert run(slug, "--add", "bob").returncode == 2  # no --role
    assert run(slug, "--remove", "bob").stdout.split() == ["alice", "owner"]
    db.expire_all()
    actions = list(db.scalars(select(Audit.action).where(Audit.actor == "cli", Audit.action.like("study.%")).order_by(Audit.id)))
    assert actions == ["study.member_add", "study.member_add", "study.member_role", "study.member_remove"]
