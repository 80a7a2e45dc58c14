"""What the typed client retries: a 503 after its Retry-After, a request that never left, idempotent methods, and
a POST whose answer was lost, with the same Idempotency-Key on every attempt (the service answers the repeat with the
stored answer); never a POST without its key (a caller's own key is kept)."""

from __future__ import annotations

import httpx
import pytest

from clients import PlannerClient
from clients.client import _Base


def _client(handler, retries: int = 3) -> tuple[PlannerClient, list[httpx.Request]]:
    seen: list[httpx.Request] = []

    def record(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return handler(request, len(seen))

    return PlannerClient("http://test", retries=retries, backoff=0.001, transport=httpx.MockTransport(record)), seen


def test_a_post_whose_answer_is_lost_is_resent_with_the_same_key() -> None:
    def lost(request: httpx.Request, n: int) -> httpx.Response:
        raise httpx.ReadTimeout("the answer never came", request=request)

    c, seen = _client(lost)
    with pytest.raises(httpx.ReadTimeout):
        c._request("POST", "/v1/episodes/" + "a" * 32 + "/step", json={"observation": [0]})
    keys = {r.headers.get("idempotency-key") for r in seen}
    assert len(seen) == 4 and len(keys) == 1 and None not in keys  # 1 + 3 retries, one key
    other, seen2 = _client(lost, retries=0)
    with pytest.raises(httpx.ReadTimeout):
        other._request("POST", "/v1/plan", json={}, headers={"Idempotency-Key": "mine-1"})
    assert seen2[0].headers["idempotency-key"] == "mine-1"  # the caller's own key is sent as it is


def test_each_call_gets_its_own_key_and_reads_none() -> None:
    c, seen = _client(lambda request, n: httpx.Response(200, json={"ok": True}))
    c._request("POST", "/v1/plan", json={})
    c._request("POST", "/v1/plan", json={})
    c._request("GET", "/v1/plans")
    assert seen[0].headers["idempotency-key"] != seen[1].headers["idempotency-key"]
    assert "idempotency-key" not in seen[2].headers


def test_a_keyed_retry_that_meets_its_own_first_attempt_is_retried_again() -> None:
    answers = iter([httpx.ReadTimeout("lost"), httpx.Response(409, json={"error": {
        "code": "episode_conflict", "message": "stepped meanwhile", "field": None}}), httpx.Response(200, json={})])

    def replay(request: httpx.Request, n: int) -> httpx.Response:
        answer = next(answers)
        if isinstance(answer, Exception):
            raise httpx.ReadTimeout("lost", request=request)
        return answer

    c, seen = _client(replay)
    assert c._request("POST", "/v1/episodes/" + "a" * 32 + "/step", json={}).status_code == 200 and len(seen) == 3


def test_a_post_that_never_left_is_retried() -> None:
    def refused_then_ok(request: httpx.Request, n: int) -> httpx.Response:
        if n < 3:
            raise httpx.ConnectError("connection refused", request=request)
        return httpx.Response(200, json={"ok": True})

    c, seen = _client(refused_then_ok)
    assert c._request("POST", "/v1/plan", json={}).json() == {"ok": True}
    assert len(seen) == 3


def test_an_idempotent_method_is_retried_after_a_lost_answer() -> None:
    def lost_then_ok(request: httpx.Request, n: int) -> httpx.Response:
        if n == 1:
            raise httpx.ReadTimeout("lost", request=request)
        return httpx.Response(200, json={"status": "ok"})

    c, seen = _client(lost_then_ok)
    assert c.health() == {"status": "ok"} and len(seen) == 2


def test_a_503_is_retried_and_its_retry_after_is_honoured() -> None:
    def busy_then_ok(request: httpx.Request, n: int) -> httpx.Response:
        if n == 1:
            return httpx.Response(503, headers={"Retry-After": "2"}, json={"error": {
                "code": "store_unavailable", "message": "retry later", "field": None}})
        return httpx.Response(200, json={"ok": True})

    base = _Base("http://test", None, retries=3, backoff=0.001)
    busy = busy_then_ok(httpx.Request("POST", "http://test/v1/plan"), 1)
    assert base._settle(0, busy, None, "POST") == 2.0  # Retry-After, not the 1 ms backoff
    garbage = httpx.Response(503, headers={"Retry-After": "soon"})
    assert base._settle(0, garbage, None, "POST") < 0.01
    assert base._settle(0, httpx.Response(503, headers={"Retry-After": "99999"}), None, "GET") == 60.0
    with pytest.raises(Exception, match="503"):
        base._settle(3, busy, None, "POST")  # out of retries: the typed error


def test_the_backoff_is_jittered_and_grows() -> None:
    base = _Base("http://test", None, retries=5, backoff=1.0)
    draws = {round(base._backoff(2), 6) for _ in range(50)}
    assert len(draws) > 40 and min(draws) >= 2.0 and max(draws) <= 4.0  # 4 s, jittered down to half
