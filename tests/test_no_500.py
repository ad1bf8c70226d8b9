"""Bad input gets a 4xx that says what is wrong, never a 500, and an error never shows a huge value
back: the findings of the security review (issue 15), one by one, on SQLite and PostgreSQL."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from support import login, make_user

from study_app.inputs import MAX_DB_INT, clip, preview
from study_app.questionnaire.models import Answer
from study_app.studies import service as studies
from study_app.studies.models import Study

HUGE = 2**64  # above BIGINT: SQLite and PostgreSQL raise on it
MEGABYTE = "A" * 1_000_000


@pytest.fixture
def logged_in(client: TestClient, db: Session) -> tuple[TestClient, str]:
    """An admin's console session: these tests are about input, not about who may see a study."""
    make_user(db, role="admin")
    return client, login(client)


def _seed(db: Session) -> None:
    study = studies.create_study(db, design=studies.load_preset("paper"), actor="test")
    studies.register_participant(db, study=study, actor="test")


def _tablet_with_questionnaire(app, console: TestClient, csrf: str) -> tuple[TestClient, int]:  # type: ignore[no-untyped-def]
    tablet = TestClient(app)
    code = re.search(r'id="pair-code">(\d{3}) (\d{3})<', tablet.get("/t").text)
    assert code
    assert console.post("/studies/paper/participants/P01/tablet", follow_redirects=False,
                        data={"pairing_code": code.group(1) + code.group(2), "csrf_token": csrf}).status_code == 303
    assert console.post("/studies/paper/participants/P01/questionnaires", follow_redirects=False,
                        data={"moment": "block-1", "override_reason": "test: no block run",
                              "csrf_token": csrf}).status_code == 303
    return tablet, tablet.get("/api/tablet/state").json()["response_id"]


@pytest.mark.parametrize("path", [
    f"/api/blocks/{HUGE}/events",
    f"/api/blocks/1/events?after={HUGE}",
    "/api/blocks/1/events?after=-1",
    f"/api/blocks/{HUGE}/state",
    "/api/blocks/-5/state",
    f"/api/blocks/{2**31}/state",  # one above PostgreSQL's INTEGER
    "/api/blocks/0/state",
    f"/api/live/blocks/{HUGE}",
    f"/studies/paper/participants/P01/blocks/{HUGE}",
])
def test_ids_out_of_range_are_422_naming_the_range(logged_in: tuple[TestClient, str], db: Session,
                                                   path: str) -> None:
    console, _csrf = logged_in
    _seed(db)
    response = console.get(path)
    assert response.status_code == 422, response.text
    assert "greater than or equal to" in response.text or "less than or equal to" in response.text


def test_the_largest_id_is_a_404_not_an_overflow(logged_in: tuple[TestClient, str], db: Session) -> None:
    console, _csrf = logged_in
    _seed(db)
    assert console.get(f"/api/blocks/{MAX_DB_INT}/state").status_code == 404
    assert console.get(f"/api/blocks/1/events?after={MAX_DB_INT}").json() == []


def test_tablet_ids_and_times_out_of_range(logged_in: tuple[TestClient, str], app, db: Session) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _seed(db)
    tablet, rid = _tablet_with_questionnaire(app, console, csrf)
    negative = tablet.put(f"/api/tablet/responses/-{HUGE}/answers/INF", json={"value": 3})
    assert negative.status_code == 422 and "response_id" in negative.json()["detail"]
    assert tablet.post(f"/api/tablet/responses/{HUGE}/submit", json={"submission_id": "x" * 24}).status_code == 422
    future = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": 3, "answered_at_ms": 1e20})
    assert future.status_code == 422 and "answered_at_ms" in future.json()["detail"]
    digits = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": 10**400})
    assert digits.status_code == 422 and "finite number" in digits.json()["reason"]
    assert len(digits.text) < 500
    # A tablet whose clock was reset to 1970 still saves its answer (the server's time is kept).
    reset_clock = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": 3, "answered_at_ms": 5})
    assert reset_clock.status_code == 200
    assert db.scalar(select(func.count()).select_from(Answer)) == 1


def test_a_deeply_nested_yaml_upload_is_refused_naming_the_file(logged_in: tuple[TestClient, str],
                                                                db: Session) -> None:
    console, csrf = logged_in
    response = console.post("/studies/upload", headers={"x-csrf-token": csrf, "accept": "text/html"},
                            files={"design": ("bomb.yaml", "[" * 1000)})
    assert response.status_code == 400
    assert "bomb.yaml, line 1: nested deeper than 50 levels" in response.text
    assert db.scalar(select(func.count()).select_from(Study)) == 0


def test_a_deeply_nested_json_body_is_a_4xx(logged_in: tuple[TestClient, str], app, db: Session) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _seed(db)
    tablet, rid = _tablet_with_questionnaire(app, console, csrf)
    for depth in (500, 100_000):  # parsed, then refused by the schema; too deep for the parser itself
        body = '{"value": ' + "[" * depth + "1" + "]" * depth + "}"
        response = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", content=body,
                              headers={"content-type": "application/json"})
        assert 400 <= response.status_code < 500, (depth, response.text[:200])
        assert len(response.text) < 2000


def test_a_422_never_echoes_a_megabyte(logged_in: tuple[TestClient, str], app, db: Session) -> None:  # type: ignore[no-untyped-def]
    console, csrf = logged_in
    _seed(db)
    tablet, rid = _tablet_with_questionnaire(app, console, csrf)
    # The instrument refuses the value (an answer check, with its own 422).
    answer = tablet.put(f"/api/tablet/responses/{rid}/answers/sec_safe", json={"value": MEGABYTE})
    assert answer.status_code == 422 and len(answer.text) < 1000
    assert "expected a number, got 'AAAA" in answer.json()["reason"] and "…" in answer.json()["reason"]
    # The request schema refuses it (FastAPI's validation, our handler): JSON and an HTML form page.
    third = MEGABYTE[:300_000]  # three of them stay under the 1 MiB body limit
    schema = tablet.post(f"/api/tablet/responses/{rid}/submit",
                         json={"submission_id": third, "answers": {third: {"value": 1, "rev": third}}})
    assert schema.status_code == 422 and len(schema.text) < 2000 and "AAAA" * 30 not in schema.text
    form = console.post("/pair", headers={"accept": "text/html"},
                        data={"csrf_token": csrf, "code": "1", "participant_id": "9" * 100_000})
    assert form.status_code == 422 and "text/html" in form.headers["content-type"]
    assert "9" * 100 not in form.text and "participant_id" in form.text


def test_preview_and_clip_cut_long_values() -> None:
    assert preview("short") == "'short'"
    assert preview(MEGABYTE) == "'" + "A" * 79 + "…" and len(preview(MEGABYTE)) == 81
    assert preview(10**5000) == "an integer of about 5000 digits"
    assert clip("x" * 10) == "x" * 10 and clip("x" * 100) == "x" * 80 + "…"


def test_nul_characters_are_refused_or_stored_never_a_500(logged_in: tuple[TestClient, str], db: Session) -> None:
    """PostgreSQL refuses NUL in text: a form field or a path holding one must not reach it as is."""
    console, csrf = logged_in
    _seed(db)
    for path, data in [
        ("/studies/paper/participants", {"code": "P\x0002", "csrf_token": csrf}),
        ("/studies/paper/participants", {"gender": "wo\x00man", "age": "30", "csrf_token": csrf}),
        ("/studies/pa%00per/participants", {"csrf_token": csrf}),
        ("/studies/paper/participants/P%0001/remote", {"pairing_code": "123456", "csrf_token": csrf}),
        ("/pair", {"code": "12\x003", "participant_id": "1", "csrf_token": csrf}),
    ]:
        response = console.post(path, data=data, follow_redirects=False)
        assert response.status_code < 500, (path, data, response.text[:300])
    assert console.get("/studies/pa%00per").status_code == 422  # not a name a study can have
