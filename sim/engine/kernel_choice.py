"""Which step kernel a batch runs, chosen by measured time rather than by batch size alone.

The parallel kernel splits the batch over numba's threads; on an idle machine it is the faster one from a few dozen
episodes on. On a loaded one (other processes on the cores: a test run, a second trainer) its threads wait for each
other at every step, and it ran 5-8x slower than the serial kernel (64 envs: 4.4-7.9k env-steps/s against 38-42k).
Both kernels give the same bits (tests/test_engine.py), so the engine may switch between them at any step:
``KernelChoice`` times a few calls of each every ``PERIOD`` steps and runs the faster one in between.
"""

from __future__ import annotations

import os
import statistics

# Below this batch size the serial kernel always wins: thread start-up costs more than the episodes.
PARALLEL_MIN_BATCH = int(os.environ.get("DRP_PARALLEL_MIN_BATCH", "32"))
TRIALS = 3  # calls of each kernel per comparison (after one call each that is not counted: a cold cache)
PERIOD = 500  # steps between comparisons while the parallel kernel wins: the load changes over seconds
# While the serial kernel wins, each comparison comes twice as late, up to this: under load a parallel call can
# take a hundred serial ones, and comparing every 500 steps kept a loaded 64-env batch at a fifth of serial speed.
MAX_PERIOD = 64_000


class KernelChoice:
    def __init__(self, batch_size: int) -> None:
        self.compare = batch_size >= PARALLEL_MIN_BATCH
        self.parallel = self.compare  # the choice between comparisons
        self.period = PERIOD
        self._calls = 0  # steps since the current comparison began
        self._times: dict[bool, list[float]] = {True: [], False: []}

    def next(self) -> bool:
        """True: run this step on the parallel kernel."""
        if not self.compare:
            return False
        if self._calls < 2 * (TRIALS + 1):
            return self._calls % 2 == 0  # parallel, serial, parallel, ...
        return self.parallel

    def took(self, parallel: bool, seconds: float) -> None:
        """The time the step ``next`` chose took."""
        if not self.compare:
            return
        phase = self._calls
        self._calls += 1
        if 2 <= phase < 2 * (TRIALS + 1):  # the first call of each is not counted
            self._times[parallel].append(seconds)
        if phase == 2 * (TRIALS + 1) - 1:
            self.parallel = statistics.median(self._times[True]) <= statistics.median(self._times[False])
            self.period = PERIOD if self.parallel else min(2 * self.period, MAX_PERIOD)
            self._times = {True: [], False: []}
        if self._calls >= self.period:
            self._calls = 0
