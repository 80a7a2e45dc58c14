"""A least-recently-used cache bounded by the bytes its entries declare (the costmap grids each worker keeps)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Generic, TypeVar

T = TypeVar("T")


class ByteBoundedCache(Generic[T]):
    """Least recently used entries out once the entries' declared sizes pass ``budget`` bytes (the newest entry is
    always kept, whatever its size)."""

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self._items: OrderedDict[str, tuple[T, int]] = OrderedDict()
        self.nbytes = 0
        # the event loop and a batch thread may both use one cache: a get between another thread's eviction and
        # its own move_to_end would raise KeyError
        self._lock = threading.Lock()

    def get(self, key: str) -> T | None:
        with self._lock:
            hit = self._items.get(key)
            if hit is None:
                return None
            self._items.move_to_end(key)
            return hit[0]

    def put(self, key: str, value: T, nbytes: int) -> None:
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.nbytes -= old[1]
            self._items[key] = (value, nbytes)
            self.nbytes += nbytes
            while self.nbytes > self.budget and len(self._items) > 1:
                _, (_, size) = self._items.popitem(last=False)
                self.nbytes -= size

    def __len__(self) -> int:
        return len(self._items)
