"""Per-study membership: owner, experimenter and analyst per study.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18 04:30:00
"""

from __future__ import annotations

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
