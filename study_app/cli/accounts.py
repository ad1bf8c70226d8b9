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
        try:
            if args.user_command == "add":
                password, generated = _read_new_password(args.generate)
                service.create_experimenter(db, username=args.name, password=password, role=args.role)
                print(f"Created {args.role} {args.name!r}.")
                if generated:
                    print(f"Password: {password}")
            elif args.user_command == "disable":
                service.set_active(db, username=args.name, active=False, actor="cli")
                print(f"Disabled {args.name!r}; its logins ended (an open console closes at its next request).")
            elif args.user_command == "enable":
                service.set_active(db, username=args.name, active=True, actor="cli")
                print(f"Enabled {args.name!r}.")
            elif args.user_command == "reset-password":
                password = service.reset_password(db, username=args.name, actor="cli")
                print(f"New password of {args.name!r} (its logins ended): {password}")
            elif args.user_command == "role":
                service.set_role(db, username=args.name, role=args.role, actor="cli")
                print(f"{args.name!r} is now {args.role}.")
            else:  # list
                for user in service.list_experimenters(db):
                    print(f"{user.username}\t{user.role}\t{'active' if user.active else 'disabled'}")
        except ValueError as exc:  # AccountError: a sentence to show as is
            raise CliError(str(exc)) from exc
    return 0


def register(sub: Subparsers) -> None:
    from study_app.auth.models import ROLES

    user = sub.add_parser("user", help="experimenter accounts")
    user_sub = user.add_subparsers(dest="user_command", required=True)
    add = user_sub.add_parser("add")
    add.add_argument("name")
    add.add_argument("--role", default="experimenter", choices=ROLES)
    add.add_argument("--generate", action="store_true", help="generate the password instead of prompting")
    user_sub.add_parser("list")
    for name, help in (("disable", "end the account's logins and refuse new ones"),
                       ("enable", "let a disabled account log in again"),
                       ("reset-password", "print a new generated password; the account's logins end")):
        user_sub.add_parser(name, help=help).add_argument("name")
    role = user_sub.add_parser("role", help="change an account's role")
    role.add_argument("name")
    role.add_argument("role", choices=ROLES)
    user.set_defaults(func=cmd_user)
