"""``/v1/episodes/stream``: one WebSocket for a group of served episodes, one message per observation and one per
action, in order.

A client that simulates many episodes sends each observation as ``{"episode_id", "observation"}`` (the body of
``POST /v1/episodes/{id}/step`` with the id added) and gets back one ``EpisodeStepResult`` per message, in the
order sent: ``{"episode_id", "status": 200, "step": {...}}`` or the entry's error with its HTTP status (404, 409,
422). No connection set-up, headers or HTTP parsing per step, and every message that arrives while the previous
ones are in the model joins the same micro-batch as HTTP steps do (``Episodes.step``, committed before its answer
is sent). Steps of one episode run in the order sent, each after the one before it has committed; different
episodes' steps waiting together are stepped together.

The API key, when the server has one, goes in the handshake's ``X-API-Key`` header. A refused handshake is
accepted, answered with the error message and closed with code 4000 + the HTTP status (4401 missing, 4403 wrong):
browsers cannot read an HTTP status from a refused WebSocket.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import WebSocket, WebSocketDisconnect

from .core import Services
from .deps import check_api_key
from .episodes import answer_json
from .errors import HttpError, store_unavailable
from .schemas.common import ErrorBody
from .schemas.episode import EpisodeStep, EpisodeStepResult
from .validation import header_values, parse_body_off_loop

MAX_IN_FLIGHT = 1024  # messages read ahead of their answers: a client that never reads cannot grow the server
# (past it the reader waits, and the socket's own flow control holds the client)


def _error(eid: str | None, exc: HttpError) -> str:
    return EpisodeStepResult(episode_id=eid, status=exc.status, error=ErrorBody(
        code=exc.code, message=exc.message, field=exc.field)).model_dump_json()


async def serve_step_stream(websocket: WebSocket, services: Services) -> None:
    await websocket.accept()
    try:
        check_api_key(services.settings.api_key, header_values(websocket.scope["headers"], b"x-api-key"))
    except HttpError as exc:
        await websocket.send_text(_error(None, exc))
        await websocket.close(4000 + exc.status, exc.code)
        return
    # The reader queues every message as it arrives; the stepper takes all that are waiting as one group and
    # steps it as ``POST /v1/episodes/step`` does (one store read, one actor pass, one commit), so a client that
    # sends its episodes' observations back to back gets them stepped together. A group ends before an episode
    # that is already in it: that episode's next step runs after this one has committed.
    inbox: asyncio.Queue[EpisodeStep | str | None] = asyncio.Queue(MAX_IN_FLIGHT)

    async def reader() -> None:
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                raw = message.get("text")
                raw = raw.encode() if raw is not None else message.get("bytes") or b""
                try:
                    await inbox.put(await parse_body_off_loop(EpisodeStep, raw))
                except HttpError as exc:
                    await inbox.put(_error(None, exc))
        finally:
            await inbox.put(None)

    reading = asyncio.create_task(reader())
    try:
        item = await inbox.get()
        while item is not None:
            if isinstance(item, str):  # a message that did not parse: its error, in its place
                await websocket.send_text(item)
                item = await inbox.get()
                continue
            group, seen = [item], {item.episode_id}
            item = None
            while not inbox.empty():
                item = inbox.get_nowait()
                if not isinstance(item, EpisodeStep) or item.episode_id in seen:
                    break
                group.append(item)
                seen.add(item.episode_id)
                item = None
            for answer in await _step_group(services, group):
                await websocket.send_text(answer)
            if item is None:
                item = await inbox.get()
    except (WebSocketDisconnect, RuntimeError):  # the client went away while answers were being sent
        pass
    finally:
        reading.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await reading


async def _step_group(services: Services, group: list[EpisodeStep]) -> list[str]:
    try:
        # a message's expected_step is its sequence number: a message sent again after a lost answer (or a
        # reconnect) replays that step's stored answer, as the routes do (service.idempotency)
        results = await services.episodes.step_many([(s.episode_id, s.observation) for s in group],
                                                    ["observation"] * len(group), [s.expected_step for s in group])
    except services.store.errors as exc:
        failed = store_unavailable(services.store.location, f"the step stream: {exc}")  # as the routes answer
        return [_error(s.episode_id, failed) for s in group]
    return [answer_json(r).decode() for r in results]
