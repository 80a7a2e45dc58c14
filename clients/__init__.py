"""Typed HTTP client of the planning service (sync and async); shares only the service's schemas."""

from .client import (
    ApiError,
    AsyncPlannerClient,
    AuthError,
    ConflictError,
    NotFoundError,
    PlannerClient,
    PreconditionFailedError,
    ServiceUnavailableError,
    ValidationError,
)

__all__ = ["ApiError", "AsyncPlannerClient", "AuthError", "ConflictError", "NotFoundError", "PlannerClient",
           "PreconditionFailedError", "ServiceUnavailableError", "ValidationError"]
