"""Folders kept in the store as tar archives: an uploaded world with its rasters, a fitted bundle.

``pack`` is deterministic (sorted names, no times, owners or modes), so a folder's archive, and its version (the
archive's sha256), depend only on its files' names and bytes: the same upload twice is one version, and every
replica that unpacks a version has the same files. ``unpack`` trusts nothing: only plain files under the target,
no links, no absolute names or ``..``, bounded in count and in unpacked size (a tar is no compression bomb, but its
header may claim any size).
"""

from __future__ import annotations

import hashlib
import io
import os
import tarfile
from collections.abc import Iterable
from pathlib import Path

MAX_FILES = 4096


class ArchiveError(ValueError):
    pass


def pack(folder: Path, names: Iterable[str]) -> bytes:
    """The named files of ``folder`` (relative paths) as one tar, the same bytes for the same files."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for name in sorted(set(names)):
            data = (folder / name).read_bytes()
            info = tarfile.TarInfo(name)
            info.size, info.mtime, info.mode, info.uid, info.gid = len(data), 0, 0o644, 0, 0
            info.uname = info.gname = ""
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def version_of(archive: bytes) -> str:
    return hashlib.sha256(archive).hexdigest()


def files_under(folder: Path, leave_out: tuple[str, ...] = ()) -> list[str]:
    """Every plain file below ``folder`` as a relative path, less those under the top-level folders named."""
    out = []
    for path in folder.rglob("*"):
        rel = path.relative_to(folder)
        if path.is_file() and not path.is_symlink() and rel.parts[0] not in leave_out:
            out.append(rel.as_posix())
    return sorted(out)


def unpack(archive: bytes, target: Path, max_bytes: int) -> list[str]:
    """Write an archive's files under ``target`` (created); the names written. Refuses anything but plain files
    with relative names inside ``target``, more than MAX_FILES, or more than ``max_bytes`` in all."""
    target.mkdir(parents=True, exist_ok=True)
    root = target.resolve()
    written: list[str] = []
    total = 0
    try:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:") as tar:
            for info in tar:
                if not info.isfile():
                    raise ArchiveError(f"{info.name!r} is not a plain file")
                rel = Path(info.name)
                if rel.is_absolute() or ".." in rel.parts or not rel.parts:
                    raise ArchiveError(f"{info.name!r} is not a name inside the folder")
                total += info.size
                if total > max_bytes or len(written) >= MAX_FILES:
                    raise ArchiveError(f"more than {max_bytes} bytes or {MAX_FILES} files")
                dest = (root / rel).resolve()
                if root not in dest.parents:
                    raise ArchiveError(f"{info.name!r} is not a name inside the folder")
                source = tar.extractfile(info)
                assert source is not None
                dest.parent.mkdir(parents=True, exist_ok=True)
                tmp = dest.with_name(dest.name + ".part")
                tmp.write_bytes(source.read(info.size))
                os.replace(tmp, dest)
                written.append(rel.as_posix())
    except tarfile.TarError as exc:
        raise ArchiveError(f"not a readable tar archive: {exc}") from None
    return written
