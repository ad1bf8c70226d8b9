"""Participant codes in one canonical form, unique without regard to case.

Existing codes are upper-cased (the canonical form: `p01` becomes `P01`) and a unique index on
(study_id, upper(code)) is added. Codes that would collide once case is ignored stop the migration,
before anything changes, with the SQL to rename one. Codes from before the rules that start or end
with '_' or '-' (`P01_`) are kept as they are, only upper-cased: they stay readable and reachable,
and no new code can take that form (docs/privacy.md).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18 04:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from study_app.migrate import MigrationRefused

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

INDEX = "uq_participant_study_id_upper_code"


def _collisions(connection: sa.engine.Connection) -> list[str]:
    """One line per group of participants whose codes differ only in case."""
    rows = connection.execute(sa.text(
        "SELECT s.id, s.slug, p.id, p.code FROM participant p JOIN study s ON s.id = p.study_id "
        "WHERE EXISTS (SELECT 1 FROM participant q WHERE q.study_id = p.study_id "
        "AND upper(q.code) = upper(p.code) AND q.id <> p.id) ORDER BY s.id, upper(p.code), p.id"
    )).all()
    groups: dict[tuple[int, str, str], list[tuple[int, str]]] = {}
    for study_id, slug, participant_id, code in rows:
        groups.setdefault((study_id, slug, code.upper()), []).append((participant_id, code))
    return [
        f"study {slug!r} (id {study_id}): " + ", ".join(f"{code!r} (participant id {pid})" for pid, code in members)
        for (study_id, slug, _), members in groups.items()
    ]


def upgrade() -> None:
    connection = op.get_bind()
    collisions = _collisions(connection)
    if collisions:
        example_id = connection.execute(sa.text(
            "SELECT max(p.id) FROM participant p WHERE EXISTS (SELECT 1 FROM participant q WHERE "
            "q.study_id = p.study_id AND upper(q.code) = upper(p.code) AND q.id <> p.id)"
        )).scalar_one()
        raise MigrationRefused(
            "Migration 0005 stopped; nothing was changed. Participant codes now ignore case (p01 is P01), "
            "and these codes of one study differ only in case: " + "; ".join(collisions) + ". "
            "The app has no rename command: rename all but one of each group in the database, to a code "
            "not used in its study, e.g. `UPDATE participant SET code = 'P01B' WHERE id = "
            f"{example_id};` (sqlite3 data/study_app.sqlite3, or psql), then run `study-app db upgrade` "
            "again. The event log keeps the old code in its past events; recordings follow the "
            "participant's id."
        )
    op.execute("UPDATE participant SET code = upper(code) WHERE code <> upper(code)")
    op.create_index(INDEX, "participant", ["study_id", sa.text("upper(code)")], unique=True)


def downgrade() -> None:
    # The codes stay upper case: which ones were typed in lower case is not known any more.
    op.drop_index(INDEX, table_name="participant")
