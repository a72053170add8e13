"""review queue and finger labels

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14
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
        "finger_labels",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("demo_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("tips", sa.JSON(), nullable=False),
        sa.Column("gripper", sa.Integer(), nullable=True),
        sa.Column("labelled_by_id", sa.Integer(), nullable=True),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["demo_id"], ["demos.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["labelled_by_id"], ["users.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("demo_id", "frame", name="uq_finger_label_frame"),
    )
    with op.batch_alter_table("finger_labels", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_finger_labels_demo_id"), ["demo_id"], unique=False)

    op.create_table(
        "finger_models",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column(
            "status",
            sa.Enum(
                "trained",
                "accepted",
                "rejected",
                name="model_status",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("key", sa.String(length=500), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("n_labels", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("accepted_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("accepted_by_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(["accepted_by_id"], ["users.id"], ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("version"),
    )
    with op.batch_alter_table("demos", schema=None) as batch_op:
        batch_op.add_column(sa.Column("flag_count", sa.Integer(), nullable=False, server_default="0"))
        batch_op.add_column(sa.Column("claimed_by_id", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("claimed_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.create_index("ix_demos_owner_created", ["owner_id", "created_at"], unique=False)
        batch_op.create_index("ix_demos_queue", ["status", "flag_count", "created_at"], unique=False)
        batch_op.create_index("ix_demos_task_created", ["task", "created_at"], unique=False)
        batch_op.create_foreign_key("fk_demos_claimed_by_id", "users", ["claimed_by_id"], ["id"], ondelete="SET NULL")

    with op.batch_alter_table("reviews", schema=None) as batch_op:
        batch_op.add_column(sa.Column("flags", sa.JSON(), nullable=False, server_default="[]"))
        batch_op.add_column(sa.Column("seconds", sa.Float(), nullable=True))
        batch_op.create_index(batch_op.f("ix_reviews_created_at"), ["created_at"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("reviews", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_reviews_created_at"))
        batch_op.drop_column("seconds")
        batch_op.drop_column("flags")

    with op.batch_alter_table("demos", schema=None) as batch_op:
        batch_op.drop_constraint("fk_demos_claimed_by_id", type_="foreignkey")
        batch_op.drop_index("ix_demos_task_created")
        batch_op.drop_index("ix_demos_queue")
        batch_op.drop_index("ix_demos_owner_created")
        batch_op.drop_column("claimed_at")
        batch_op.drop_column("claimed_by_id")
        batch_op.drop_column("flag_count")

    op.drop_table("finger_models")
    with op.batch_alter_table("finger_labels", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_finger_labels_demo_id"))

    op.drop_table("finger_labels")
