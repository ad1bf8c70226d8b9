"""Per-study membership: owner, experimenter and analyst per study.

Every existing study is given to the account that created it (`study.created_by_id`) as its owner,
so nobody loses a study they made. A study with no recorded creator (made by the CLI's `demo`, or
by an earlier version before creators were recorded) gets no member: it stays reachable by admins
only, until an admin adds its members on the study page or with `study-app members`.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18 04:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "study_member",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("added_at", sa.DateTime(), nullable=False),
        sa.Column("added_by_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["study_id"], ["study.id"], name=op.f("fk_study_member_study_id_study"), ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["experimenter_id"], ["experimenter.id"],
            name=op.f("fk_study_member_experimenter_id_experimenter"), ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["added_by_id"], ["experimenter.id"],
            name=op.f("fk_study_member_added_by_id_experimenter"), ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_study_member")),
        sa.UniqueConstraint("study_id", "experimenter_id", name=op.f("uq_study_member_study_id_experimenter_id")),
    )
    op.create_index(op.f("ix_study_member_experimenter_id"), "study_member", ["experimenter_id"])
    # Creators become owners; added_at is the study's own creation time, added_by stays empty.
    op.execute(
        "INSERT INTO study_member (study_id, experimenter_id, role, added_at) "
        "SELECT id, created_by_id, 'owner', created_at FROM study WHERE created_by_id IS NOT NULL"
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_study_member_experimenter_id"), table_name="study_member")
    op.drop_table("study_member")
