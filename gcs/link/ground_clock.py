"""The ground station's clock: one time base for the daemon's decisions and its tlog's stamps.

The daemon decides everything (scan timeouts, lost links, TIMESYNC rounds, resends, the fleet
clock of :mod:`gcs.daemon.clock`) on *ground time* g, in seconds. It reads it once per turn of
its loop (:meth:`GroundClock.tick`, called by :meth:`gcs.link.Link.recv` right after the socket
is ready) and then uses that one held value (:meth:`GroundClock.now`) for every frame of the
turn and for everything the turn sends. The tlog stamp of each frame in and out
(:mod:`gcs.link.connection`) is that same held ground time plus a fixed offset to UNIX time
(:attr:`GroundClock.unix_offset_us`, measured once at start), so a tlog holds the ground time
of every turn that heard or said something, to the microsecond.

:class:`LiveClock` is ``time.perf_counter()`` (the system's monotonic clock, shared by the
processes of one machine, so a restarted daemon resumes on the same base) on the tlog's 4 us
grid (a pymavlink tlog stamp keeps its low 2 bits for the link number), strictly increasing from
turn to turn. :class:`ReplayClock` is set from the stamps of a recorded tlog
(:mod:`gcs.tools.replay`): the daemon replayed on it sees the recorded ground times exactly.

The TIMESYNC requests the daemon broadcasts carry the ground time in ns (``ts1``), so the
offset between a tlog's stamps and the recorded ground time can be read back from the tlog
itself (:func:`offset_from_request`).
"""

from __future__ import annotations

import time
from typing import Protocol

GRID_US = 4  # tlog stamps: microseconds with the low 2 bits for the link number (0)


def _grid(us: int) -> int:
    return (int(us) // GRID_US) * GRID_US


def to_s(us: int) -> float:
    """Ground time (s) of ground microseconds ``us`` (one formula everywhere: exact replays)."""
    return us * 1.0e-6


class GroundClock(Protocol):
    """What the daemon and its link need of a ground clock (see module docs)."""

    unix_offset_us: int

    def tick(self) -> float:
        """Start a turn: read the clock, hold the reading and return it (s)."""
        ...

    def now(self) -> float:
        """The held ground time of the current turn (s)."""
        ...

    def read(self) -> float:
        """A fresh reading (s), for measuring durations; not held."""
        ...

    def stamp_us(self) -> int:
        """The held ground time as a tlog stamp: UNIX microseconds."""
        ...


class LiveClock:
    """``time.perf_counter()`` on the tlog grid; see the module docs."""

    def __init__(self) -> None:
        self.unix_offset_us = _grid(round((time.time() - time.perf_counter()) * 1e6))
        self._held_us = self._read_us()

    @staticmethod
    def _read_us() -> int:
        return _grid(int(time.perf_counter() * 1e6))

    def tick(self) -> float:
        self._held_us = max(self._read_us(), self._held_us + GRID_US)
        return to_s(self._held_us)

    def now(self) -> float:
        return to_s(self._held_us)

    def read(self) -> float:
        return to_s(max(self._read_us(), self._held_us))

    def stamp_us(self) -> int:
        return self._held_us + self.unix_offset_us


class ReplayClock:
    """Ground time set from a recorded tlog's stamps (``unix_offset_us``: see
    :func:`offset_from_request`)."""

    def __init__(self, unix_offset_us: int = 0) -> None:
        self.unix_offset_us = int(unix_offset_us)
        self._held_us = 0

    def set_stamp(self, stamp_us: int) -> float:
        """Hold the ground time of tlog stamp ``stamp_us``; returns it (s)."""
        self._held_us = int(stamp_us) - self.unix_offset_us
        return to_s(self._held_us)

    def tick(self) -> float:
        return to_s(self._held_us)

    def now(self) -> float:
        return to_s(self._held_us)

    def read(self) -> float:
        return to_s(self._held_us)

    def stamp_us(self) -> int:
        return self._held_us + self.unix_offset_us


def offset_from_request(stamp_us: int, ts1_ns: int) -> int:
    """The tlog-stamp-to-ground offset (us) a recorded TIMESYNC request of the daemon shows:
    its stamp minus the ground time it carries in ``ts1``."""
    return int(stamp_us) - int(ts1_ns) // 1000


__all__ = [
    "GRID_US",
    "GroundClock",
    "LiveClock",
    "ReplayClock",
    "offset_from_request",
    "to_s",
]
