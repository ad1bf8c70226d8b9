"""Server-side login sessions: one row per console login, revocable.

A login made before this revision (a cookie holding only the account id) is no longer accepted:
everyone logs in once more after the upgrade.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18 04:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "login_session",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("last_seen_at", sa.DateTime(), nullable=False),
        sa.Column("revoked_at", sa.DateTime(), nullable=True),
        sa.Column("revoked_reason", sa.String(length=32), nullable=True),
        sa.Column("client", sa.String(length=64), nullable=True),
        sa.ForeignKeyConstraint(
            ["experimenter_id"], ["experimenter.id"],
            name=op.f("fk_login_session_experimenter_id_experimenter"), ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_login_session")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_login_session_token_hash")),
    )
    op.create_index(op.f("ix_login_session_experimenter_id"), "login_session", ["experimenter_id"])


def downgrade() -> None:
    op.drop_index(op.f("ix_login_session_experimenter_id"), table_name="login_session")
    op.drop_table("login_session")
