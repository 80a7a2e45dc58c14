"""The service as real processes: concurrent writers across workers, kill -9, slow and oversized clients."""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

import sim

from ..servers import running

DEFAULT = "prisoner_escape-default"


def _zone(k: int, writer: int) -> dict:
    return {"id": f"w{writer}-{k}", "shape": "circle", "center": [300 + 7 * k, 300 + 90 * writer], "radius": 40,
            "cost": 0.5}


def _post_zones(url: str, writer: int, n: int, acked: list[str], barrier: threading.Barrier | None = None) -> None:
    with httpx.Client(base_url=url, timeout=60) as c:
        if barrier is not None:
            barrier.wait()
        for k in range(n):
            try:
                r = c.post(f"/v1/costmaps/{DEFAULT}/zones", json=_zone(k, writer))
            except httpx.HTTPError:  # the server was killed under us: this write was never acknowledged
                return
            if r.status_code == 201:
                acked.append(f"w{writer}-{k}")


def test_concurrent_zone_writes_through_two_workers_lose_nothing(tmp_path: Path) -> None:
    """Four clients POST zones without If-Match through two worker processes: every 201 stays. (Before the
    read-modify-write under the writers' lock, about 28 % of the acknowledged zones were gone.)"""
    writers, per_writer = 4, 60
    with running(tmp_path, workers=2, DRP_MAX_ZONES="1000") as server:
        acked: list[str] = []
        barrier = threading.Barrier(writers)
        with ThreadPoolExecutor(writers) as pool:
            for w in range(writers):
                pool.submit(_post_zones, server.url, w, per_writer, acked, barrier)
        stored = httpx.get(f"{server.url}/v1/costmaps/{DEFAULT}", timeout=30).json()
    ids = {z["id"] for z in stored["zones"]}
    assert len(acked) == writers * per_writer  # nothing refused...
    assert set(acked) <= ids  # ...and nothing acknowledged lost
    assert stored["version"] >= 1 + writers * per_writer  # every write was its own version


def _step_episode(url: str, episode: dict, stop: threading.Event) -> None:
    """Steps one served episode until the server dies; ``episode["acked"]`` gets the step count of every 2xx."""
    env = sim.make("prisoner_escape")
    obs, info = env.reset(seed=11)
    p = info["evader_position"]
    path = np.stack([np.linspace(p[0], 323, 10), np.linspace(p[1], 1623, 10)], axis=1).round().tolist()
    with httpx.Client(base_url=url, timeout=30) as c:
        episode["id"] = c.post("/v1/episodes", json={"domain": "prisoner_escape", "waypoints": path,
                                                     "seed": 3}).json()["episode_id"]
        while not stop.is_set():
            try:
                r = c.post(f"/v1/episodes/{episode['id']}/step", json={"observation": obs.tolist()})
            except httpx.HTTPError:
                return
            if r.status_code != 200:
                return
            episode["acked"].append(r.json()["step"])
            action = r.json()["action"]
            obs, _, term, trunc, _ = env.step(np.array([action["speed"], action["heading"]]))
            if term or trunc:
                obs, _ = env.reset(seed=11)


def test_kill_9_during_writes_loses_nothing_acknowledged(tmp_path: Path) -> None:
    acked_zones: list[str] = []
    episode: dict = {"id": None, "acked": []}
    stop = threading.Event()
    with running(tmp_path, DRP_MAX_ZONES="1000") as server:
        threads = [threading.Thread(target=_post_zones, args=(server.url, w, 400, acked_zones)) for w in range(2)]
        threads.append(threading.Thread(target=_step_episode, args=(server.url, episode, stop)))
        for t in threads:
            t.start()
        deadline = time.monotonic() + 60
        while (len(acked_zones) < 40 or len(episode["acked"]) < 40) and time.monotonic() < deadline:
            time.sleep(0.05)
        server.kill9()  # mid-write: the clients are still sending
        stop.set()
        for t in threads:
            t.join(60)
    assert len(acked_zones) >= 40 and len(episode["acked"]) >= 40  # the kill really came during the writes
    assert len(acked_zones) < 800  # and before the writers were done
    with running(tmp_path) as again, httpx.Client(base_url=again.url, timeout=30) as c:
        zones = {z["id"] for z in c.get(f"/v1/costmaps/{DEFAULT}").json()["zones"]}
        stored = c.get(f"/v1/episodes/{episode['id']}").json()
    assert set(acked_zones) <= zones
    # every acknowledged step counted; at most the one in flight at the kill committed without its answer
    last = max(episode["acked"])
    assert last <= stored["steps"] <= last + 1


def _read_for(sock: socket.socket, seconds: float) -> tuple[bytes, bool]:
    """What the server sends within ``seconds``, and whether it closed the connection meanwhile."""
    sock.settimeout(0.05)
    got = b""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            continue
        except ConnectionResetError:
            return got, True
        if not chunk:
            return got, True
        got += chunk
    return got, False


def _closed_within(sock: socket.socket, seconds: float) -> bytes | None:
    """What the server sent before closing the connection, or None if it was still open after ``seconds``."""
    got, closed = _read_for(sock, seconds)
    return got if closed else None


def _trickle(sock: socket.socket, data: bytes, every: float, seconds: float) -> bytes | None:
    """Send ``data`` one byte every ``every`` s; what the server answered once it closed, None if it never did."""
    deadline = time.monotonic() + seconds
    got = b""
    for byte in data:
        if time.monotonic() > deadline:
            return None
        try:
            sock.sendall(bytes([byte]))
        except (BrokenPipeError, ConnectionResetError):
            return got
        more, closed = _read_for(sock, every)
        got += more
        if closed:
            return got
    return None


def test_slow_idle_and_oversized_clients_are_cut_off(tmp_path: Path) -> None:
    limits = {"DRP_HEADER_TIMEOUT_S": "2", "DRP_BODY_TIMEOUT_S": "2", "DRP_KEEP_ALIVE_S": "2",
              "DRP_MAX_HEADER_BYTES": "8192"}
    with running(tmp_path, **limits) as server:
        addr = ("127.0.0.1", server.port)
        # a connection that never speaks
        with socket.create_connection(addr) as s:
            assert _closed_within(s, 15) is not None
        # headers one byte every 0.5 s: each byte is "activity", yet the headers never finish in time
        with socket.create_connection(addr) as s:
            answer = _trickle(s, b"POST /v1/plan HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 200, 0.5, 20)
            assert answer is not None and answer.startswith(b"HTTP/1.1 408")
        # a body at one byte every 3 s, after complete headers
        with socket.create_connection(addr) as s:
            s.sendall(b"POST /v1/plan HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                      b"Content-Length: 100\r\n\r\n")
            answer = _trickle(s, b"{" + b" " * 99, 3.0, 20)
            assert answer is not None and answer.startswith(b"HTTP/1.1 408")
        # a body at one byte a second: never pausing 2 s, but far under the minimum rate (1 KiB/s after 5 s)
        with socket.create_connection(addr) as s:
            s.sendall(b"POST /v1/plan HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                      b"Content-Length: 100\r\n\r\n")
            t0 = time.monotonic()
            answer = _trickle(s, b"{" + b" " * 99, 1.0, 20)
            assert answer is not None and answer.startswith(b"HTTP/1.1 408") and b"DRP_BODY_MIN_RATE" in answer
            assert time.monotonic() - t0 < 9
        # an idle keep-alive after a complete request
        with socket.create_connection(addr) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            answer = _closed_within(s, 15)
            assert answer is not None and answer.startswith(b"HTTP/1.1 200")
        # 20 MB of header: refused once the limit is passed, not buffered whole
        with socket.create_connection(addr) as s:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: ")
            sent = 0
            try:
                while sent < 20_000_000:
                    s.sendall(b"b" * 65536)
                    sent += 65536
            except (BrokenPipeError, ConnectionResetError):
                pass
            assert sent < 20_000_000  # the server stopped reading long before
            answer = _closed_within(s, 15)
            # closed (the 431 it wrote may be lost to the reset our unread bytes cause), not left open
            assert answer is not None and (answer == b"" or answer.startswith(b"HTTP/1.1 431"))
        # and the server still answers normal requests
        assert httpx.get(server.url + "/healthz", timeout=10).json() == {"status": "ok"}


def test_past_the_connection_limit_the_answer_is_the_apis_503_with_retry_after(tmp_path: Path) -> None:
    with running(tmp_path, DRP_MAX_CONNECTIONS="2", DRP_HEADER_TIMEOUT_S="20") as server:
        addr = ("127.0.0.1", server.port)
        held = [socket.create_connection(addr) for _ in range(2)]  # two idle connections fill the worker
        try:
            time.sleep(0.5)  # both accepted before the third speaks
            with socket.create_connection(addr) as s:
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
                answer = _closed_within(s, 15)
        finally:
            for s in held:
                s.close()
        assert answer is not None
        head, _, body = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 503") and b"retry-after: 1" in head.lower()
        assert b"content-type: application/json" in head.lower()
        assert json.loads(body)["error"]["code"] == "too_many_connections"


def test_one_client_address_holds_at_most_its_cap_of_connections(tmp_path: Path) -> None:
    """Past DRP_MAX_CONNECTIONS_PER_CLIENT a client's next connection gets the API's 429 at once; another address
    (here 127.0.0.2, which loopback also answers from) is served meanwhile, and a slot freed is a slot again."""
    with running(tmp_path, DRP_MAX_CONNECTIONS_PER_CLIENT="3", DRP_HEADER_TIMEOUT_S="20") as server:
        addr = ("127.0.0.1", server.port)
        held = [socket.create_connection(addr) for _ in range(3)]
        try:
            time.sleep(0.5)
            with socket.create_connection(addr) as s:
                answer = _closed_within(s, 10)  # refused before it sent anything
            assert answer is not None
            head, _, body = answer.partition(b"\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 429") and b"retry-after: 1" in head.lower()
            assert json.loads(body)["error"]["code"] == "too_many_connections"
            with socket.create_connection(addr, source_address=("127.0.0.2", 0)) as s:
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                other = _closed_within(s, 10)
            assert other is not None and other.startswith(b"HTTP/1.1 200")
            held.pop().close()
            time.sleep(0.5)
            assert httpx.get(server.url + "/healthz", timeout=10).status_code == 200
        finally:
            for s in held:
                s.close()


def test_the_api_key_is_checked_before_any_body_is_read(tmp_path: Path) -> None:
    """A write without the key is refused from its headers alone, on both lanes: its body (here one that never
    comes) is never read or waited for, so keyless slow bodies cannot hold the worker's slots."""
    with running(tmp_path, DRP_API_KEY="test-key-0123456789", DRP_BODY_TIMEOUT_S="20") as server:
        for path, method in (("/v1/plan", "POST"), ("/v1/costmaps/prisoner_escape-default/zones", "PUT")):
            with socket.create_connection(("127.0.0.1", server.port)) as s:
                s.sendall(f"{method} {path} HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                          "Content-Length: 100000\r\n\r\n{".encode())
                t0 = time.monotonic()
                s.settimeout(5)
                answer = s.recv(65536)
                head_at = time.monotonic() - t0
                while b"\r\n\r\n" not in answer or len(answer.split(b"\r\n\r\n", 1)[1]) < int(
                        re.search(rb"content-length: (\d+)", answer, re.I).group(1)):  # the body's own segment
                    answer += s.recv(65536)
                assert answer.startswith(b"HTTP/1.1 401") and head_at < 2, (path, answer[:200])
                assert b"api_key_missing" in answer


def _bad_text_frame(port: int) -> bytes:
    """A WebSocket text frame that is not UTF-8, on the step stream; what the server sends back."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall(f"GET /v1/episodes/stream HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                  f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode())
        assert s.recv(4096).startswith(b"HTTP/1.1 101")
        payload, mask = b"\xff\xfe\xfd", os.urandom(4)
        s.sendall(bytes([0x81, 0x80 | len(payload)]) + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
        return _closed_within(s, 10) or b""


def test_a_bad_websocket_frame_is_one_log_line_not_a_traceback(tmp_path: Path) -> None:
    with running(tmp_path) as server:
        answers = [_bad_text_frame(server.port) for _ in range(3)]
        time.sleep(0.5)
        log = server.log.read_text()
    assert all(a.startswith(b"\x88\x02\x03\xef") for a in answers)  # a close frame with 1007, invalid data
    assert log.count("Invalid UTF-8 sequence received from client.") == 3
    assert "Traceback" not in log and "UnicodeDecodeError" not in log
