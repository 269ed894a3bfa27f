"""The service's store: SQLAlchemy models, Alembic migrations and a small repository API
(:class:`Store`) that the service and the harvest controller call."""

from app.service.store.farm import Heartbeat
from app.service.store.repository import JOB_STATUSES, AttemptFilter, NotFound, Store

__all__ = ["JOB_STATUSES", "AttemptFilter", "Heartbeat", "NotFound", "Store"]
