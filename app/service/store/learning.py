"""The store's records of learning: collected data sets and trained models, per cell (a data
set's name is unique within its cell: it names the cell's own folder)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.service.store.models import DatasetRecord, TrainedModel


class LearningRecords:
    """Part of :class:`app.service.store.repository.Store` (which sets these attributes)."""

    cell: str
    _session: sessionmaker[Session]

    def upsert_dataset(
        self, *, name: str, path: str, n_samples: int, scenario: str | None, meta: dict
    ) -> int:
        with self._session.begin() as s:
            q = select(DatasetRecord).where(
                DatasetRecord.cell == self.cell, DatasetRecord.name == name
            )
            row = s.scalars(q).first()
            if row is None:
                row = DatasetRecord(cell=self.cell, name=name)
                s.add(row)
            row.path, row.n_samples, row.scenario, row.meta = path, n_samples, scenario, meta
            s.flush()
            return row.id

    def record_model(
        self,
        *,
        method: str,
        path: str,
        n_samples: int,
        dataset_id: int | None = None,
        meta: dict | None = None,
    ) -> TrainedModel:
        row = TrainedModel(
            cell=self.cell,
            method=method,
            path=path,
            n_samples=n_samples,
            dataset_id=dataset_id,
            meta=meta or {},
        )
        with self._session.begin() as s:
            s.add(row)
        return row

    def list_models(self, *, limit: int = 200) -> list[TrainedModel]:
        with self._session() as s:
            q = select(TrainedModel).order_by(TrainedModel.id.desc()).limit(limit)
            return list(s.scalars(q))
