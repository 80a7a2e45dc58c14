"""The shared app of a test module: one store, one set of loaded models, for the tests that need no settings of
their own. And a check over every route test: each status a test here gets back from a documented route must be
declared for that route in the OpenAPI document (checked when the session ends, per test process)."""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from typing import Any

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from .common import make_client

OBSERVED: dict[tuple[str, str], set[int]] = {}  # (method, path as requested) -> statuses seen
_request = TestClient.request


def _recording(self: TestClient, method: str, url: Any, *args: Any, **kwargs: Any) -> Any:
    response = _request(self, method, url, *args, **kwargs)
    OBSERVED.setdefault((method.lower(), response.request.url.path), set()).add(response.status_code)
    if not hasattr(TestClient, "document"):
        TestClient.document = self.app.openapi()  # type: ignore[attr-defined]  # the same for every app here
    return response


TestClient.request = _recording  # type: ignore[method-assign]


def undeclared(document: dict[str, Any]) -> list[str]:
    """Each (method, route, status) observed that the document does not declare."""
    routes = [(re.compile("^" + re.sub(r"\{[^}]+\}", "[^/]+", path) + "$"), path, item)
              for path, item in document["paths"].items()]
    found = []
    for (method, path), statuses in sorted(OBSERVED.items()):
        route = next(((template, item) for regex, template, item in routes if regex.match(path)), None)
        if route is None or method not in route[1]:
            continue  # not a documented route (an unknown path's 404, /openapi.json ...)
        declared = {int(code) for code in route[1][method]["responses"] if code.isdigit()}
        found += [f"{method.upper()} {route[0]}: {status}" for status in sorted(statuses - declared - {200})]
    return found


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    document = getattr(TestClient, "document", None)
    if document is None:
        return
    missing = undeclared(document)
    if missing:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
        print("\nstatuses the route tests got back that the OpenAPI document does not declare:\n  "
              + "\n  ".join(missing))


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with make_client(tmp_path_factory.mktemp("svc")) as c:
        yield c
