"""The per-client request rate limit: a token bucket per client address, a 429 with Retry-After on both lanes
before any body is read, health probes never limited, X-Forwarded-For only from a trusted proxy."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.rate_limit import RateLimiter

from .common import make_client


def test_a_bucket_lets_a_burst_through_then_the_rate() -> None:
    limiter = RateLimiter(rate=2.0, burst=3.0)
    assert [limiter.wait("a", now=10.0) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert limiter.wait("a", now=10.0) == pytest.approx(0.5)  # one token comes back every half second
    assert limiter.wait("b", now=10.0) == 0.0  # another client has its own bucket
    assert limiter.wait("a", now=10.5) == 0.0
    assert limiter.wait("a", now=10.5) == pytest.approx(0.5)
    assert limiter.wait("a", now=100.0) == 0.0  # a full bucket holds the burst, never more
    assert [limiter.wait("a", now=100.0) for _ in range(3)][-1] == pytest.approx(0.5)


def test_no_limit_when_the_rate_is_zero() -> None:
    limiter = RateLimiter(rate=0.0, burst=1.0)
    assert all(limiter.wait("a", now=0.0) == 0.0 for _ in range(10_000))


def test_the_oldest_clients_bucket_goes_first_when_there_are_too_many() -> None:
    limiter = RateLimiter(rate=1.0, burst=1.0, max_clients=2)
    limiter.wait("a", now=0.0)
    limiter.wait("b", now=0.0)
    assert limiter.wait("a", now=0.0) > 0  # a is now the most recent, b the oldest
    limiter.wait("c", now=0.0)  # evicts b
    assert limiter.wait("b", now=0.0) == 0.0  # b is back with a full bucket
    assert limiter.wait("a", now=0.0) == 0.0  # ... which evicted a, the oldest then


def test_past_the_burst_both_lanes_answer_429_and_the_probes_still_answer(tmp_path: Path) -> None:
    with make_client(tmp_path, rate_limit=0.001, rate_burst=3) as client:
        assert [client.get("/v1/domains").status_code for _ in range(3)] == [200, 200, 200]
        for method, path, body in (("GET", "/v1/domains", None), ("POST", "/v1/plan", {"domain": "prisoner_escape"}),
                                   ("POST", "/v1/costmaps", {"costmap_id": "x"})):
            r = client.request(method, path, json=body)
            assert r.status_code == 429, (path, r.text)
            assert r.json()["error"]["code"] == "rate_limited" and "DRP_RATE_LIMIT" in r.json()["error"]["message"]
            assert int(r.headers["retry-after"]) >= 1
        assert client.get("/healthz").status_code == 200
        assert client.get("/readyz").status_code == 200
        assert client.get("/metrics").status_code == 200
        assert 'route="rate_limited"' in client.get("/metrics").text


def test_a_forwarded_address_counts_only_behind_a_trusted_proxy(tmp_path: Path) -> None:
    spoofed = [{"X-Forwarded-For": f"203.0.113.{k}"} for k in range(4)]
    with make_client(tmp_path / "open", rate_limit=0.001, rate_burst=2) as client:
        # not trusted: the header is the client's own words, and every request is the same client
        assert [client.get("/v1/domains", headers=h).status_code for h in spoofed] == [200, 200, 429, 429]
    with make_client(tmp_path / "proxied", rate_limit=0.001, rate_burst=2, trust_forwarded_for=True) as client:
        # behind the proxy: the last entry is the address the proxy saw; what came before it is not believed
        statuses = [client.get("/v1/domains", headers={"X-Forwarded-For": f"10.9.9.9, 198.51.100.{k % 2}"})
                    .status_code for k in range(6)]
        assert statuses == [200, 200, 200, 200, 429, 429]
