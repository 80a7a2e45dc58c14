"""Uploaded worlds: ``POST /v1/worlds`` checks a world file and its rasters exactly as ``python -m models.fit``
does (``sim.world.checks.checked_world``) and keeps them in the store, one immutable version per content.

The upload is written to a private temporary folder, checked there, and stored as an archive (``archives.pack``)
whose sha256 is the world's version: the same files uploaded twice are one version, a changed file a new one.
A world may only extend a shipped world by name (a path would read the server's disk), and may not borrow
another world's models (``models_from``): a fit trains its own.
"""

from __future__ import annotations

import base64
import binascii
import logging
import re
import tempfile
import threading
import warnings
from datetime import UTC, datetime
from pathlib import Path

from sim.domains import BUNDLE_WORLD
from sim.domains.world_file import (
    NAME_PATTERN,
    WorldFileError,
    WorldFileWarning,
    asset_names,
    key_line,
    parse_toml,
    shipped_worlds_dir,
)
from sim.world.checks import checked_world, describe_world

from .archives import pack, unpack, version_of
from .config import Settings
from .errors import HttpError, invalid, not_found
from .job_rows import stamp
from .records import ArchiveRecord
from .schemas.world_upload import World, WorldProblem, WorldUpload
from .served_models import ServedModels
from .store import Store

log = logging.getLogger("service")
KIND = "world"
MAX_CHECKS = 2


def world_invalid(problems: list[tuple[str, int | None, str]]) -> HttpError:
    """422 naming every problem by key and line of the user's file (field ``world``, the TOML text)."""
    text = "; ".join(f"world.toml:{line}: {key}: {msg}" if line else f"world.toml: {key}: {msg}"
                     for key, line, msg in problems)
    exc = HttpError(422, "world_invalid", f"the world file has {len(problems)} problem(s): {text}", "world")
    exc.problems = [WorldProblem(key=k, line=ln, message=m).model_dump() for k, ln, m in problems]
    return exc


class WorldUploads:
    def __init__(self, settings: Settings, store: Store, served: ServedModels) -> None:
        self.settings, self.store, self.served = settings, store, served
        # a check builds the world's layers (about 7 bytes a cell, plus the rasters): a few at once per worker
        self._checking = threading.BoundedSemaphore(MAX_CHECKS)

    def upload(self, body: WorldUpload) -> tuple[World, bool]:
        """The stored world of this upload, and whether it is a new version. Runs the checks (about a second for a
        large map): call it off the event loop. At most MAX_CHECKS run at once per worker; past them, 429."""
        if not self._checking.acquire(blocking=False):
            raise HttpError(429, "too_many_uploads", f"this worker is checking {MAX_CHECKS} worlds; ask again in a "
                            "moment", None, {"Retry-After": "2"})
        try:
            return self._upload(body)
        finally:
            self._checking.release()

    def _upload(self, body: WorldUpload) -> tuple[World, bool]:
        files: dict[str, bytes] = {}
        for name, text in body.files.items():
            try:
                files[name] = base64.b64decode(text, validate=True)
            except (binascii.Error, ValueError):
                raise invalid("bad_base64", f"files[{name!r}] is not base64", f"files.{name}") from None
        try:
            data = parse_toml(body.world)
        except WorldFileError as exc:
            raise world_invalid(exc.problems) from None
        with tempfile.TemporaryDirectory(prefix="drp-world-") as tmp:
            folder = Path(tmp)
            (folder / BUNDLE_WORLD).write_text(body.world, encoding="utf-8")
            for name, raw in files.items():
                (folder / name).write_bytes(raw)
            refused = self._refused_keys(data, folder / BUNDLE_WORLD) + self._too_large(data, folder / BUNDLE_WORLD)
            if refused:
                raise world_invalid(refused)
            named = set(asset_names(data))
            for name in files:
                if name not in named:
                    raise invalid("file_not_named", f"files[{name!r}] is not named by the world file (it names "
                                  f"{sorted(named) or 'none'})", f"files.{name}")
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always", WorldFileWarning)
                try:
                    cfg, world = checked_world(folder / BUNDLE_WORLD, use_cache=False)
                except WorldFileError as exc:
                    raise world_invalid([(k, ln, m.replace(f"{folder}/", "")) for k, ln, m in exc.problems]) from None
                except Exception as exc:  # never a 500: what the checks did not foresee, said as the world's fault
                    log.exception("uploaded world could not be built")
                    raise world_invalid([("(world)", None, f"could not be built: {type(exc).__name__}: "
                                                           f"{str(exc).replace(str(folder), '')[:300]}")]) from None
            self._name_free(cfg.name)
            archive = pack(folder, [BUNDLE_WORLD, *files])
        notes = [_warning(str(w.message)) for w in said if issubclass(w.category, WorldFileWarning)]
        info = {"description": cfg.description, "extent": [cfg.width, cfg.height], "cell_size_m": cfg.cell_size_m,
                "summary": describe_world(cfg, world).splitlines(), "warnings": notes,
                "files": [BUNDLE_WORLD, *sorted(files)]}
        rec = ArchiveRecord(KIND, cfg.name, version_of(archive), archive, info,
                            stamp(datetime.now(UTC)))
        new = self.store.put_archive(rec)
        stored = self.store.get_archive(KIND, rec.name, rec.version)
        assert stored is not None
        return describe(stored), new

    def _too_large(self, data: dict, path: Path) -> list[tuple[str, int | None, str]]:
        """An extent past DRP_MAX_WORLD_CELLS: its layers would not fit beside the served models."""
        extent = data.get("extent")
        if not isinstance(extent, dict):
            return []
        try:
            per = 1.0 / float(data.get("cell_size_m", 21.0)) if data.get("units") == "m" else 1.0
            cells = float(extent.get("width", 0)) * per * float(extent.get("height", 0)) * per
        except (TypeError, ValueError):
            return []  # the model names a bad value
        limit = self.settings.max_world_cells
        if cells > limit:
            return [("extent", key_line(path, "extent"), f"{cells:,.0f} cells; an uploaded world has at most "
                     f"{limit:,} (DRP_MAX_WORLD_CELLS): a larger cell_size_m makes fewer")]
        return []

    @staticmethod
    def _refused_keys(data: dict, path: Path) -> list[tuple[str, int | None, str]]:
        out: list[tuple[str, int | None, str]] = []
        ref = data.get("extends")
        if ref is not None and not (isinstance(ref, str) and re.fullmatch(NAME_PATTERN, ref)
                                    and (shipped_worlds_dir() / f"{ref}.toml").is_file()):
            out.append(("extends", key_line(path, "extends"), "an uploaded world may extend a shipped world by its "
                        "name only (" + ", ".join(sorted(p.stem for p in shipped_worlds_dir().glob("*.toml"))) + ")"))
        if "models_from" in data:
            out.append(("models_from", key_line(path, "models_from"), "an uploaded world is fitted with its own "
                        "models; leave models_from out"))
        return out

    def _name_free(self, name: str) -> None:
        """A shipped world (built in, in worlds/, or a bundle under DRP_BUNDLES_DIR) keeps its name, whether this
        replica serves it or not: a fit published under it would replace its models on every replica."""
        dom = self.served.domains.get(name)
        uploads = self.settings.data_dir.resolve() / "bundles"
        served_shipped = dom is not None and not Path(dom.config.bundle_dir or "/").resolve().is_relative_to(uploads)
        bundles = self.settings.bundles_dir
        if (served_shipped or name in self.settings.domains or (shipped_worlds_dir() / f"{name}.toml").is_file()
                or (bundles is not None and (bundles / name).is_dir())):
            raise HttpError(409, "name_taken", f"{name!r} is a world this project ships; give the upload another "
                            "name", "world")

    def get(self, name: str, version: str | None = None) -> World:
        rec = self.store.get_archive(KIND, name, version)
        if rec is None:
            raise not_found("world", name if version is None else f"{name}@{version}")
        return describe(rec)

    def list(self) -> list[World]:
        out = []
        for name in sorted(self.store.latest_archives(KIND)):
            rec = self.store.get_archive(KIND, name)
            if rec is not None:
                out.append(describe(rec))
        return out

    def materialize(self, name: str, version: str, folder: Path) -> Path:
        """The stored world's files written into ``folder``; its world file's path."""
        rec = self.store.get_archive(KIND, name, version)
        if rec is None:
            raise not_found("world", f"{name}@{version}")
        unpack(rec.archive, folder, self.settings.max_body_bytes * 2)
        return folder / BUNDLE_WORLD


def _warning(text: str) -> dict:
    # "<path>:<line>: <key>: <message>" as load_world_file words it
    match = re.match(r"^.*?:(\d+): ([^:]+): (.*)$", text, re.S)
    if match:
        return WorldProblem(key=match.group(2), line=int(match.group(1)), message=match.group(3)).model_dump()
    return WorldProblem(key="(file)", line=None, message=text).model_dump()


def describe(rec: ArchiveRecord) -> World:
    i = rec.info
    return World(name=rec.name, version=rec.version, created_at=rec.created_at, description=i["description"],
                 extent=tuple(i["extent"]), cell_size_m=i["cell_size_m"], summary=i["summary"],
                 warnings=[WorldProblem(**w) for w in i["warnings"]], files=i["files"])
