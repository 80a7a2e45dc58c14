"""Typed HTTP client of the planning service. Arrives with issue 5."""
