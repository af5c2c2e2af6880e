"""Python's garbage collector kept off the report-to-setpoint path (issue 16).

CPython collects its young generation after every 700 net container allocations and, now and
then, the older ones: a generation-1 pass costs about a millisecond in the daemon and a full
(generation-2) pass over the ~140,000 objects the imports leave (numpy, numba, pymavlink, the
dialect) tens of milliseconds, whichever message or pipeline stage happens to allocate then.
:class:`IdleCollector` moves that work to where nothing waits for it:

* :meth:`~IdleCollector.start` (the daemon's ``run``, after start-up): one full collection, then
  :func:`gc.freeze` (the start-up objects go to the permanent generation, never scanned again)
  and :func:`gc.disable` (no automatic collection);
* :meth:`~IdleCollector.after_step` (after a step's setpoints left, its log row, checkpoint and
  listeners done): the young generation every step, generation 1 every ``gen1_every`` steps and
  a full collection (of what is not frozen) every ``gen2_every`` steps;
* :meth:`~IdleCollector.idle` (every loop turn without a step): when no step has run for
  ``idle_s`` (no vehicles, a lost fleet), a young collection once the allocation count passes
  ``idle_count``, so memory stays bounded without steps;
* :meth:`~IdleCollector.stop` (the daemon closing): automatic collection back as it was.

Nothing is freed later than a step period (cycles only; reference counting frees the rest at
once), and no collection runs between a step's last report and its setpoints unless the
allocation count passes ``panic_count`` (a young pass in the next turn, a flood's safety
valve). Collections run and their time are counted (``counters``) for the daemon's
``counters()["gc"]``. The figures the policy bought are measured by ``bench/daemon_latency.py``
(``--gc auto`` flies without it).
"""

from __future__ import annotations

import gc
import logging
import time

log = logging.getLogger(__name__)


class IdleCollector:
    """The daemon's garbage-collection policy (see module docs); inactive until :meth:`start`."""

    def __init__(
        self,
        gen1_every: int = 10,
        gen2_every: int = 100,
        idle_count: int = 5000,
        panic_count: int = 200_000,
        idle_s: float = 1.0,
    ) -> None:
        self.gen1_every = max(1, int(gen1_every))
        self.gen2_every = max(1, int(gen2_every))
        self.idle_count = int(idle_count)
        self.panic_count = int(panic_count)
        self.idle_s = float(idle_s)
        self.last_step = -float("inf")
        self.active = False
        self.steps = 0
        self.counters: dict[str, float] = {}  # collections by generation, ms spent
        self._was_enabled = True

    def start(self) -> None:
        """Collect everything of start-up once, freeze it, and turn automatic collection off."""
        if self.active:
            return
        self._was_enabled = gc.isenabled()
        t0 = time.perf_counter()
        gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True
        self.counters["frozen_objects"] = float(gc.get_freeze_count())
        self.counters["start_ms"] = (time.perf_counter() - t0) * 1e3
        log.debug("gc: %d start-up objects frozen, automatic collection off", gc.get_freeze_count())

    def _collect(self, generation: int) -> None:
        t0 = time.perf_counter()
        gc.collect(generation)
        key = f"gen{generation}"
        self.counters[key] = self.counters.get(key, 0.0) + 1.0
        self.counters["ms"] = self.counters.get("ms", 0.0) + (time.perf_counter() - t0) * 1e3

    def after_step(self, now: float) -> None:
        """A step is done at ground time ``now`` (s; its setpoints out): collect now, while the
        next reports are away."""
        if not self.active:
            return
        self.steps += 1
        self.last_step = now
        if self.steps % self.gen2_every == 0:
            self._collect(2)
        elif self.steps % self.gen1_every == 0:
            self._collect(1)
        else:
            self._collect(0)

    def idle(self, now: float) -> None:
        """A loop turn at ground time ``now`` (s): a young collection only when no step has run
        for ``idle_s`` and ``idle_count`` allocations have piled up (steps are not coming), or
        past ``panic_count`` allocations (a flood between steps)."""
        if not self.active:
            return
        n = gc.get_count()[0]
        if n >= self.panic_count:
            self.counters["panic"] = self.counters.get("panic", 0.0) + 1.0
            self._collect(0)
        elif n >= self.idle_count and now - self.last_step >= self.idle_s:
            self._collect(0)

    def stop(self) -> None:
        """Automatic collection back as it was before :meth:`start`, the frozen objects back in
        the oldest generation (a daemon run inside a longer process leaves nothing behind)."""
        if not self.active:
            return
        self.active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()


__all__ = ["IdleCollector"]
