"""Fits of uploaded worlds as jobs of the service: ``POST /v1/fits``, ``GET`` and ``DELETE /v1/fits/{id}``.

A fit is ``python -m models.fit`` on a stored world (``world_uploads``), run by one worker in a process group of its
own under ``<data_dir>/fits/<id>/``: the world's files, the bundle being fitted, and the log. The store row is the
job (``JobRows`` on table ``fits``), as for evaluations: its id is a digest of the world's version and the fit's
settings, so the same request finds the same fit; the worker that claims it updates it every ``fit_update_s`` with
the stage, the running step's progress in its own unit, an ETA and the log's tail, all read from the log that the
fit's own progress bars write; any replica answers a GET from the row.

Kept going by construction rather than by care:
- the fit dies with its worker (``PR_SET_PDEATHSIG``), and a worker that finds a recorded process group of an
  earlier run of the same fit kills it before it starts another, so two runs never write one bundle;
- a row whose worker stopped updating it (killed, its machine gone) is taken over after ``fit_stale_s`` by the
  sweep of any worker, which runs ``models.fit`` again on the same folder where it has it: ``models.fit`` skips
  the finished stages and resumes the interrupted one (its RRT* shards, its SAC checkpoints);
- a finished bundle is published as one archive in the store (``bundle_sync``) and served by the worker that fitted
  it before the row says done: a row that says done names a bundle that worker serves, and every other replica
  serves within ``bundle_sync_s``.
DELETE removes the row; the worker sees it at its next update and kills the process group.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from models.fit import SHARES, STAGES

from .archives import files_under, pack, version_of
from .bundle_sync import KIND as BUNDLE
from .bundle_sync import BundleSync
from .config import Settings
from .errors import HttpError, not_found
from .job_rows import JobRows, stamp
from .records import ArchiveRecord, FitRecord
from .schemas.world_upload import Fit, FitProgress, FitRequest
from .store import Store
from .validation import check_hex_id
from .world_uploads import WorldUploads

log = logging.getLogger("service")
ROOT = Path(__file__).resolve().parents[1]
LOG_TAIL_LINES = 20
LEAVE_OUT = ("data", "logs")  # a bundle's RRT* dataset and training logs are not served: not published
# what a bundle must hold to be served (service.served_models): the planner, both views' low levels, the costmap
SERVED = ("diffusion.safetensors", "sac_global.safetensors", "sac_local.safetensors", "costmap.safetensors")
# the fit's progress bars (tqdm) as they end up in its log: "RRT* valley:  45%|####5 | 27/60 [00:03<00:04, 7.2path/s]"
BAR = re.compile(r"(?P<step>[^|\r\n]*?):\s*\d+%\|[^|]*\|\s*(?P<done>\d+)/(?P<total>\d+)\s*"
                 r"\[(?P<elapsed>[\d:]+)<(?P<left>[\d:?]+),\s*(?P<rate>[^\]]*)\]")
STAGE_LINE = re.compile(r"^stage (\w+)(?: \.\.\.|: (done|up to date))")


def fit_id(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:32]


def _seconds(clock: str) -> float | None:
    if "?" in clock:
        return None
    parts = [float(p) for p in clock.split(":")]
    return sum(v * 60 ** k for k, v in enumerate(reversed(parts)))


# the stages sized by the budget run to a deadline of their share (models.fit): the plan's key that fixes each instead
DEADLINED = {"dataset": "paths", "diffusion": "diffusion_minutes", "sac": "sac_steps"}


def read_progress(log_text: str, spec: dict[str, Any], record: dict[str, Any] | None = None,
                  now: datetime | None = None) -> dict[str, Any]:
    """Where a fit stands: the stages done and the running one from the bundle's ``fit.json`` (``record``; from the
    log's stage lines without it), the running stage's last progress bar from the log, an ETA, and the log's last
    lines. The ETA is the running stage's time left (its bar's; for a stage sized by the budget, at most what is
    left of its share, which is its deadline) plus the budget's shares of the stages not started."""
    lines = [seg.strip() for line in log_text.splitlines() for seg in line.split("\r") if seg.strip()]
    done: list[str] = []
    current: str | None = None
    bar: dict[str, Any] | None = None
    for line in lines:
        stage = STAGE_LINE.match(line)
        if stage:
            name, finished = stage.group(1), stage.group(2)
            if finished:
                done = [*dict.fromkeys([*done, name])]
                current, bar = (None, None) if current == name else (current, bar)
            else:
                current, bar = name, None
            continue
        match = BAR.search(line)
        if match:  # the running stage's: a stage line (its start, its end) clears it
            bar = match.groupdict()
    wanted = list(spec["stages"])
    started_at = None
    if record is not None:  # the fit's own record: what a log tail of 16 kB may have scrolled past
        stages = record.get("stages", {})
        done = [s for s in wanted if "finished" in stages.get(s, {}) and s != current]
        running = [s for s in wanted if s in stages and "finished" not in stages[s]]
        if running and current in (None, running[0]):
            current = running[0]
            started_at = stages[current].get("started")
    budget_s = spec["budget_minutes"] * 60
    later = [s for s in wanted if s not in done and s != current]
    eta = None
    if current is not None or later:
        left = _seconds(bar["left"]) if bar else None
        if current in DEADLINED and not spec["plan"].get(DEADLINED[current]) and started_at:
            elapsed = ((now or datetime.now(UTC)) - datetime.fromisoformat(started_at.replace("Z", "+00:00")))
            share_left = max(0.0, SHARES[current] * budget_s - elapsed.total_seconds())
            left = share_left if left is None else min(left, share_left)
        eta = (left or 0.0) + sum(SHARES.get(s, 0.0) for s in later) * budget_s
    unit = None
    if bar:  # "7.20path/s" or "4.34s/episode", then tqdm's postfix after a comma
        rate = bar["rate"].split(",")[0].strip()
        unit = rate[:-2].lstrip("0123456789.?") if rate.endswith("/s") else rate.split("/")[-1]
    return {"stage": current, "stages_done": [s for s in wanted if s in done],
            "done": int(bar["done"]) if bar else None, "total": int(bar["total"]) if bar else None,
            "unit": unit or None, "step": bar["step"].strip() if bar else None,
            "eta_s": round(eta, 1) if eta is not None else None,
            "log_tail": [ln[:300] for ln in lines[-LOG_TAIL_LINES:]]}


def _die_with_parent() -> None:
    """In the fit's process, before it runs: killed with its worker (Linux), so no fit outlives the service that
    supervises it. Elsewhere a no-op; the next worker's takeover still kills the recorded group."""
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class FitJobs:
    def __init__(self, settings: Settings, store: Store, uploads: WorldUploads, bundles: BundleSync) -> None:
        self.settings, self.store, self.uploads, self.bundles = settings, store, uploads, bundles
        self.rows = JobRows(store, "fits", FitRecord)
        self.owner = uuid.uuid4().hex
        self.root = settings.data_dir / "fits"
        self._running: dict[str, threading.Thread] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sweeper: threading.Thread | None = None

    # ------------------------------------------------------------------ starting
    def spec(self, req: FitRequest) -> dict[str, Any]:
        world = self.uploads.get(req.world, req.version)  # 404 for an unknown world or version
        stages = [s for s in STAGES if req.stages is None or s in req.stages]
        return {"world": world.name, "world_version": world.version, "budget_minutes": req.budget_minutes,
                "stages": stages, "plan": req.plan.model_dump(), "workers": self.settings.fit_workers}

    def start(self, req: FitRequest) -> FitRecord:
        """The fit of this request: the stored one while it runs or once done, else claimed and started here.
        Store calls and a world's unpacking: call it off the event loop."""
        spec = self.spec(req)
        fid = fit_id(spec)
        now = datetime.now(UTC)
        stored = self.rows.get(fid)
        if stored is not None and (stored.status == "done" or (stored.status == "running"
                                                                and not self._stale(stored, now))):
            return stored
        self._room()
        rec = FitRecord(fit_id=fid, world=spec["world"], status="running", owner=self.owner, spec=spec,
                        created_at=stamp(now), updated_at=stamp(now))
        return self._claim(rec, now)

    def _claim(self, rec: FitRecord, now: datetime) -> FitRecord:
        stored = self.rows.claim(rec, stamp(now - timedelta(seconds=self.settings.fit_stale_s)))
        if stored.owner == self.owner and stored.status == "running":
            with self._lock:
                if stored.fit_id not in self._running:
                    thread = threading.Thread(target=self._run, args=(stored,), name=f"fit-{stored.fit_id[:8]}",
                                              daemon=True)
                    self._running[stored.fit_id] = thread
                    thread.start()
        return stored

    def _room(self) -> None:
        with self._lock:
            held = len(self._running)
        if held >= self.settings.max_running_fits:
            raise HttpError(429, "too_many_fits", f"this worker is running {held} fit(s) (DRP_MAX_RUNNING_FITS); a "
                            "fit takes every core it is given: ask again when one is done", None,
                            {"Retry-After": "60"})

    def _stale(self, rec: FitRecord, now: datetime) -> bool:
        if rec.owner == self.owner:
            with self._lock:
                return rec.fit_id not in self._running
        return rec.updated_at < stamp(now - timedelta(seconds=self.settings.fit_stale_s))

    # ------------------------------------------------------------------ running
    def _command(self, rec: FitRecord, world_file: Path, bundle: Path) -> list[str]:
        s = rec.spec
        cmd = [sys.executable, "-m", "models.fit", str(world_file), "--out", str(bundle),
               "--budget-minutes", f"{s['budget_minutes']:g}", "--stages", ",".join(s["stages"]),
               "--workers", str(s["workers"])]
        for key, value in s["plan"].items():
            cmd += [f"--{key.replace('_', '-')}", str(value)]
        return cmd

    def _run(self, rec: FitRecord) -> None:
        fid = rec.fit_id
        home = self.root / fid
        try:
            home.mkdir(parents=True, exist_ok=True)
            world_file = home / "world" / "world.toml"
            if not world_file.is_file():
                self.uploads.materialize(rec.world, rec.spec["world_version"], home / "world")
            self._kill_earlier_run(home)
            with (home / "fit.log").open("ab") as out:
                proc = subprocess.Popen(self._command(rec, world_file, home / "bundle"), stdout=out,
                                        stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True,
                                        preexec_fn=_die_with_parent,
                                        env={**os.environ, "PYTHONUNBUFFERED": "1"})
            (home / "fit.pgid").write_text(str(proc.pid))
            rec = self._supervise(rec, proc, home)
            if home.is_dir():
                (home / "fit.pgid").unlink(missing_ok=True)
            if rec.status == "running":
                if proc.returncode == 0:
                    rec = self._publish(rec, home / "bundle")
                    self.bundles.sync()  # served here before the row says done; elsewhere within bundle_sync_s
                else:
                    rec = replace(rec, status="failed", error=f"models.fit exited with {proc.returncode}: "
                                  + " | ".join(rec.progress.get("log_tail", [])[-3:])[:900])
                self.rows.update(replace(rec, updated_at=stamp(datetime.now(UTC))))
        except Exception as exc:  # any failure of a job is reported in its row, not lost
            log.exception("fit %s failed", fid)
            self.rows.update(replace(rec, status="failed", error=f"{type(exc).__name__}: {exc}"[:900],
                                     updated_at=stamp(datetime.now(UTC))))
        finally:
            with self._lock:
                self._running.pop(fid, None)

    def _supervise(self, rec: FitRecord, proc: subprocess.Popen[bytes], home: Path) -> FitRecord:
        """Until the fit's process ends: its progress into the row every ``fit_update_s``; a row deleted, or no
        longer this worker's, or this worker stopping, ends the process group."""
        while True:
            ended = proc.poll() is not None
            progress = read_progress(_tail(home / "fit.log"), rec.spec, _record(home / "bundle" / "fit.json"))
            rec = replace(rec, progress=progress, updated_at=stamp(datetime.now(UTC)))
            if ended:
                return rec
            if self._stop.is_set() or not self.rows.update(rec):
                _kill_group(proc.pid)
                proc.wait()
                if not self._stop.is_set() and self.rows.get(rec.fit_id) is None:
                    shutil.rmtree(home, ignore_errors=True)  # cancelled: its folder goes with its row
                return replace(rec, status="cancelled")
            if self._stop.wait(self.settings.fit_update_s):
                continue

    def _publish(self, rec: FitRecord, bundle: Path) -> FitRecord:
        """The finished bundle into the store, when it holds what serving needs; a fit of some stages only is done
        without publishing (its row says what is missing), so a published version is always one that serves."""
        missing = [f"{rec.world}_{part}" for part in SERVED if not (bundle / f"{rec.world}_{part}").is_file()]
        if missing:
            return replace(rec, status="done", error=f"not published: the bundle has no {', '.join(missing)} yet "
                           "(run the stages that make them; the bundle's files are kept for that fit)")
        archive = pack(bundle, files_under(bundle, LEAVE_OUT))
        version = version_of(archive)
        self.store.put_archive(ArchiveRecord(BUNDLE, rec.world, version, archive,
                                             {"fit_id": rec.fit_id, "world_version": rec.spec["world_version"]},
                                             stamp(datetime.now(UTC))))
        return replace(rec, status="done", bundle_version=version)

    @staticmethod
    def _kill_earlier_run(home: Path) -> None:
        """An earlier run of this fit on this machine whose worker died (kill -9 of the service) may still be
        running in its process group: end it before another writes the same bundle."""
        try:
            pgid = int((home / "fit.pgid").read_text())
        except (OSError, ValueError):
            return
        # the group's leader may be gone while what it started (the SAC trainers) runs on; and the id may since
        # name another process's group: only a group holding a process of this fit's folder is ended
        if any(str(home).encode() in cmdline for cmdline in _group(pgid)):
            _kill_group(pgid)

    # ------------------------------------------------------------------ the sweep: taking over stale fits
    def sweep(self) -> list[str]:
        """Claim every running fit whose worker stopped updating it; the ids taken over here."""
        now = datetime.now(UTC)
        taken = []
        for rec in self.rows.list(None, 1000):
            if rec.status != "running" or not self._stale(rec, now):
                continue
            with self._lock:
                if len(self._running) >= self.settings.max_running_fits:
                    break
            claimed = self._claim(replace(rec, owner=self.owner, updated_at=stamp(now)), now)
            if claimed.owner == self.owner:
                log.info("fit %s of %s taken over (its worker stopped)", rec.fit_id, rec.world)
                taken.append(rec.fit_id)
        return taken

    def start_sweeping(self) -> None:
        if self._sweeper is None and self.settings.fit_sweep_s > 0:
            self._sweeper = threading.Thread(target=self._sweep_loop, name="fit-sweep", daemon=True)
            self._sweeper.start()

    def _sweep_loop(self) -> None:
        while not self._stop.wait(self.settings.fit_sweep_s):
            try:
                self.sweep()
            except Exception:  # a store outage: next time
                log.exception("fit sweep failed")

    # ------------------------------------------------------------------ reads
    def get(self, fid: str) -> FitRecord:
        check_hex_id(fid, "fit_id")
        rec = self.rows.get(fid)
        if rec is None:
            raise not_found("fit", fid)
        return rec

    def list(self, world: str | None) -> list[FitRecord]:
        return self.rows.list(world, 100)

    def delete(self, fid: str) -> None:
        """Cancel a running fit (its worker ends it at its next update) or forget a finished one; its folder goes
        with it once it is not running here."""
        check_hex_id(fid, "fit_id")
        if not self.rows.delete(fid):
            raise not_found("fit", fid)
        with self._lock:
            running = fid in self._running
        if not running:
            shutil.rmtree(self.root / fid, ignore_errors=True)

    @staticmethod
    def describe(rec: FitRecord) -> Fit:
        p = rec.progress
        return Fit(fit_id=rec.fit_id, world=rec.world, world_version=rec.spec["world_version"], status=rec.status,
                   budget_minutes=rec.spec["budget_minutes"], stages=rec.spec["stages"], created_at=rec.created_at,
                   updated_at=rec.updated_at, bundle_version=rec.bundle_version, error=rec.error,
                   progress=FitProgress(stage=p.get("stage"), stages_done=p.get("stages_done", []),
                                        done=p.get("done"), total=p.get("total"), unit=p.get("unit"),
                                        step=p.get("step"), eta_s=p.get("eta_s"), log_tail=p.get("log_tail", [])))

    def close(self) -> None:
        """At shutdown: end the fits running here (their rows stay running: the next worker's sweep resumes them)."""
        self._stop.set()
        with self._lock:
            threads = list(self._running.values())
        for thread in threads:
            thread.join(timeout=30)
        if self._sweeper is not None:
            self._sweeper.join(timeout=5)


def _record(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # not written yet, or being replaced (models.fit writes it atomically)
        return None


def _tail(path: Path, size: int = 16_384) -> str:
    try:
        with path.open("rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - size))
            return f.read().decode("utf-8", "replace")
    except OSError:
        return ""


def _group(pgid: int) -> list[bytes]:
    """The command lines of the processes in process group ``pgid`` (Linux's /proc; elsewhere none)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, pgrp, ...
            if int(fields[2]) == pgid:
                out.append((stat.parent / "cmdline").read_bytes())
        except (OSError, IndexError, ValueError):
            continue
    return out


def _kill_group(pgid: int) -> None:
    """SIGTERM to the fit's process group, SIGKILL after a few seconds if any of it is still there."""
    for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 0.0)):
        try:
            os.killpg(pgid, sig)
        except (ProcessLookupError, PermissionError):
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.1)
