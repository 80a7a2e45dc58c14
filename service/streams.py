"""``/v1/episodes/stream``: one WebSocket for a group of served episodes, one message per observation and one per
action, in order.

A client that simulates many episodes sends each observation as ``{"episode_id", "observation"}`` (the body of
``POST /v1/episodes/{id}/step`` with the id added) and gets back one ``EpisodeStepResult`` per message, in the
order sent: ``{"episode_id", "status": 200, "step": {...}}`` or the entry's error with its HTTP status (404, 409,
422). No connection set-up, headers or HTTP parsing per step, and every message that arrives while the previous
ones are in the model joins the same micro-batch as HTTP steps do (``Episodes.step``, committed before its answer
is sent). Steps of one episode run in the order sent, each after the one before it has committed; different
episodes' steps run concurrently.

The API key, when the server has one, goes in the handshake's ``X-API-Key`` header. A refused handshake is
accepted, answered with the error message and closed with code 4000 + the HTTP status (4401 missing, 4403 wrong):
browsers cannot read an HTTP status from a refused WebSocket.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from fastapi import WebSocket, WebSocketDisconnect

from .core import Services
from .deps import check_api_key
from .errors import HttpError
from .schemas.common import ErrorBody
from .schemas.episode import EpisodeStep, EpisodeStepResult
from .validation import header_values, parse_body

MAX_IN_FLIGHT = 1024  # messages read ahead of their answers: a client that never reads cannot grow the server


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
    outbox: asyncio.Queue[asyncio.Task[str] | None] = asyncio.Queue(MAX_IN_FLIGHT)
    last: dict[str, asyncio.Task[str]] = {}  # each episode's latest step: the next one waits for it

    async def one(req: EpisodeStep, before: asyncio.Task[str] | None) -> str:
        if before is not None:
            await asyncio.wait([before])
        try:
            step = await services.episodes.step(req.episode_id, req.observation)
        except HttpError as exc:
            return _error(req.episode_id, exc)
        except services.store.errors as exc:
            logging.getLogger("service").error("store error on the step stream: %s", exc)
            return _error(req.episode_id, HttpError(503, "store_unavailable", f"the store {services.store.location} "
                                                    f"cannot be used ({exc})"))
        return EpisodeStepResult(episode_id=req.episode_id, status=200, step=step).model_dump_json()

    async def parsed_error(text: str) -> str:
        return text

    async def writer() -> None:
        while (task := await outbox.get()) is not None:
            await websocket.send_text(await task)

    sending = asyncio.create_task(writer())
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            raw = message.get("text")
            raw = raw.encode() if raw is not None else message.get("bytes") or b""
            try:
                req = parse_body(EpisodeStep, raw)
            except HttpError as exc:
                await outbox.put(asyncio.create_task(parsed_error(_error(None, exc))))
                continue
            task = asyncio.create_task(one(req, last.get(req.episode_id)))
            last[req.episode_id] = task
            task.add_done_callback(lambda t, eid=req.episode_id: last.pop(eid) if last.get(eid) is t else None)
            await outbox.put(task)
            if sending.done():  # the client went away while answers were being sent
                break
    except WebSocketDisconnect:
        pass
    finally:
        with contextlib.suppress(asyncio.QueueFull):
            outbox.put_nowait(None)
        if not sending.done():
            # answers already computed still go out when the client only closed its side; then the writer ends
            with contextlib.suppress(Exception):
                await asyncio.wait_for(sending, timeout=5)
        sending.cancel()
