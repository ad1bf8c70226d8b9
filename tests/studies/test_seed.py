"""Every study draws its own seed; an editor may change it until the first allocation (then 409); the
allocation hash over who got which order can be recomputed from the exports."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from study_app.audit import Audit
from study_app.config import Settings
from study_app.events.log import verify_chain
from study_app.events.models import Event
from study_app.studies import service
from study_app.studies.allocation import ALGORITHM, build_allocation_table
from study_app.studies.exceptions import SeedLocked, StudyError
from study_app.studies.schemas import MAX_SEED

THREE_WAY = """\
slug: three-way
title: Three conditions
seed: 7
conditions:
  - {code: gestures, label: Gestures, control_mode: wizard}
  - {code: remote, label: Remote, control_mode: remote}
  - {code: speech, label: Speech, control_mode: wizard}
tasks:
  - {code: turn_left, prompt: Turn left, command: turn_left}
"""


def _paper(slug: str):  # type: ignore[no-untyped-def]
    return service.load_preset("paper").model_copy(update={"slug": slug})


def test_the_preset_states_no_seed_and_each_study_draws_its_own(db: Session) -> None:
    assert service.load_preset("paper").seed is None
    studies = [service.create_study(db, design=_paper(f"paper-{i}"), actor="t") for i in range(5)]
    seeds = [s.seed for s in studies]
    assert len(set(seeds)) == 5 and all(0 <= seed <= MAX_SEED for seed in seeds)
    for study in studies:
        assert study.design["seed"] == study.seed  # the stored design names the seed it runs on
    tables = {tuple(build_allocation_table(["gestures", "remote"], 16, seed)) for seed in seeds}
    assert len(tables) > 1  # all five equal: 2^-32 with independent seeds; certain with a fixed one
    created = db.scalars(select(Audit).where(Audit.action == "study.create")).all()
    assert {a.details["seed_source"] for a in created} == {"drawn"}
    assert sorted(a.details["seed"] for a in created) == sorted(seeds)


def test_the_drawn_seed_comes_from_draw_seed_and_drives_the_allocation(
    db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(service, "draw_seed", lambda: 4242)
    study = service.create_study(db, design=_paper("paper"), actor="t")
    assert study.seed == 4242
    people = [service.register_participant(db, study=study, actor="t") for _ in range(4)]
    assert [tuple(p.condition_order) for p in people] == build_allocation_table(["gestures", "remote"], 16, 4242)[:4]


def test_a_design_that_states_a_seed_keeps_it(db: Session) -> None:
    study = service.create_study(db, design=service.parse_design(THREE_WAY, filename="three.yaml"), actor="t")
    assert study.seed == 7
    audit = db.scalar(select(Audit).where(Audit.action == "study.create"))
    assert audit is not None and audit.details["seed_source"] == "design"


def test_set_seed_until_the_first_allocation(db: Session) -> None:
    study = service.create_study(db, design=_paper("paper"), actor="t")
    old = study.seed
    assert service.set_seed(db, study=study, seed=99, actor="alice") == 99
    assert study.seed == 99 and study.design["seed"] == 99
    audit = db.scalar(select(Audit).where(Audit.action == "study.seed"))
    assert audit is not None and audit.actor == "alice"
    assert audit.details["old"] == old and audit.details["new"] == 99 and audit.details["drawn"] is False
    event = db.scalar(select(Event).where(Event.study_id == study.id, Event.type == "study.seed_changed"))
    assert event is not None and event.payload == {"old": old, "new": 99, "drawn": False}
    assert verify_chain(db, study_id=study.id) is None
    with pytest.raises(StudyError, match="0 to 2147483647"):
        service.set_seed(db, study=study, seed=MAX_SEED + 1, actor="t")

    first = service.register_participant(db, study=study, actor="t")
    assert tuple(first.condition_order) == build_allocation_table(["gestures", "remote"], 16, 99)[0]
    with pytest.raises(SeedLocked, match=r"fixed: the first participant was allocated from it \(P01 on"):
        service.set_seed(db, study=study, seed=5, actor="t")
    db.rollback()
    assert service.get_study(db, slug="paper").seed == 99


@pytest.mark.parametrize("text", ["", "abc", "-1", "1.5", "2147483648", "9" * 50, "²", "\u0661\u0662", "1e3"])
def test_a_typed_seed_that_is_not_one_is_refused(text: str) -> None:
    with pytest.raises(StudyError, match="A seed is a whole number from 0 to 2147483647"):
        service.seed_from_form(text)


def test_console_seed_form_then_read_only_after_the_first_allocation(
    logged_in: tuple[TestClient, str], db: Session, monkeypatch: pytest.MonkeyPatch
) -> None:
    client, token = logged_in
    client.post("/studies", data={"preset": "paper", "csrf_token": token})
    page = client.get("/studies/paper").text
    seed = service.get_study(db, slug="paper").seed
    assert 'id="seed-form"' in page and f'name="seed" value="{seed}"' in page

    changed = client.post("/studies/paper/seed", data={"seed": "12345", "csrf_token": token}, follow_redirects=False)
    assert changed.status_code == 303
    page = client.get("/studies/paper").text
    assert f"The seed is now 12345 (was {seed})." in page and 'value="12345"' in page

    for bad in ("twelve", "-3", "2147483648"):
        refused = client.post("/studies/paper/seed", data={"seed": bad, "csrf_token": token})
        assert refused.status_code == 400 and "A seed is a whole number" in refused.text
    monkeypatch.setattr(service, "draw_seed", lambda: 777)
    drawn = client.post("/studies/paper/seed", data={"seed": "", "draw": "1", "csrf_token": token})
    assert drawn.status_code == 200 and "The seed is now 777 (was 12345)." in drawn.text

    client.post("/studies/paper/participants", data={"csrf_token": token})
    locked = client.post("/studies/paper/seed", data={"seed": "1", "csrf_token": token})
    assert locked.status_code == 409
    assert "The seed of &#39;paper&#39; is fixed" in locked.text and "It stays 777." in locked.text
    assert 'id="seed-form"' not in locked.text and '<code id="seed-value">777</code>' in locked.text
    db.expire_all()
    study = service.get_study(db, slug="paper")
    assert study.seed == 777
    assert tuple(study.participants[0].condition_order) == build_allocation_table(["gestures", "remote"], 16, 777)[0]
    changes = db.scalars(select(Audit.details).where(Audit.action == "study.seed").order_by(Audit.id)).all()
    assert [(c["old"], c["new"], c["drawn"]) for c in changes] == [(seed, 12345, False), (12345, 777, True)]


def test_the_allocation_hash_is_recomputable_and_changes_with_any_allocation(db: Session) -> None:
    study = service.create_study(db, design=service.parse_design(THREE_WAY, filename="three.yaml"), actor="t")
    empty = service.allocation_record(study)
    people = [service.register_participant(db, study=study, actor="t") for _ in range(3)]
    service.exclude_participant(db, participant=people[0], reason="left early", actor="t")
    refill = service.register_participant(db, study=study, actor="t")
    db.refresh(study)  # its participants, as a request's get_study loads them
    record = service.allocation_record(study)

    # The document as docs/analysis.md describes it, and its hash computed here from that description.
    expected_rows = sorted(({"code": p.code, "slot": p.slot, "order": list(p.condition_order)}
                            for p in [*people, refill]), key=lambda row: row["code"])
    assert record["document"] == {"algorithm": ALGORITHM, "seed": 7, "conditions": ["gestures", "remote", "speech"],
                                  "participants": expected_rows}
    canonical = json.dumps(record["document"], sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    assert record["sha256"] == hashlib.sha256(canonical.encode("utf-8")).hexdigest()
    assert record["seed"] == 7 and record["table_sha256"] == study.allocation_hash
    assert empty["sha256"] != record["sha256"] and empty["table_sha256"] is None
    assert refill.slot == people[0].slot  # the excluded participant's slot was refilled: both are listed

    # Any change to who got what changes the hash: here P02's order swapped for P03's.
    people[1].condition_order, people[2].condition_order = people[2].condition_order, people[1].condition_order
    db.commit()
    db.refresh(study)
    assert service.allocation_record(study)["sha256"] != record["sha256"]


def test_cli_creates_a_study_with_its_own_seed_and_changes_it(
    db: Session, settings: Settings, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from study_app import cli
    from study_app.config import get_settings

    monkeypatch.setenv("STUDY_APP_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("STUDY_APP_DATABASE_URL", settings.resolved_database_url())
    get_settings.cache_clear()
    design = tmp_path / "three.yaml"
    design.write_text(THREE_WAY, encoding="utf-8")
    try:
        assert cli.main(["study", "create", "--preset", "paper", "--slug", "one"]) == 0
        assert cli.main(["study", "create", "--preset", "paper", "--slug", "two"]) == 0
        out = capsys.readouterr().out
        assert out.count("(drawn at random)") == 2
        assert cli.main(["study", "create", "--design", str(design)]) == 0
        assert "'three-way' with seed 7 (from the design)" in capsys.readouterr().out
        assert cli.main(["study", "create", "--preset", "paper", "--slug", "four", "--seed", "31"]) == 0
        assert "seed 31 (from the design)" in capsys.readouterr().out
        seeds = {s.slug: s.seed for s in service.list_studies(db)}
        assert seeds["one"] != seeds["two"] and seeds["three-way"] == 7 and seeds["four"] == 31

        assert cli.main(["study", "create", "--preset", "paper", "--slug", "five", "--seed", "-1"]) == 2
        assert capsys.readouterr().err.startswith("study-app: --seed: ")
        assert cli.main(["study", "create", "--design", str(tmp_path / "missing.yaml")]) == 2
        assert "missing.yaml" in capsys.readouterr().err

        assert cli.main(["study", "seed", "one", "555"]) == 0
        assert f"Seed of 'one': 555 (was {seeds['one']})." in capsys.readouterr().out
        assert cli.main(["study", "seed", "one", "5x"]) == 2
        assert "A seed is a whole number" in capsys.readouterr().err
        assert cli.main(["study", "seed", "one"]) == 0
        assert capsys.readouterr().out.startswith("one\tseed 555\tallocation ")
        db.expire_all()
        service.register_participant(db, study=service.get_study(db, slug="one"), actor="t")
        assert cli.main(["study", "seed", "one", "--draw"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is fixed" in err and "Traceback" not in err
    finally:
        get_settings.cache_clear()


def test_the_allocation_document_is_canonical() -> None:
    from study_app.studies.allocation import AllocatedParticipant, allocation_hash, participant_allocation

    rows: list[AllocatedParticipant] = [{"code": "P02", "slot": 2, "order": ["b", "a"]},
                                        {"code": "P01", "slot": 1, "order": ["a", "b"]}]
    forward = participant_allocation(seed=3, conditions=["a", "b"], participants=rows)
    backward = participant_allocation(seed=3, conditions=["a", "b"], participants=rows[::-1])
    assert forward == backward and allocation_hash(forward) == allocation_hash(backward)
    other_seed = participant_allocation(seed=4, conditions=["a", "b"], participants=rows)
    assert allocation_hash(other_seed) != allocation_hash(forward)
    with pytest.raises(ValueError, match="seed must be an integer"):
        participant_allocation(seed=True, conditions=["a", "b"], participants=rows)
