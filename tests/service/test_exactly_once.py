"""Exactly once through a proxy that loses answers: the server commits, the proxy then drops one answer in five
(it closes the client's connection instead of sending it), and the typed client retries with the same
Idempotency-Key. Every plan is stored once, and every step counts once: each episode's step count is the number of
answers the client saw, and the answers' step numbers run 1, 2, 3 ... with no gap and no repeat."""

from __future__ import annotations

import random
import socket
import threading
from contextlib import suppress
from pathlib import Path

import httpx
import pytest

from clients import PlannerClient
from clients.errors import result_of

from ..servers import running
from .common import PLAN, episode_path


class LossyProxy:
    """A TCP proxy in front of one HTTP server that reads each whole answer from the server and then, with
    probability ``loss``, closes the client's connection instead of passing the answer on."""

    def __init__(self, upstream: tuple[str, int], loss: float, seed: int = 0) -> None:
        self.upstream = upstream
        self.loss = loss
        self.rng = random.Random(seed)
        self.lock = threading.Lock()
        self.dropped = self.passed = 0
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            server = socket.create_connection(self.upstream)
            threading.Thread(target=self._requests, args=(client, server), daemon=True).start()
            threading.Thread(target=self._answers, args=(server, client), daemon=True).start()

    @staticmethod
    def _requests(client: socket.socket, server: socket.socket) -> None:
        try:
            while data := client.recv(65536):
                server.sendall(data)
        except OSError:
            pass
        finally:
            with suppress(OSError):
                server.shutdown(socket.SHUT_WR)

    def _answers(self, server: socket.socket, client: socket.socket) -> None:
        buf = b""
        try:
            while True:
                while b"\r\n\r\n" not in buf:
                    chunk = server.recv(65536)
                    if not chunk:
                        return
                    buf += chunk
                head, buf = buf.split(b"\r\n\r\n", 1)
                length = next(int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")
                              if line.lower().startswith(b"content-length:"))
                while len(buf) < length:
                    chunk = server.recv(65536)
                    if not chunk:
                        return
                    buf += chunk
                answer, buf = head + b"\r\n\r\n" + buf[:length], buf[length:]
                with self.lock:
                    drop = self.rng.random() < self.loss
                    self.dropped += drop
                    self.passed += not drop
                if drop:  # the server has answered (and committed): the client never hears of it
                    return
                client.sendall(answer)
        except OSError:
            pass
        finally:
            for s in (client, server):  # shutdown first: it wakes the other thread's recv and sends the FIN
                with suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
                with suppress(OSError):
                    s.close()

    def close(self) -> None:
        self.sock.close()


@pytest.mark.parametrize("plans, episodes, steps", [pytest.param(150, 8, 250, id="suite"),
                                                    pytest.param(1000, 32, 5000, id="goal",
                                                                 marks=pytest.mark.slow)])
def test_every_write_through_a_lossy_proxy_counts_once(tmp_path: Path, plans: int, episodes: int,
                                                       steps: int) -> None:
    with running(tmp_path / "data") as server:
        proxy = LossyProxy(("127.0.0.1", server.port), loss=0.2)
        direct = httpx.Client(base_url=server.url, timeout=30)
        try:
            with PlannerClient(f"http://127.0.0.1:{proxy.port}", retries=12, backoff=0.001) as c:
                ids = {c.plan(PLAN["domain"], PLAN["start"], PLAN["hideouts"], num_samples=5, seed=k).plan_id
                       for k in range(plans)}
                assert len(ids) == plans
                stored, cursor = set(), None
                while True:
                    page = direct.get("/v1/plans", params={"limit": 100, **({"cursor": cursor} if cursor else {})})
                    stored |= {p["plan_id"] for p in page.json()["items"]}
                    cursor = page.json()["next_cursor"]
                    if cursor is None:
                        break
                assert stored == ids  # exactly the plans the client was answered: none twice, none lost

                obs, path = episode_path()
                eids = [c.create_episode("prisoner_escape", waypoints=path).episode_id for _ in range(episodes)]
                assert len(direct.get("/v1/episodes", params={"limit": 100}).json()["items"]) == episodes
                seen: dict[str, list[int]] = {e: [] for e in eids}
                for _ in range(steps):
                    for eid, entry in zip(eids, c.step_many([(e, obs) for e in eids]), strict=True):
                        seen[eid].append(result_of(entry).step)
                for eid in eids:
                    assert seen[eid] == list(range(1, steps + 1))
                    assert direct.get(f"/v1/episodes/{eid}").json()["steps"] == steps
            assert proxy.dropped > 0.15 * (plans + episodes + steps)  # the proxy did lose answers
        finally:
            proxy.close()
            direct.close()
