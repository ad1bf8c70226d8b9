"""One running block per robot: the robot a block runs on, unique among running blocks.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17 11:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

RUNNING = sa.text("status = 'running'")


def upgrade() -> None:
    with op.batch_alter_table("block") as batch:
        batch.add_column(sa.Column("robot", sa.String(length=64), nullable=True))
    # The block started last before this revision holds the robot (default id); older ones still
    # "running" (which earlier versions allowed) hold none and can be ended as usual.
    op.execute("UPDATE block SET robot = 'robot' WHERE id = (SELECT id FROM block WHERE status = 'running' "
               "ORDER BY started_at DESC LIMIT 1)")
    op.create_index("uq_block_running_robot", "block", ["robot"], unique=True,
                    sqlite_where=RUNNING, postgresql_where=RUNNING)


def downgrade() -> None:
    op.drop_index("uq_block_running_robot", table_name="block")
    with op.batch_alter_table("block") as batch:
        batch.drop_column("robot")
