"""Typed HTTP client of the planning service (sync and async); shares only the service's schemas."""

from .client import AsyncPlannerClient, PlannerClient
from .errors import (
    ApiError,
    AuthError,
    ConflictError,
    NotFoundError,
    PreconditionFailedError,
    ServiceUnavailableError,
    ValidationError,
    result_of,
)
from .streams import AsyncStepStream, StepStream

__all__ = [
    "ApiError",
    "AsyncPlannerClient",
    "AsyncStepStream",
    "AuthError",
    "ConflictError",
    "NotFoundError",
    "PlannerClient",
    "PreconditionFailedError",
    "ServiceUnavailableError",
    "StepStream",
    "ValidationError",
    "result_of",
]
