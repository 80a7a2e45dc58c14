"""The step stream's client side: one WebSocket (``/v1/episodes/stream``) for a group of served episodes.

    with client.stream() as s:
        answer = s.step(episode_id, observation)          # one round trip
        results = s.step_many([(eid, obs), ...])           # all sent, then all answers read, in order

``send`` and ``receive`` are the two halves, for a simulator that keeps observations in flight. Answers come back
in the order sent (``EpisodeStepResult``: ``step``, or ``error`` with its HTTP status); ``step`` raises the typed
error (``ConflictError`` for a 409 ...) as the HTTP client would.

The stream numbers its messages itself: once it knows an episode's step count (from an answer, or from
``counts=`` when it is opened), each message carries the count it expects (``expected_step``), so a message sent
again, on this stream or on a new one opened with the old one's ``counts``, replays its stored answer instead of
stepping twice. A refused message leaves the count where it was; messages already in flight behind it then come
back as ``step_mismatch`` (the server never took a step they follow), and the stream stops numbering that
episode until its next answer.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from websockets.asyncio.client import ClientConnection as AsyncConnection
from websockets.asyncio.client import connect as async_connect
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from service.schemas.episode import EpisodeStepResult, StepResponse

from .errors import api_error, result_of
from .wire import step_message


def stream_url(base_url: str) -> str:
    return base_url.replace("https://", "wss://", 1).replace("http://", "ws://", 1) + "/v1/episodes/stream"


def _closed(exc: ConnectionClosed) -> Exception:
    rcvd = exc.rcvd
    if rcvd is not None and 4000 <= rcvd.code < 5000:  # the server's refusal: 4000 + the HTTP status
        return api_error(rcvd.code - 4000, rcvd.reason or "closed", f"the step stream was closed: {rcvd.reason}")
    return ConnectionError(f"the step stream closed: {exc}")


def _result(raw: str | bytes) -> EpisodeStepResult:
    return EpisodeStepResult.model_validate_json(raw)


class Sequencer:
    """Each episode's step count as the stream's answers tell it, and the count each message in flight expects."""

    def __init__(self, counts: dict[str, int] | None = None) -> None:
        self.counts: dict[str, int] = dict(counts or {})
        self._in_flight: deque[tuple[str, int | None]] = deque()

    def number(self, episode_id: str, given: int | None) -> int | None:
        """The count this message expects: the caller's, else the known one (None: not known yet)."""
        expected = given if given is not None else self.counts.get(episode_id)
        self._in_flight.append((episode_id, expected))
        if expected is not None:
            self.counts[episode_id] = expected + 1  # what the next message expects if this one counts
        return expected

    def answered(self, result: EpisodeStepResult) -> None:
        if not self._in_flight:
            return
        episode_id, expected = self._in_flight.popleft()
        if result.step is not None:
            self.counts[episode_id] = result.step.step
        elif (result.error is not None and result.error.code == "step_mismatch") or expected is None:
            self.counts.pop(episode_id, None)  # the count is not what this stream thought: learn it again
        else:
            self.counts[episode_id] = expected  # refused: it did not count


class StepStream:
    def __init__(self, base_url: str, headers: dict[str, str], open_timeout: float = 10.0,
                 counts: dict[str, int] | None = None) -> None:
        self.url = stream_url(base_url)
        self._headers, self._open_timeout = headers, open_timeout
        self._ws: ClientConnection | None = None
        self._sequence = Sequencer(counts)

    @property
    def counts(self) -> dict[str, int]:
        """Each episode's step count as this stream knows it: pass it to a new stream to go on numbering."""
        return dict(self._sequence.counts)

    def __enter__(self) -> StepStream:
        # entered as its own context manager (what websockets asks of a connection that the caller closes)
        self._ws = connect(self.url, additional_headers=self._headers, open_timeout=self._open_timeout,
                           compression=None).__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    @property
    def _conn(self) -> ClientConnection:
        if self._ws is None:
            raise RuntimeError("the stream is not open: use it as `with client.stream() as s:`")
        return self._ws

    def send(self, episode_id: str, observation: Sequence[float] | np.ndarray,
             expected_step: int | None = None) -> None:
        """``expected_step``: the episode's step count before this one (default: the count the stream knows); a
        message sent again (after a lost answer or a reconnect) then gets the stored answer, not a second step."""
        try:
            self._conn.send(step_message(episode_id, observation, self._sequence.number(episode_id, expected_step)))
        except ConnectionClosed as exc:
            raise _closed(exc) from None

    def receive(self) -> EpisodeStepResult:
        try:
            result = _result(self._conn.recv())
        except ConnectionClosed as exc:
            raise _closed(exc) from None
        self._sequence.answered(result)
        return result

    def step(self, episode_id: str, observation: Sequence[float] | np.ndarray) -> StepResponse:
        self.send(episode_id, observation)
        return result_of(self.receive())

    def step_many(self, steps: Sequence[tuple[str, Sequence[float] | np.ndarray]]) -> list[EpisodeStepResult]:
        for eid, obs in steps:
            self.send(eid, obs)
        return [self.receive() for _ in steps]


class AsyncStepStream:
    def __init__(self, base_url: str, headers: dict[str, str], open_timeout: float = 10.0,
                 counts: dict[str, int] | None = None) -> None:
        self.url = stream_url(base_url)
        self._headers, self._open_timeout = headers, open_timeout
        self._ws: AsyncConnection | None = None
        self._sequence = Sequencer(counts)

    @property
    def counts(self) -> dict[str, int]:
        """Each episode's step count as this stream knows it: pass it to a new stream to go on numbering."""
        return dict(self._sequence.counts)

    async def __aenter__(self) -> AsyncStepStream:
        self._ws = await async_connect(self.url, additional_headers=self._headers, open_timeout=self._open_timeout,
                                       compression=None)
        return self

    async def __aexit__(self, *exc: Any) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        if self._ws is not None:
            await self._ws.close()
            self._ws = None

    @property
    def _conn(self) -> AsyncConnection:
        if self._ws is None:
            raise RuntimeError("the stream is not open: use it as `async with client.stream() as s:`")
        return self._ws

    async def send(self, episode_id: str, observation: Sequence[float] | np.ndarray,
                   expected_step: int | None = None) -> None:
        """As ``StepStream.send``."""
        try:
            await self._conn.send(step_message(episode_id, observation,
                                               self._sequence.number(episode_id, expected_step)))
        except ConnectionClosed as exc:
            raise _closed(exc) from None

    async def receive(self) -> EpisodeStepResult:
        try:
            result = _result(await self._conn.recv())
        except ConnectionClosed as exc:
            raise _closed(exc) from None
        self._sequence.answered(result)
        return result

    async def step(self, episode_id: str, observation: Sequence[float] | np.ndarray) -> StepResponse:
        await self.send(episode_id, observation)
        return result_of(await self.receive())

    async def step_many(self, steps: Sequence[tuple[str, Sequence[float] | np.ndarray]]) -> list[EpisodeStepResult]:
        for eid, obs in steps:
            await self.send(eid, obs)
        return [await self.receive() for _ in steps]
