"""Request and response schemas of the API (pydantic only: the client imports these, nothing heavier)."""
