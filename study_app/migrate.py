"""Alembic driven from code: upgrade, downgrade and the "is this database current?" check."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory

from study_app.db import make_engine

ALEMBIC_INI = Path(__file__).resolve().parent.parent / "alembic.ini"


class DatabaseNotCurrent(RuntimeError):
    """The database is behind (or ahead of) the code's migrations."""


class MigrationRefused(RuntimeError):
    """A migration found data it cannot convert safely; it stopped before changing anything and its
    message says what to fix."""


def alembic_config(database_url: str) -> Config:
    config = Config(str(ALEMBIC_INI))
    config.attributes["database_url"] = database_url
    return config


def upgrade(database_url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(database_url), revision)


def downgrade(database_url: str, revision: str) -> None:
    command.downgrade(alembic_config(database_url), revision)


def head_revision() -> str | None:
    return ScriptDirectory.from_config(alembic_config("")).get_current_head()


def current_revision(database_url: str) -> str | None:
    engine = make_engine(database_url)
    try:
        with engine.connect() as connection:
            return MigrationContext.configure(connection).get_current_revision()
    finally:
        engine.dispose()


def check_current(database_url: str) -> None:
    current, head = current_revision(database_url), head_revision()
    if current != head:
        raise DatabaseNotCurrent(
            f"The database is at migration {current or 'none (empty)'} but the code needs {head}. "
            "Run `study-app db upgrade` (or `make serve`, which upgrades) and start again."
        )
