"""The planning service (FastAPI): built on ``models``. Arrives with issue 5."""
