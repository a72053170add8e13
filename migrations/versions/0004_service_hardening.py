"""service hardening: upload leases, per-owner de-duplication, queued chains, stage beats

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

# 0001 created demos.sha256 UNIQUE without a name: give the reflected constraint one so batch
# mode (SQLite) can drop it; PostgreSQL named it demos_sha256_key.
NAMING = {"uq": "uq_%(table_name)s_%(column_0_name)s"}


def _old_unique_name() -> str:
    return "demos_sha256_key" if op.get_bind().dialect.name == "postgresql" else "uq_demos_sha256"


def upgrade() -> None:
    with op.batch_alter_table("uploads", schema=None) as batch_op:
        batch_op.add_column(sa.Column("lease_id", sa.String(length=32), nullable=True))
        batch_op.add_column(sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True))
    with op.batch_alter_table("demo_stages", schema=None) as batch_op:
        batch_op.add_column(sa.Column("beat_at", sa.DateTime(timezone=True), nullable=True))
    with op.batch_alter_table("demos", schema=None, naming_convention=NAMING) as batch_op:
        batch_op.add_column(sa.Column("pipeline_queued_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.drop_constraint(_old_unique_name(), type_="unique")
        batch_op.create_unique_constraint("uq_demos_owner_sha256", ["owner_id", "sha256"])


def downgrade() -> None:
    with op.batch_alter_table("demos", schema=None, naming_convention=NAMING) as batch_op:
        batch_op.drop_constraint("uq_demos_owner_sha256", type_="unique")
        batch_op.create_unique_constraint(_old_unique_name(), ["sha256"])
        batch_op.drop_column("pipeline_queued_at")
    with op.batch_alter_table("demo_stages", schema=None) as batch_op:
        batch_op.drop_column("beat_at")
    with op.batch_alter_table("uploads", schema=None) as batch_op:
        batch_op.drop_column("lease_until")
        batch_op.drop_column("lease_id")
