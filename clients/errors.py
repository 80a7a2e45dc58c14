"""The typed client's errors: one class per kind of answer the service gives, from its error envelope's status.

Apart from ``client`` and ``streams`` so that both raise the same types without importing each other.
"""

from __future__ import annotations

from service.schemas.episode import EpisodeStepResult, StepResponse


class ApiError(Exception):
    def __init__(self, status: int, code: str, message: str, field: str | None = None) -> None:
        super().__init__(f"{status} {code}: {message}")
        self.status, self.code, self.message, self.field = status, code, message, field


class ValidationError(ApiError):
    """422: the request broke a rule; ``field`` names where."""


class NotFoundError(ApiError):
    pass


class AuthError(ApiError):
    """401 (no API key) or 403 (wrong key)."""


class ConflictError(ApiError):
    """409: an episode stepped by another request at the same time (``episode_conflict``: that step did not count;
    send it again with the new observation), or a zone id that exists (``duplicate_zone_id``)."""


class PreconditionFailedError(ApiError):
    """412: the If-Match ETag is stale; read the resource again and retry."""


class ServiceUnavailableError(ApiError):
    pass


_BY_STATUS = {401: AuthError, 403: AuthError, 404: NotFoundError, 409: ConflictError, 412: PreconditionFailedError,
              422: ValidationError, 503: ServiceUnavailableError}


def api_error(status: int, code: str, message: str, field: str | None = None) -> ApiError:
    """The typed error of an answer with this status (``NotFoundError`` for 404, ...)."""
    return _BY_STATUS.get(status, ApiError)(status, code, message, field)


def result_of(entry: EpisodeStepResult) -> StepResponse:
    """One entry of a batched or streamed step: its answer, or its error raised (``ConflictError`` for a 409)."""
    if entry.step is not None:
        return entry.step
    err = entry.error
    raise api_error(entry.status, err.code if err else "error", err.message if err else "no answer",
                    err.field if err else None)
