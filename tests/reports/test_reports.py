"""The report of a study from its database: tidy table, analysis, page and every download."""

from __future__ import annotations

import io
from pathlib import Path

import pandas as pd
import pyreadstat
import pytest
from fastapi.testclient import TestClient
from scipy import stats
from sqlalchemy.orm import Session
from support import join_study

from study_app.demo import ensure_demo
from study_app.reports import service
from study_app.reports.exceptions import NotEnoughData
from study_app.studies.service import get_study, register_participant


@pytest.fixture
def demo(db: Session) -> str:
    list(ensure_demo(db, first_run=False, simulate=6))
    return "demo"


def test_tidy_table_from_database_matches_the_answers(db: Session, demo: str) -> None:
    study = get_study(db, slug=demo)
    tidy = service.tidy_from_database(db, study=study)
    assert len(tidy) == 6 * 2 * 10  # participants x conditions x kirby items
    assert set(tidy["scale"]) == {"sociability", "naturalness", "security", "comfort"}
    first = study.participants[0]
    rows = tidy[tidy["participant"] == first.code]
    assert set(rows["order"]) == {"-".join(first.condition_order)}
    assert dict(zip(rows["condition"], rows["period"], strict=False)) == {
        c: i + 1 for i, c in enumerate(first.condition_order)
    }
    assert tidy["value"].between(1, 7).all()


def test_report_statistics_agree_with_an_independent_computation(db: Session, demo: str) -> None:
    study = get_study(db, slug=demo)
    report = service.build_report(db, study=study)
    tidy = service.tidy_from_database(db, study=study)
    means = tidy.groupby(["participant", "scale", "condition"])["value"].mean().unstack("condition")
    for scale in report.analysis.scales:
        scores = means.xs(scale, level="scale")
        t, p = stats.ttest_rel(scores["gestures"], scores["remote"])
        row = report.analysis.pairwise.query("scale == @scale").iloc[0]
        assert row["t"] == pytest.approx(t, rel=1e-9) and row["p_unc"] == pytest.approx(p, rel=1e-9)
        # With two conditions the repeated-measures F equals t squared.
        f = report.analysis.rm_anova.query("scale == @scale").iloc[0]["F"]
        assert f == pytest.approx(t**2, rel=1e-9)


def test_participant_part_way_is_left_out_until_complete(db: Session, demo: str) -> None:
    study = get_study(db, slug=demo)
    register_participant(db, study=study, actor="t")  # no answers yet
    report = service.build_report(db, study=study)
    assert report.analysis.n_subjects == 6


def test_report_needs_data(db: Session) -> None:
    list(ensure_demo(db, first_run=False, simulate=0))
    with pytest.raises(NotEnoughData):
        service.build_report(db, study=get_study(db, slug="demo"))


def test_report_page_and_every_download(
    logged_in: tuple[TestClient, str], db: Session, demo: str, tmp_path: Path
) -> None:
    client, _ = logged_in
    join_study(db, get_study(db, slug="demo"), "alice", role="analyst")  # the demo study has no creator
    page = client.get("/studies/demo/report")
    assert page.status_code == 200 and 'src="/studies/demo/report/view"' in page.text
    view = client.get("/studies/demo/report/view")  # the page's sandboxed frame
    assert view.status_code == 200 and "Cronbach" in view.text and "Bonferroni" in view.text
    assert "sandbox" in view.headers["content-security-policy"]
    assert client.get("/studies/demo/report/status").json() == {"submitted": 12}
    from study_app.reports.router import DOWNLOADS

    for name in DOWNLOADS:
        response = client.get(f"/studies/demo/report/{name}")
        assert response.status_code == 200, (name, response.text[:200])
        assert response.headers["content-disposition"].endswith(f'demo-{name}"')
        assert len(response.content) > 100, name
    long = pd.read_csv(io.BytesIO(client.get("/studies/demo/report/long.csv").content))
    assert len(long) == 120
    assert client.get("/studies/demo/report/report.pdf").content.startswith(b"%PDF")
    sav_path = tmp_path / "study.sav"
    sav_path.write_bytes(client.get("/studies/demo/report/study.sav").content)
    frame, meta = pyreadstat.read_sav(str(sav_path))
    assert len(frame) == 6 and meta.variable_value_labels
    assert client.get("/studies/demo/report/nope.txt").status_code == 404


def test_wizard_model_agreement_from_logged_decisions(db: Session, demo: str) -> None:
    from sklearn.metrics import cohen_kappa_score

    from study_app.events.log import append_event

    study = get_study(db, slug=demo)
    participant = study.participants[0]
    decisions = [
        ("turn_left", "accept", "turn_left", 420.0),
        ("turn_right", "accept", "turn_right", 380.0),
        ("move_closer", "override", "move_away", 910.0),
        ("look_up", "accept", "look_up", 300.0),
        ("look_down", "reject", None, 650.0),
        ("turn_left", "override", "turn_right", 1200.0),
    ]
    for suggested, decision, executed, latency in decisions:
        append_event(
            db,
            study_id=study.id,
            type="prediction.decision",
            actor="wizard",
            participant_id=participant.id,
            payload={
                "suggested_command": suggested,
                "decision": decision,
                "command": executed,
                "decision_latency_ms": latency,
            },
        )
    db.commit()
    agreement = service.build_report(db, study=study).agreement
    assert agreement is not None
    assert agreement["acceptance_rate"] == pytest.approx(3 / 6)
    suggested = [d[0] for d in decisions]
    executed = [d[2] or "none" for d in decisions]
    assert agreement["kappa"] == pytest.approx(cohen_kappa_score(suggested, executed))
    assert agreement["latency_median"] == pytest.approx(535.0)
    html = service.build_report(db, study=study).html()
    assert "Wizard-model agreement" in html and "κ" in html


def test_the_plans_sums_of_squares_reach_the_mixed_anova(db: Session, demo: str) -> None:
    from study_app.studies.schemas import AnalysisPlan

    assert AnalysisPlan().ss_type == 3 and AnalysisPlan(ss_type=2).ss_type == 2
    with pytest.raises(ValueError, match="ss_type"):
        AnalysisPlan(ss_type=1)
    study = get_study(db, slug=demo)
    default = service._compute_report(db, study=study)  # uncached: the design is changed below
    assert default.analysis.ss_type == 3 and set(default.analysis.mixed_anova["ss_type"]) == {3}
    assert "type III sums of squares" in default.html()
    study.design = {**study.design, "analysis": {**study.design.get("analysis", {}), "ss_type": 2}}
    type_2 = service._compute_report(db, study=study)
    assert type_2.analysis.ss_type == 2 and set(type_2.analysis.mixed_anova["ss_type"]) == {2}
    assert "type II sums of squares" in type_2.html()
