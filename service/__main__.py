"""``python -m service [--host H] [--port P] [--workers N]``: serve the API with the shipped checkpoints and the
embedded SQLite store (or the PostgreSQL one that ``DRP_STORE_URL`` names)."""

from __future__ import annotations

import argparse
import logging
import sys

import uvicorn
from pydantic import ValidationError

from . import workers
from .config import Settings
from .connections import GuardedHttpToolsProtocol
from .store import StoreError, open_store
from .telemetry import log_to_stderr


def _settings_or_exit() -> Settings:
    try:
        return Settings()
    except ValidationError as exc:  # one line per bad setting, naming its environment variable
        lines = [f"DRP_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}" for e in exc.errors()]
        sys.exit("error: bad settings\n  " + "\n  ".join(lines))


# Beside the connections: the store's, the checkpoints', the log's and the event loop's own descriptors.
SPARE_FILES = 256


def raise_open_file_limit(connections: int) -> int:
    """Raise the soft open-file limit to hold ``connections`` sockets (many systems start processes at 1,024);
    returns the connections the limit then allows, which the caller uses as the cap."""
    try:
        import resource
    except ImportError:  # not on POSIX
        return connections
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    wanted = connections + SPARE_FILES
    if soft != resource.RLIM_INFINITY and soft < wanted:
        target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    if soft == resource.RLIM_INFINITY or soft >= wanted:
        return connections
    allowed = max(1, soft - SPARE_FILES)
    logging.getLogger("service").warning("the open-file limit is %d (hard limit %s): at most %d connections per "
                                         "worker, not DRP_MAX_CONNECTIONS=%d", soft, hard, allowed, connections)
    return allowed


def main() -> None:
    log_to_stderr()  # the service's own lines (what it loaded, store errors) beside uvicorn's
    settings = _settings_or_exit()
    parser = argparse.ArgumentParser(prog="python -m service", description=__doc__)
    parser.add_argument("--host", default=settings.host)
    parser.add_argument("--port", type=int, default=settings.port)
    parser.add_argument("--workers", type=int, default=settings.workers, help="server processes (DRP_WORKERS)")
    args = parser.parse_args()
    try:  # a damaged or unwritable store is one line that names the file, not a traceback from every worker
        open_store(settings).close()
    except StoreError as exc:
        sys.exit(f"error: {exc}")
    limits = {"http": GuardedHttpToolsProtocol, "timeout_keep_alive": int(max(1, round(settings.keep_alive_s))),
              "limit_concurrency": raise_open_file_limit(settings.max_connections), "log_level": "info",
              "access_log": settings.access_log, "ws_max_size": settings.max_body_bytes}
    if args.workers > 1 and workers.available():  # each worker builds its own app from the same environment
        workers.serve(args.host, args.port, args.workers, **limits)
    elif args.workers > 1:
        uvicorn.run(workers.APP, factory=True, host=args.host, port=args.port, workers=args.workers, **limits)
    else:
        from .app import create_app

        uvicorn.run(create_app(settings), host=args.host, port=args.port, **limits)


if __name__ == "__main__":
    main()
