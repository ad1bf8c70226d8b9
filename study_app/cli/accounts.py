"""`study-app user`: experimenter accounts."""

from __future__ import annotations

import argparse
import getpass
import sys

from study_app.cli.common import CliError, Subparsers, open_session
from study_app.config import Settings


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

    with open_session(settings) as db:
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


def register(sub: Subparsers) -> None:
    user = sub.add_parser("user", help="experimenter accounts")
    user_sub = user.add_subparsers(dest="user_command", required=True)
    add = user_sub.add_parser("add")
    add.add_argument("name")
    add.add_argument("--role", default="experimenter", choices=["admin", "experimenter", "analyst"])
    add.add_argument("--generate", action="store_true", help="generate the password instead of prompting")
    user_sub.add_parser("list")
    user.set_defaults(func=cmd_user)
