"""Participant codes: one canonical form (upper case), a documented charset, case-insensitive unique
in a study at every entry point and in the database; migration 0005 brings old codes to it."""

from __future__ import annotations

import html
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, text
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from support import login, make_user

from study_app import migrate
from study_app.db import make_engine, make_session_factory
from study_app.studies import service
from study_app.studies.exceptions import StudyConflict
from study_app.studies.models import Participant
from study_app.studies.schemas import canonical_participant_code, check_new_participant_code


@pytest.mark.parametrize(("typed", "stored"), [
    ("P01", "P01"), ("p01", "P01"), ("  p07 ", "P07"), ("lab-a_3", "LAB-A_3"), ("X", "X"), ("9" * 32, "9" * 32),
])
def test_a_good_code_is_stored_upper_case(typed: str, stored: str) -> None:
    assert check_new_participant_code(typed) == stored


@pytest.mark.parametrize(("typed", "rule"), [
    ("", "cannot be empty"),
    ("P" * 33, "at most 32 characters; this one has 33"),
    ("P 01", "only letters A-Z, digits, '-' and '_'"),
    ("Maria García", "no names"),
    ("P01.", "contains '.'"),
    ("pı01", "contains 'ı'"),  # not turned into "PI01" by str.upper()
    ("P01_", "cannot start or end with '_' or '-'"),
    ("_P01", "cannot start or end with '_' or '-'"),
    ("-P01", "cannot start or end with '_' or '-'"),
])
def test_a_bad_code_is_refused_saying_which_rule(typed: str, rule: str) -> None:
    with pytest.raises(ValueError, match="participant code") as refused:
        check_new_participant_code(typed)
    assert rule in str(refused.value)


def test_lookups_are_canonical_but_apply_no_rule() -> None:
    assert canonical_participant_code(" p01_ ") == "P01_"  # a code from before the rules is still found
    assert canonical_participant_code("pı01") == "Pı01"  # ASCII only, as SQLite's upper()


def test_register_and_look_up_ignore_case(db: Session) -> None:
    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    first = service.register_participant(db, study=study, actor="t", code="p01")
    assert first.code == "P01"
    with pytest.raises(StudyConflict) as refused:
        service.register_participant(db, study=study, actor="t", code="p01")
    assert str(refused.value) == "P01 is already registered in this study (codes ignore case: 'p01' is P01)."
    db.rollback()
    with pytest.raises(StudyConflict, match=r"^P01 is already registered in this study \(codes ignore case\)\.$"):
        service.register_participant(db, study=study, actor="t", code="P01")
    db.rollback()
    for bad in ("P01_", "_P01"):
        with pytest.raises(StudyConflict, match="cannot start or end with '_' or '-'"):
            service.register_participant(db, study=study, actor="t", code=bad)
        db.rollback()
    assert service.get_participant(db, study=study, code="p01").id == first.id
    assert service.find_participant_id(db, slug=study.slug, code=" p01") == first.id
    assert service.find_participant_id(db, slug=study.slug, code="P01_") is None
    assert service.register_participant(db, study=study, actor="t").code == "P02"  # the next free one
    assert list(db.scalars(select(Participant.code).order_by(Participant.id))) == ["P01", "P02"]


def test_the_database_refuses_a_case_variant_whoever_writes_it(db: Session) -> None:
    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    first = service.register_participant(db, study=study, actor="t", code="P01")
    db.add(Participant(study_id=study.id, code="p01", slot=9, condition_order=first.condition_order))
    with pytest.raises(IntegrityError):
        db.commit()
    db.rollback()
    assert db.scalar(select(func.count()).select_from(Participant)) == 1


def test_the_console_form_says_which_rule(client: TestClient, db: Session) -> None:
    make_user(db, "root", "admin")
    csrf = login(client, "root")
    service.create_study(db, design=service.load_preset("paper"), actor="root")
    slug = service.list_studies(db)[0].slug
    url = f"/studies/{slug}/participants"
    assert client.post(url, data={"code": "p01", "csrf_token": csrf}, follow_redirects=False).status_code == 303
    for typed, message in [
        ("p01", "P01 is already registered in this study (codes ignore case: 'p01' is P01)."),
        ("P01_", "A participant code cannot start or end with '_' or '-' ('P01_')."),
        ("_P01", "A participant code cannot start or end with '_' or '-' ('_P01')."),
        ("Ana Ruiz", "A participant code uses only letters A-Z, digits, '-' and '_' (no names)"),
    ]:
        refused = client.post(url, data={"code": typed, "csrf_token": csrf})
        assert refused.status_code == 400
        assert message in html.unescape(refused.text)
    assert list(db.scalars(select(Participant.code))) == ["P01"]
    # Pages and actions find P01 whatever the case in the URL.
    assert client.get(f"/studies/{slug}/participants/p01").status_code == 200


# ---------------------------------------------------------------- migration 0005


def _session(url: str) -> Session:
    return make_session_factory(make_engine(url))()


def _study_with_p01(url: str) -> tuple[int, str]:
    """A study with participant P01 written by the current code; returns (study id, slug)."""
    with _session(url) as db:
        study = service.create_study(db, design=service.load_preset("paper"), actor="t")
        service.register_participant(db, study=study, actor="t", code="P01")
        return study.id, study.slug


def _insert_legacy(url: str, study_id: int, code: str) -> int:
    """A participant row as an earlier version could write it (no rules, no canonical form)."""
    engine = make_engine(url)
    with engine.begin() as connection:
        connection.execute(text(
            "INSERT INTO participant (study_id, code, slot, condition_order, demographics, status, excluded, "
            "created_at) VALUES (:s, :c, 99, '[]', '{}', 'registered', false, CURRENT_TIMESTAMP)"
        ), {"s": study_id, "c": code})
        new_id = connection.execute(text("SELECT id FROM participant WHERE code = :c"), {"c": code}).scalar_one()
    engine.dispose()
    return int(new_id)


def _codes(url: str) -> list[str]:
    engine = make_engine(url)
    with engine.connect() as connection:
        codes = [row[0] for row in connection.execute(text("SELECT code FROM participant ORDER BY id"))]
    engine.dispose()
    return codes


def test_migration_makes_codes_canonical_and_keeps_legacy_separators(migrated_url: str) -> None:
    study_id, slug = _study_with_p01(migrated_url)
    migrate.downgrade(migrated_url, "0004")
    for code in ("p02", "P01_", "_p03"):
        _insert_legacy(migrated_url, study_id, code)

    migrate.upgrade(migrated_url)

    assert _codes(migrated_url) == ["P01", "P02", "P01_", "_P03"]
    with _session(migrated_url) as db:
        study = service.get_study(db, slug=slug)
        # Legacy codes stay reachable (typed in any case), and remain separate participants.
        assert service.get_participant(db, study=study, code="_p03").code == "_P03"
        assert service.get_participant(db, study=study, code="P01_").id != service.get_participant(
            db, study=study, code="P01").id


def test_migration_stops_on_codes_that_differ_only_in_case(migrated_url: str) -> None:
    study_id, slug = _study_with_p01(migrated_url)
    migrate.downgrade(migrated_url, "0004")
    lower_id = _insert_legacy(migrated_url, study_id, "p01")

    with pytest.raises(migrate.MigrationRefused) as refused:
        migrate.upgrade(migrated_url)

    message = str(refused.value)
    assert "nothing was changed" in message
    assert f"study {slug!r} (id {study_id})" in message and "'P01'" in message and "'p01'" in message
    assert f"UPDATE participant SET code = 'P01B' WHERE id = {lower_id};" in message
    assert "study-app db upgrade" in message
    assert migrate.current_revision(migrated_url) == "0004"
    assert _codes(migrated_url) == ["P01", "p01"]  # untouched

    # The rename the message gives, then the upgrade goes through.
    engine = make_engine(migrated_url)
    with engine.begin() as connection:
        connection.execute(text(f"UPDATE participant SET code = 'P01B' WHERE id = {lower_id}"))
    engine.dispose()
    migrate.upgrade(migrated_url)
    assert migrate.current_revision(migrated_url) == migrate.head_revision()
    assert _codes(migrated_url) == ["P01", "P01B"]


def test_db_upgrade_refuses_in_one_line(migrated_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    from study_app import cli
    from study_app.config import get_settings

    study_id, _ = _study_with_p01(migrated_url)
    migrate.downgrade(migrated_url, "0004")
    _insert_legacy(migrated_url, study_id, "p01")
    monkeypatch.setenv("STUDY_APP_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("STUDY_APP_DATABASE_URL", migrated_url)
    get_settings.cache_clear()
    try:
        assert cli.main(["db", "upgrade"]) == 2
    finally:
        get_settings.cache_clear()
    err = capsys.readouterr().err
    assert err.startswith("study-app: Migration 0005 stopped") and err.count("\n") == 1
