"""Fitted bundles published through the store, served by every replica.

A finished fit (``service.fit_jobs``) stores its bundle as an archive (kind ``bundle``, its version the sha256).
The newest version of each name is the one to serve: every worker compares it with what it serves, at its start
and then every ``bundle_sync_s``, unpacks a new one into ``<data_dir>/bundles/<name>/<version>/`` (complete before
it is used: unpacked beside, then renamed) and serves it (``ServedModels.serve_bundle``) with its default costmap.
A version that does not load is logged and left; the previous one stays served.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import uuid
from pathlib import Path

from .archives import ArchiveError, unpack
from .config import Settings
from .costmaps import Costmaps
from .errors import HttpError
from .served_models import ServedModels
from .store import Store

log = logging.getLogger("service")
KIND = "bundle"
MAX_BUNDLE_BYTES = 4 << 30  # unpacked; a bundle of the largest map is a few hundred MB


class BundleSync:
    def __init__(self, settings: Settings, store: Store, served: ServedModels, costmaps: Costmaps) -> None:
        self.settings, self.store, self.served, self.costmaps = settings, store, served, costmaps
        self.root = settings.data_dir / "bundles"
        self.serving: dict[str, str] = {}  # name -> the published version served here
        self.refused: set[tuple[str, str]] = set()  # versions that did not load: not tried again
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sync(self) -> list[str]:
        """Serve the newest published version of every bundle; the names whose version changed here."""
        changed = []
        with self._lock:
            for name, (version, _info, _at) in sorted(self.store.latest_archives(KIND).items()):
                if self.serving.get(name) == version or (name, version) in self.refused:
                    continue
                try:
                    folder = self._unpacked(name, version)
                    dom = self.served.serve_bundle(folder)
                    self.costmaps.install_default(dom)
                except (ArchiveError, HttpError) as exc:  # this version will never serve: not tried again
                    self.refused.add((name, version))
                    log.error("published bundle %s %s not served: %s", name, version[:12], exc)
                    continue
                except OSError as exc:  # a full disk, a folder another worker was writing: next time
                    log.error("published bundle %s %s not served yet: %s", name, version[:12], exc)
                    continue
                self.serving[name] = version
                changed.append(name)
                log.info("serving the published bundle %s %s", name, version[:12])
        return changed

    def _unpacked(self, name: str, version: str) -> Path:
        folder = self.root / name / version
        if folder.is_dir():
            return folder
        rec = self.store.get_archive(KIND, name, version)
        if rec is None:
            raise ArchiveError(f"bundle {name} {version} is no longer stored")
        part = folder.with_name(f"{version}.{uuid.uuid4().hex}.part")  # workers of one process unpack apart too
        shutil.rmtree(part, ignore_errors=True)
        unpack(rec.archive, part, MAX_BUNDLE_BYTES)
        try:
            os.replace(part, folder)  # complete, then visible (another worker may have won: its copy is the same)
        except OSError:
            shutil.rmtree(part, ignore_errors=True)
            if not folder.is_dir():
                raise
        return folder

    def start(self) -> None:
        if self.settings.bundle_sync_s <= 0 or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._loop, name="bundle-sync", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.settings.bundle_sync_s):
            try:
                self.sync()
            except Exception:  # a store outage: try again next time
                log.exception("bundle sync failed")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
