"""Typed access to the store's job tables: evaluations (``EvaluationRecord``) and fits (``FitRecord``) share one row
layout (``records.JobRow``) and the store's claim/update semantics, each in its table."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Generic, Protocol, TypeVar

from .records import JobRow
from .store import Store


def stamp(moment: datetime) -> str:
    """ISO 8601 with microseconds always written, so that the store's text comparisons order moments."""
    return moment.astimezone(UTC).isoformat(timespec="microseconds")


class JobRecord(Protocol):
    def row(self) -> JobRow: ...


R = TypeVar("R", bound=JobRecord)


class JobRows(Generic[R]):
    def __init__(self, store: Store, table: str, record: type[R]) -> None:
        self.store, self.table, self.record = store, table, record

    def _typed(self, row: JobRow | None) -> R | None:
        return None if row is None else self.record.from_job(row)  # type: ignore[attr-defined, no-any-return]

    def get(self, job_id: str) -> R | None:
        return self._typed(self.store.get_job(self.table, job_id))

    def list(self, subject: str | None = None, limit: int = 100) -> list[R]:
        return [self.record.from_job(r)  # type: ignore[attr-defined]
                for r in self.store.list_jobs(self.table, subject, limit)]

    def claim(self, rec: R, stale_before: str) -> R:
        stored = self._typed(self.store.claim_job(self.table, rec.row(), stale_before))
        assert stored is not None
        return stored

    def update(self, rec: R) -> bool:
        return self.store.update_job(self.table, rec.row())

    def delete(self, job_id: str) -> bool:
        return self.store.delete_job(self.table, job_id)
