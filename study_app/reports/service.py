"""From the database to the analysis: the tidy table of a study's answers, and its report (rendered in
memory once per export format, served from memory; `write_report` writes it out for the CLI)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from study_app.analysis.agreement import wizard_model_agreement
from study_app.analysis.study import StudyAnalysis, analyze_study
from study_app.analysis.tidy import TIDY_COLUMNS
from study_app.audit import record_audit
from study_app.events.models import Event
from study_app.questionnaire.library import get_instrument
from study_app.questionnaire.models import Answer, Response
from study_app.reports.exceptions import NotEnoughData
from study_app.studies.models import Block, Condition, Participant, Study


def analysed_instruments(study: Study) -> list[str]:
    """The after-block instruments scored as scale means: those the ANOVAs compare across conditions."""
    ids = study.design.get("instruments", {}).get("after_each_block", [])
    return [i for i in ids if get_instrument(i).scoring == "mean"]


def tidy_from_database(db: Session, *, study: Study) -> pd.DataFrame:
    """One row per participant x condition x item of the submitted after-block questionnaires.

    Items are named `<instrument>.<item>` and scales `<scale>` (prefixed with the instrument when a
    study gives several), so the same table can hold more than one instrument.
    """
    instrument_ids = analysed_instruments(study)
    rows = db.execute(
        select(
            Participant.code,
            Participant.condition_order,
            Participant.excluded,
            Condition.code,
            Block.period,
            Response.instrument_id,
            Answer.item_key,
            Answer.value,
        )
        .join(Response, Response.id == Answer.response_id)
        .join(Block, Block.id == Response.block_id)
        .join(Condition, Condition.id == Block.condition_id)
        .join(Participant, Participant.id == Response.participant_id)
        .where(
            Participant.study_id == study.id,
            Response.status == "submitted",
            Response.instrument_id.in_(instrument_ids),
        )
        .order_by(Participant.id, Block.period, Answer.id)
    ).all()
    several = len(instrument_ids) > 1
    records = []
    for code, order, excluded, condition, period, instrument_id, item_key, value in rows:
        instrument = get_instrument(instrument_id)
        scale = instrument.scale_of(item_key)
        number = value.get("v") if isinstance(value, dict) else None
        if scale is None or not isinstance(number, int | float):
            continue  # unscored items (free text, choices) are not part of the scale analysis
        records.append(
            {
                "participant": code,
                "condition": condition,
                "period": period,
                "order": "-".join(order),
                "item": f"{instrument_id}.{item_key}" if several else item_key,
                "scale": f"{instrument_id}.{scale}" if several else scale,
                "value": float(number),
                "excluded": bool(excluded),
            }
        )
    return pd.DataFrame.from_records(records, columns=TIDY_COLUMNS)


def demographics_from_database(db: Session, *, study: Study) -> pd.DataFrame | None:
    """Age and gender of the included participants: entered at registration or answered on the tablet."""
    people = db.scalars(
        select(Participant).where(Participant.study_id == study.id, Participant.excluded.is_(False))
    ).all()
    tablet = {
        (participant_id, item): value.get("v")
        for participant_id, item, value in db.execute(
            select(Response.participant_id, Answer.item_key, Answer.value)
            .join(Answer, Answer.response_id == Response.id)
            .where(Response.instrument_id == "demographics", Response.status == "submitted")
        )
    }
    records = [
        {
            "participant": p.code,
            "age": p.demographics.get("age", tablet.get((p.id, "age"))),
            "gender": p.demographics.get("gender", tablet.get((p.id, "gender"))),
        }
        for p in people
    ]
    frame = pd.DataFrame.from_records(records, columns=["participant", "age", "gender"])
    return frame if frame["age"].notna().any() else None


def response_range(study: Study) -> tuple[float, float]:
    """The instruments' answer range (1-7 for kirby_hri), not the range the answers happen to cover."""
    ranges = [
        get_instrument(i).point_range(item)
        for i in analysed_instruments(study)
        for item in get_instrument(i).items_in_order
        if get_instrument(i).scale_of(item.key)
    ]
    return (min(low for low, _ in ranges), max(high for _, high in ranges))


def item_texts(study: Study) -> dict[str, str]:
    texts = {}
    instrument_ids = analysed_instruments(study)
    for instrument_id in instrument_ids:
        instrument = get_instrument(instrument_id)
        for item in instrument.items_in_order:
            key = f"{instrument_id}.{item.key}" if len(instrument_ids) > 1 else item.key
            texts[key] = instrument.text(item)
    return texts


def submitted_count(db: Session, *, study: Study) -> int:
    """How many questionnaires are in: the report page reloads when this changes."""
    return (
        db.scalar(
            select(func.count())
            .select_from(Response)
            .join(Participant, Participant.id == Response.participant_id)
            .where(Participant.study_id == study.id, Response.status == "submitted")
        )
        or 0
    )


def agreement_from_events(db: Session, *, study: Study) -> dict[str, Any] | None:
    """Wizard-model agreement from the logged decisions on model suggestions (None when there are none)."""
    payloads = db.scalars(
        select(Event.payload)
        .join(Participant, Participant.id == Event.participant_id)
        .where(
            Event.study_id == study.id, Event.type == "prediction.decision", Participant.excluded.is_(False)
        )
        .order_by(Event.seq)
    ).all()
    decisions = pd.DataFrame.from_records(
        [
            {
                "suggested": p.get("suggested_command"),
                "executed": p.get("command") or "none",
                "decision": p.get("decision"),
                "latency_ms": p.get("decision_latency_ms"),
            }
            for p in payloads
            if p.get("decision") in ("accept", "auto_accept", "override", "reject")
        ],
        columns=["suggested", "executed", "decision", "latency_ms"],
    )
    if decisions.empty:
        return None
    return wizard_model_agreement(decisions, accepted_values=("accept", "auto_accept"))


@dataclass
class StudyReport:
    title: str
    analysis: StudyAnalysis
    design: dict[str, Any]
    demographics: pd.DataFrame | None
    item_text: dict[str, str]
    agreement: dict[str, Any] | None = None
    # Rendered in memory on first request, kept per format: {"csv": {"long.csv": b"...", ...}, ...}.
    files: dict[str, dict[str, bytes]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def exports(self, export_format: str) -> dict[str, bytes]:
        """Every file of one export format (csv gives three) by name, rendered once and kept."""
        from study_app.analysis.exports import render_exports

        with self.lock:
            if export_format not in self.files:
                self.files[export_format] = render_exports(
                    self.analysis,
                    formats=[export_format],
                    title=self.title,
                    design=self.design,
                    demographics=self.demographics,
                    item_text=self.item_text,
                    agreement=self.agreement,
                )
            return self.files[export_format]

    def file(self, export_format: str, name: str) -> bytes:
        """One export file (its format rendered once and kept)."""
        return self.exports(export_format)[name]

    def html(self) -> str:
        return self.file("html", "report.html").decode("utf-8")


# Reports are costly (figures, PDF): keep the latest few, keyed by the data they were computed from.
_CACHE: OrderedDict[tuple[Any, ...], StudyReport] = OrderedDict()
_CACHE_LOCK = threading.Lock()
_CACHE_SIZE = 8


def data_version(db: Session, *, study: Study) -> tuple[Any, ...]:
    """Changes whenever the report's input changes: responses submitted, exclusions, the design."""
    latest = db.scalar(
        select(func.max(Response.submitted_at))
        .join(Participant, Participant.id == Response.participant_id)
        .where(Participant.study_id == study.id)
    )
    excluded = tuple(
        db.scalars(
            select(Participant.id).where(Participant.study_id == study.id, Participant.excluded.is_(True))
        )
    )
    database = str(db.get_bind().engine.url)
    last_event = db.scalar(select(func.max(Event.seq)).where(Event.study_id == study.id))
    return (
        database,
        study.id,
        study.design_version,
        submitted_count(db, study=study),
        latest,
        excluded,
        last_event,
    )


def build_report(db: Session, *, study: Study) -> StudyReport:
    key = data_version(db, study=study)
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    report = _compute_report(db, study=study)
    with _CACHE_LOCK:
        _CACHE[key] = report
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return report



def export_file(db: Session, *, study: Study, export_format: str, file_name: str, actor: str,
                experimenter_id: int | None = None) -> bytes:
    """One file of the study's report and exports (rendered in memory), audited as downloaded."""
    data = build_report(db, study=study).file(export_format, file_name)
    record_audit(db, actor=actor, experimenter_id=experimenter_id, action="report.export",
                 study_id=study.id, target=file_name)
    db.commit()
    return data

def _compute_report(db: Session, *, study: Study) -> StudyReport:
    tidy = tidy_from_database(db, study=study)
    complete = tidy.groupby("participant")["condition"].nunique() if not tidy.empty else pd.Series(dtype=int)
    n_conditions = len(study.conditions)
    full = complete[complete == n_conditions].index
    if len(full[~full.isin(tidy.loc[tidy["excluded"], "participant"])]) < 2:
        raise NotEnoughData(
            "The report needs at least two included participants with questionnaires for every condition."
        )
    # Participants part-way through the study are left out until all their blocks are in.
    tidy = tidy[tidy["participant"].isin(full)]
    analysis = analyze_study(
        tidy,
        padjust=study.design.get("analysis", {}).get("padjust", "bonf"),
        conditions=[c.code for c in study.conditions],
        threshold=study.design.get("analysis", {}).get("alpha_threshold", 0.7),
        ss_type=int(study.design.get("analysis", {}).get("ss_type", 3)),
        value_range=response_range(study),
    )
    return StudyReport(
        title=study.title,
        analysis=analysis,
        design=_design_summary(study),
        demographics=demographics_from_database(db, study=study),
        item_text=item_texts(study),
        agreement=agreement_from_events(db, study=study),
    )


def _design_summary(study: Study) -> dict[str, Any]:
    design = study.design
    return {
        "Design": f"within-subject, {len(study.conditions)} conditions, counterbalanced order "
        "(Williams design in permuted blocks)",
        "Conditions": ", ".join(f"{c.code} ({c.label})" for c in study.conditions),
        "Tasks": ", ".join(t["code"] for t in design.get("tasks", [])),
        "Instruments": ", ".join(design.get("instruments", {}).get("after_each_block", [])),
        "Seed": str(study.seed),
        "Allocation table": study.allocation_hash or "not yet drawn",
    }


def write_report(db: Session, *, study: Study, out_dir: Path, formats: list[str]) -> dict[str, Path]:
    """The CLI's export: the report's in-memory files of `formats`, written into `out_dir`."""
    from study_app.analysis.exports import export_formats, write_files

    report = build_report(db, study=study)
    files: dict[str, bytes] = {}
    for export_format in export_formats(formats):
        files.update(report.exports(export_format))
    return write_files(files, out_dir)
