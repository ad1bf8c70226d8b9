"""`study-app export-events` (block timelines from the event log, `study_app.wizard.export`) and
`export-gestures` (recorded blocks as a gesture_model dataset, `study_app.live.export`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from study_app.cli.common import CliError, Subparsers, open_session
from study_app.config import Settings


def cmd_export_events(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.audit import record_audit
    from study_app.studies.service import DELETED, get_participant, get_study
    from study_app.wizard.export import export_events

    out = Path(args.out)
    with open_session(settings) as db:
        try:
            study = get_study(db, slug=args.study)
            # A deleted participant (consent withdrawn) is left out, as in every report and export.
            codes = args.participant or [p.code for p in study.participants if p.status != DELETED]
            participants = [get_participant(db, study=study, code=code) for code in codes]
        except ValueError as exc:
            raise CliError(str(exc)) from exc
        deleted = [p.code for p in participants if p.status == DELETED]
        if deleted:
            raise CliError(f"Participant {deleted[0]} was deleted (consent withdrawn): their events are not exported.")
        for participant in participants:
            for path in export_events(db, study=study, participant=participant, out_dir=out):
                print(path)
        record_audit(db, actor="cli", action="export.events", study_id=study.id,
                     details={"participants": codes, "out": str(out)})
        db.commit()
    return 0


def cmd_export_gestures(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.audit import record_audit
    from study_app.live.export import export_gestures
    from study_app.studies.exceptions import StudyError

    with open_session(settings) as db:
        try:
            dataset = export_gestures(db, settings, study_slug=args.study, out=args.out, pre_s=args.pre_s,
                                      post_s=args.post_s)
        except (ValueError, StudyError) as exc:
            raise CliError(str(exc)) from exc
        record_audit(db, actor="cli", action="export.gestures", details={"study": args.study, "out": str(args.out),
                                                                        "clips": len(dataset)})
        db.commit()
    counts = dataset.manifest.groupby("gesture").size().to_dict() if len(dataset) else {}
    print(f"{len(dataset)} clips from {len(dataset.subjects()) if len(dataset) else 0} participants into {args.out}"
          f" {counts}")
    return 0


def register(sub: Subparsers) -> None:
    events = sub.add_parser("export-events", help="write block timelines (JSONL and CSV) from the event log")
    events.add_argument("study", help="study slug")
    events.add_argument("--participant", action="append", help="participant code (repeatable; default: all)")
    events.add_argument("--out", required=True, help="folder to write into")
    events.set_defaults(func=cmd_export_events)

    gestures = sub.add_parser("export-gestures", help="write recorded blocks as a gesture_model dataset")
    gestures.add_argument("study", help="study slug")
    gestures.add_argument("out", help="dataset folder to write (gesture-model train --data OUT)")
    gestures.add_argument("--pre-s", type=float, default=2.0, help="seconds before each suggestion (default 2)")
    gestures.add_argument("--post-s", type=float, default=0.5, help="seconds after it (default 0.5)")
    gestures.set_defaults(func=cmd_export_gestures)
