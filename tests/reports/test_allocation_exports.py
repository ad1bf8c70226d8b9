"""The seed and the allocation hash in the report and in every export, recomputable by a reader."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path

import pyreadstat
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session
from support import join_study

from study_app.demo import ensure_demo
from study_app.reports import service
from study_app.studies.service import get_study, register_participant


@pytest.fixture
def demo(db: Session) -> str:
    list(ensure_demo(db, first_run=False, simulate=6))
    return "demo"


def _recomputed(document: dict[str, object]) -> str:
    """The hash as docs/analysis.md tells a reader to compute it."""
    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def test_every_export_names_the_seed_and_the_allocation_hash(db: Session, demo: str, tmp_path: Path) -> None:
    study = get_study(db, slug=demo)
    report = service.build_report(db, study=study)
    results = json.loads(report.file("json", "results.json"))
    allocation = results["allocation"]
    assert allocation["seed"] == study.seed and allocation["table_sha256"] == study.allocation_hash
    assert allocation["sha256"] == _recomputed(allocation["document"])
    people = {p.code: p for p in study.participants}
    assert {row["code"]: (row["slot"], row["order"]) for row in allocation["document"]["participants"]} == {
        code: (p.slot, p.condition_order) for code, p in people.items()}
    sha = allocation["sha256"]

    rows = list(csv.DictReader(io.StringIO(report.file("csv", "allocation.csv").decode("utf-8"))))
    assert [r["participant"] for r in rows] == sorted(people)
    for row in rows:
        assert row["order"] == "-".join(people[row["participant"]].condition_order)
        assert int(row["slot"]) == people[row["participant"]].slot
        assert row["seed"] == str(study.seed) and row["allocation_sha256"] == sha

    codebook = report.file("codebook", "codebook.md").decode("utf-8")
    assert "## Allocation (`allocation.csv`)" in codebook and f"Seed: `{study.seed}`" in codebook and sha in codebook
    assert report.file("tex", "tables.tex").decode("utf-8").startswith(f"% Seed {study.seed}; allocation SHA-256 {sha}")
    sav = tmp_path / "study.sav"
    sav.write_bytes(report.file("sav", "study.sav"))
    _, meta = pyreadstat.read_sav(str(sav), metadataonly=True)
    assert f"Seed {study.seed}." in meta.notes and sha in meta.notes and str(study.allocation_hash) in meta.notes

    html = report.html()
    assert f"<dt>Seed</dt><dd>{study.seed}</dd>" in html
    assert f'<dt>Allocation hash (SHA-256)</dt><dd><code class="hash">{sha}</code></dd>' in html


def test_a_new_allocation_gives_the_report_a_new_hash(db: Session, demo: str) -> None:
    study = get_study(db, slug=demo)
    before = json.loads(service.build_report(db, study=study).file("json", "results.json"))["allocation"]
    register_participant(db, study=study, actor="t")  # no answers: not analysed, but allocated
    db.expire_all()  # as the next request's session would load it
    study = get_study(db, slug=demo)
    after = json.loads(service.build_report(db, study=study).file("json", "results.json"))["allocation"]
    assert len(after["document"]["participants"]) == len(before["document"]["participants"]) + 1
    assert after["sha256"] != before["sha256"] and after["sha256"] == _recomputed(after["document"])


def test_allocation_csv_is_a_download(logged_in: tuple[TestClient, str], db: Session, demo: str) -> None:
    client, _ = logged_in
    join_study(db, get_study(db, slug=demo), "alice", role="analyst")
    response = client.get("/studies/demo/report/allocation.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    assert response.text.startswith("participant,slot,order,seed,allocation_sha256\n")
    assert 'filename="demo-allocation.csv"' in response.headers["content-disposition"]
