"""The farm: the cell that wrote each row, the attempts' keys, and the cells' heartbeats.

Every table a cell writes gets ``cell`` (indexed). Rows written before this revision get the
cell that migrates, which is the one that wrote them: :func:`app.service.store.db.migrate`
passes the store's cell (``PICKPOINT_CELL_ID``); the ``alembic`` command takes the settings'.
A data set's name is unique per cell (it names the cell's own folder). ``attempts.key`` is the
controller's attempt id, unique: a write retried after a lost answer finds its row.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17 22:45:00

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import context, op

from app.service.settings import Settings

revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("sessions", "calibrations", "jobs", "attempts", "datasets", "trained_models")
# SQLite's unnamed unique constraint of 0001, named so that a batch can drop it
SQLITE_NAMES = {"uq": "uq_%(table_name)s_%(column_0_name)s"}


def _cell() -> str:
    cell = context.config.attributes.get("cell")
    return cell if cell is not None else Settings().cell_id


def upgrade() -> None:
    cell = _cell()
    sqlite = op.get_bind().dialect.name == "sqlite"
    op.create_table(
        "cells",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("url", sa.Text(), nullable=True),
        sa.Column("version", sa.String(length=40), nullable=False),
        sa.Column("rig", sa.String(length=10), nullable=False),
        sa.Column("state", sa.String(length=40), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    for table in TABLES:
        op.add_column(table, sa.Column("cell", sa.String(length=64), nullable=True))
        op.execute(sa.table(table, sa.column("cell")).update().values(cell=cell))
        with op.batch_alter_table(table, naming_convention=SQLITE_NAMES) as batch:
            batch.alter_column("cell", existing_type=sa.String(length=64), nullable=False)
            batch.create_index(f"ix_{table}_cell", ["cell"], unique=False)
            if table == "datasets":
                batch.drop_constraint(
                    "uq_datasets_name" if sqlite else "datasets_name_key", type_="unique"
                )
                batch.create_unique_constraint("uq_datasets_cell_name", ["cell", "name"])
            if table == "attempts":
                batch.add_column(sa.Column("key", sa.String(length=32), nullable=True))
                batch.create_index("ix_attempts_key", ["key"], unique=True)


def downgrade() -> None:
    sqlite = op.get_bind().dialect.name == "sqlite"
    for table in reversed(TABLES):
        with op.batch_alter_table(table) as batch:
            if table == "attempts":
                batch.drop_index("ix_attempts_key")
                batch.drop_column("key")
            if table == "datasets":
                batch.drop_constraint("uq_datasets_cell_name", type_="unique")
                batch.create_unique_constraint(
                    "uq_datasets_name" if sqlite else "datasets_name_key", ["name"]
                )
            batch.drop_index(f"ix_{table}_cell")
            batch.drop_column("cell")
    op.drop_table("cells")
