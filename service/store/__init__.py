"""The service's store: SQLite embedded by default, PostgreSQL when ``DRP_STORE_URL`` names one.

``open_store(settings)`` picks the backend; the resource modules see only the ``Store`` protocol (``base``).
"""

from __future__ import annotations

from ..config import Settings
from .base import Store, StoreError, VersionConflictError
from .sqlite import SqliteStore


def open_store(settings: Settings) -> Store:
    """The store the settings name: ``DRP_STORE_URL`` (postgresql://...), else the SQLite file in DRP_DATA_DIR."""
    if settings.store_url:
        from .postgres import PostgresStore  # psycopg is loaded only where PostgreSQL is used

        return PostgresStore(settings.store_url, settings.store_pool_size, settings.store_synchronous_commit,
                             settings.store_acquire_timeout_s)
    return SqliteStore(settings.db_path)


__all__ = ["SqliteStore", "Store", "StoreError", "VersionConflictError", "open_store"]
