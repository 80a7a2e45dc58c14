"""``python -m service [--host H] [--port P]``: serve the API with the shipped checkpoints and the SQLite store."""

from __future__ import annotations

import argparse

import uvicorn

from .app import create_app
from .config import Settings


def main() -> None:
    settings = Settings()
    parser = argparse.ArgumentParser(prog="python -m service", description=__doc__)
    parser.add_argument("--host", default=settings.host)
    parser.add_argument("--port", type=int, default=settings.port)
    parser.add_argument("--workers", type=int, default=settings.workers, help="server processes (DRP_WORKERS)")
    args = parser.parse_args()
    if args.workers > 1:  # each worker builds its own app from the same environment
        uvicorn.run("service.app:create_app", factory=True, host=args.host, port=args.port, workers=args.workers,
                    log_level="info", access_log=settings.access_log)
    else:
        uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info",
                    access_log=settings.access_log)


if __name__ == "__main__":
    main()
