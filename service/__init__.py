"""The planning service (FastAPI), built on ``models`` and ``sim``; its module map is in ``docs/architecture.md``."""
