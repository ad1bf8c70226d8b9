"""The `study-app` command: serve, demo, db, user, participant, allocation, verify-log, backup (and analyze)."""

from __future__ import annotations

import argparse
import gc
import getpass
import json
import sqlite3
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from study_app.config import Settings, get_settings


class CliError(Exception):
    """A failure the user can act on: printed as one line, exit status 2."""


def _session(settings: Settings) -> Session:
    from study_app.db import make_engine, make_session_factory
    from study_app.migrate import check_current

    url = settings.resolved_database_url()
    try:
        check_current(url)
    except RuntimeError as exc:
        raise CliError(str(exc)) from exc
    return make_session_factory(make_engine(url))()


def cmd_serve(args: argparse.Namespace, settings: Settings) -> int:
    import uvicorn

    from study_app.main import create_app
    from study_app.migrate import DatabaseNotCurrent

    if args.camera:  # the live camera: a video file played as the camera, "opencv:N" or "browser"
        settings = settings.model_copy(update={"camera": args.camera})
    try:
        app = create_app(settings)
    except DatabaseNotCurrent as exc:
        raise CliError(str(exc)) from exc
    host, port = args.host or settings.host, args.port or settings.port
    print(f"Study platform on http://{host}:{port}/  (data in {settings.data_dir.resolve()})", flush=True)
    # The ~250,000 objects of the imports (pandas, scipy, SQLAlchemy...) live as long as the process:
    # frozen, the garbage collector stops walking them, and a full collection no longer pauses the
    # event loop (and a Stop) for ~80-100 ms.
    gc.collect()
    gc.freeze()
    # No WebSocket compression: on a lab LAN it only costs CPU on the command path (about 0.5 ms a command).
    uvicorn.run(app, host=host, port=port, log_level="info", ws_per_message_deflate=False)
    return 0


def cmd_db(args: argparse.Namespace, settings: Settings) -> int:
    from study_app import migrate

    url = settings.resolved_database_url()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    if args.db_command == "upgrade":
        migrate.upgrade(url, args.revision)
        print(f"Database at migration {migrate.current_revision(url)}.")
    elif args.db_command == "downgrade":
        migrate.downgrade(url, args.revision)
        print(f"Database at migration {migrate.current_revision(url) or 'none (empty)'}.")
    else:
        current = migrate.current_revision(url) or "none (empty)"
        print(f"current: {current}; code head: {migrate.head_revision()}")
    return 0


def _read_new_password(generate: bool) -> tuple[str, bool]:
    from study_app.auth.service import generate_password

    if generate or not sys.stdin.isatty():
        return generate_password(), True
    first = getpass.getpass("Password (empty to generate one): ")
    if not first:
        return generate_password(), True
    if getpass.getpass("Repeat it: ") != first:
        raise CliError("The two passwords differ.")
    return first, False


def cmd_user(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.auth import service

    with _session(settings) as db:
        if args.user_command == "add":
            password, generated = _read_new_password(args.generate)
            try:
                service.create_experimenter(db, username=args.name, password=password, role=args.role)
            except ValueError as exc:
                raise CliError(str(exc)) from exc
            print(f"Created {args.role} {args.name!r}.")
            if generated:
                print(f"Password: {password}")
        else:  # list
            for user in service.list_experimenters(db):
                print(f"{user.username}\t{user.role}\t{'active' if user.active else 'disabled'}")
    return 0


def cmd_participant(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.studies import service

    if not args.yes:
        raise CliError(f"Deleting {args.code}'s personal data cannot be undone: add --yes to do it.")
    with _session(settings) as db:
        try:
            study = service.get_study(db, slug=args.study)
            participant = service.get_participant(db, study=study, code=args.code)
            counts = service.delete_participant(db, settings, participant=participant, actor="cli")
        except ValueError as exc:  # unknown study or participant, deleted already, block running
            raise CliError(str(exc)) from exc
    print(f"Deleted the personal data of {args.code} in {args.study!r}: "
          + ", ".join(f"{value} {name.replace('_', ' ')}" for name, value in counts.items())
          + ". The code stays as a tombstone; the event log is intact.")
    return 0


def cmd_demo(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.demo import ensure_demo

    with _session(settings) as db:
        for line in ensure_demo(db, first_run=args.first_run, simulate=args.participants):
            print(line)
    return 0


def cmd_allocation(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.studies.allocation import allocation_as_json

    conditions = [c.strip() for c in args.conditions.split(",")]
    try:
        table = allocation_as_json(conditions, args.participants, args.seed)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    if args.json:
        print(json.dumps(table))
    else:
        for row in table:
            print(f"{row['slot']:>4}  {' -> '.join(row['order'])}")
    return 0


def cmd_verify_log(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.studies.service import get_study
    from study_app.wizard.eventlog import count_events, verify_chain

    with _session(settings) as db:
        try:
            study = get_study(db, slug=args.study)
        except ValueError as exc:
            raise CliError(str(exc)) from exc
        broken = verify_chain(db, study_id=study.id)
        if broken:
            print(f"BROKEN at event {broken.seq}: {broken.reason}")
            return 1
        print(f"OK: {count_events(db, study_id=study.id)} events of {study.slug!r}, hash chain intact.")
    return 0


def cmd_report(args: argparse.Namespace, settings: Settings) -> int:
    from study_app.reports.service import write_report
    from study_app.studies.service import get_study

    with _session(settings) as db:
        try:
            study = get_study(db, slug=args.study)
            written = write_report(db, study=study, out_dir=Path(args.out), formats=args.format.split(","))
        except (ValueError, RuntimeError) as exc:  # NotEnoughData, unknown format, PDF libraries missing
            raise CliError(str(exc)) from exc
    for name, path in written.items():
        print(f"{name}\t{path}")
    return 0


def cmd_backup(args: argparse.Namespace, settings: Settings) -> int:
    url = settings.resolved_database_url()
    if not url.startswith("sqlite:///"):
        print(
            "The database is PostgreSQL: back it up with pg_dump, e.g.\n"
            '  pg_dump --format=custom --file=study.dump "$STUDY_APP_DATABASE_URL"\n'
            "(use the URL without the '+psycopg' driver part)."
        )
        return 0
    source_path = Path(url.removeprefix("sqlite:///"))
    if not source_path.exists():
        raise CliError(f"No database file at {source_path}.")
    out = Path(args.out)
    if out.exists():
        raise CliError(f"{out} exists already; choose a new file name.")
    # The online backup API copies a consistent snapshot even while the server is writing.
    try:
        with sqlite3.connect(source_path) as source, sqlite3.connect(out) as target:
            source.backup(target)
    except sqlite3.Error as exc:
        raise CliError(f"Could not write the backup to {out}: {exc}") from exc
    print(f"Backed up {source_path} to {out}.")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="study-app", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    serve = sub.add_parser("serve", help="serve the console (the database must be up to date)")
    serve.add_argument("--host")
    serve.add_argument("--port", type=int)
    serve.add_argument("--camera", help="default live camera: a video file (e.g. clip.avi), opencv:N or browser")
    serve.set_defaults(func=cmd_serve)

    db = sub.add_parser("db", help="database migrations")
    db_sub = db.add_subparsers(dest="db_command", required=True)
    up = db_sub.add_parser("upgrade")
    up.add_argument("revision", nargs="?", default="head")
    down = db_sub.add_parser("downgrade")
    down.add_argument("revision")
    db_sub.add_parser("current")
    db.set_defaults(func=cmd_db)

    user = sub.add_parser("user", help="experimenter accounts")
    user_sub = user.add_subparsers(dest="user_command", required=True)
    add = user_sub.add_parser("add")
    add.add_argument("name")
    add.add_argument("--role", default="experimenter", choices=["admin", "experimenter", "analyst"])
    add.add_argument("--generate", action="store_true", help="generate the password instead of prompting")
    user_sub.add_parser("list")
    user.set_defaults(func=cmd_user)

    participant = sub.add_parser("participant", help="participants (delete: consent withdrawn)")
    participant_sub = participant.add_subparsers(dest="participant_command", required=True)
    delete = participant_sub.add_parser(
        "delete", help="delete a participant's personal data (recordings, answers, demographics, pairings)"
    )
    delete.add_argument("study", help="study slug")
    delete.add_argument("code", help="participant code")
    delete.add_argument("--yes", action="store_true", help="really delete (it cannot be undone)")
    participant.set_defaults(func=cmd_participant)

    demo = sub.add_parser("demo", help="create the demo study from the paper preset")
    demo.add_argument("--first-run", action="store_true", help="also create the first admin if there is none")
    demo.add_argument("--participants", type=int, default=15, help="simulated participants (0 for none)")
    demo.set_defaults(func=cmd_demo)

    alloc = sub.add_parser("allocation", help="print a counterbalanced allocation table")
    alloc.add_argument("--conditions", required=True, help="comma-separated condition codes")
    alloc.add_argument("--participants", type=int, required=True)
    alloc.add_argument("--seed", type=int, required=True)
    alloc.add_argument("--json", action="store_true")
    alloc.set_defaults(func=cmd_allocation)

    verify = sub.add_parser("verify-log", help="check a study's event hash chain")
    verify.add_argument("study", help="study slug")
    verify.set_defaults(func=cmd_verify_log)

    report = sub.add_parser("report", help="write a study's report and exports")
    report.add_argument("study", help="study slug")
    report.add_argument("--out", required=True, help="folder to write into")
    report.add_argument("--format", default="html,pdf,csv,sav,tex", help="html,pdf,csv,sav,tex,codebook,json")
    report.set_defaults(func=cmd_report)

    backup = sub.add_parser("backup", help="consistent copy of the SQLite database")
    backup.add_argument("--out", required=True)
    backup.set_defaults(func=cmd_backup)

    from study_app.wizard.export import add_parser as add_export_events

    add_export_events(sub)
    from study_app.robot.check import add_parser as add_robot_check

    add_robot_check(sub)
    from study_app.live.export import add_parser as add_export_gestures

    add_export_gestures(sub)
    for register in _optional_commands():
        register(sub)
    return parser


def _optional_commands() -> list[Callable[[argparse._SubParsersAction[Any]], None]]:
    registrars: list[Callable[[argparse._SubParsersAction[Any]], None]] = []
    try:
        from study_app.analysis.cli import add_parser as add_analyze
    except ImportError:
        pass
    else:
        registrars.append(add_analyze)
    return registrars


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    settings = get_settings()
    try:
        func = args.func
        # Subcommands registered by other packages take only args.
        if func.__module__ == __name__:
            return int(func(args, settings))
        return int(func(args))
    except CliError as exc:
        print(f"study-app: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
