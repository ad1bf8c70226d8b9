"""Server-side login sessions and account administration.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18 04:30:00
"""

from __future__ import annotations

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
