"""``service.batching.MicroBatcher``: batches of concurrent items, errors, the no-wait mode, gathering."""

from __future__ import annotations

import pytest


def test_micro_batcher_collects_concurrent_items_and_propagates_errors() -> None:
    import asyncio

    from service.batching import MicroBatcher

    sizes: list[int] = []

    def double(items: list[int]) -> list[int]:
        if -1 in items:
            raise ValueError("bad item")
        return [2 * i for i in items]

    async def run(enabled: bool) -> list[int]:
        b = MicroBatcher("t", double, max_size=8, max_wait_ms=20, enabled=enabled,
                         on_batch=lambda _, n: sizes.append(n))
        await b.start()
        try:
            out = await asyncio.gather(*[b.submit(i) for i in range(10)])
            with pytest.raises(ValueError, match="bad item"):
                await b.submit(-1)
            assert await b.submit(5) == 10  # the batcher lives on after an error
            return list(out)
        finally:
            await b.stop()

    assert asyncio.run(run(True)) == [2 * i for i in range(10)]
    assert max(sizes) == 8  # batched up to max_size
    sizes.clear()
    assert asyncio.run(run(False)) == [2 * i for i in range(10)]
    assert set(sizes) == {1}  # switched off: one at a time


def test_micro_batcher_without_a_wait_batches_one_loop_iteration() -> None:
    import asyncio

    from service.batching import MicroBatcher

    sizes: list[int] = []

    async def run() -> None:
        for inline in (True, False):
            b = MicroBatcher("t", lambda items: [2 * i for i in items], max_size=8, max_wait_ms=0, inline=inline,
                             on_batch=lambda _, n: sizes.append(n))
            await b.start()
            assert await asyncio.gather(*[b.submit(i) for i in range(10)]) == [2 * i for i in range(10)]
            assert await b.submit(3) == 6  # alone: runs at once, no timer
            await b.stop()

    asyncio.run(run())
    assert sizes == [8, 2, 1] * 2


def test_micro_batcher_gathers_the_clients_it_answered() -> None:
    """After a batch the batcher waits (up to ``gather_ms``) for the clients it answered, so a closed loop of
    clients that come back at different moments still forms whole batches; a lone client is not kept waiting."""
    import asyncio
    import time as clock

    from service.batching import MicroBatcher

    def slow(items: list[int]) -> list[int]:
        clock.sleep(0.005)
        return [2 * i for i in items]

    async def closed_loop(gather_ms: float) -> list[int]:
        sizes: list[int] = []
        b = MicroBatcher("t", slow, max_size=8, max_wait_ms=0, gather_ms=gather_ms,
                         on_batch=lambda _, n: sizes.append(n))
        await b.start()

        async def client(k: int) -> None:
            for _ in range(3):
                assert await b.submit(k) == 2 * k
                await asyncio.sleep(0.002 * k)  # the clients come back one after another

        await asyncio.gather(*[client(k) for k in range(4)])
        await b.stop()
        return sizes

    async def lone() -> bool:
        b = MicroBatcher("t", slow, max_size=8, max_wait_ms=0, gather_ms=10_000)
        await b.start()
        await b.submit(1)
        nxt = asyncio.ensure_future(b.submit(2))
        await asyncio.sleep(0)
        started = b._running  # the one client it answered is back: no wait
        assert await nxt == 4
        await b.stop()
        return started

    assert asyncio.run(closed_loop(1000.0)) == [4, 4, 4]
    assert min(asyncio.run(closed_loop(0.0))) < 4
    assert asyncio.run(lone())


def test_the_batch_thread_is_set_up_before_its_first_batch() -> None:
    """A batch thread gets ``thread_setup`` (the service sets torch's thread count there: a new thread does not
    inherit it, and its OpenMP threads spun on every core) once, in that same thread, before it runs a batch."""
    import asyncio
    import threading

    from service.batching import MicroBatcher

    setups: list[str] = []

    async def run() -> list[str]:
        b = MicroBatcher("t", lambda items: [threading.current_thread().name for _ in items], max_size=4,
                         max_wait_ms=0, thread_setup=lambda: setups.append(threading.current_thread().name))
        await b.start()
        names = [await b.submit(k) for k in range(3)]
        await b.stop()
        return names

    names = asyncio.run(run())
    assert setups == names[:1] and set(names) == {setups[0]} and setups[0] != threading.current_thread().name
