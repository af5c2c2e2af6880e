"""Gathering the fleet's bearing scans by scan time (the vehicles' clock).

BEARING_REPORTs are put back together per source and scan_seq by
:class:`gcs.link.codec.ScanAssembler`; each assembled scan is then filed under its
``time_usec``. A time's bucket is ready for a pipeline step when every online vehicle (at start-up:
every mission UAV, for ``timeout_s`` after the first discovery) has delivered its scan for that
time, when ``timeout_s`` (wall) has passed since its first report
arrived, or when a newer bucket is already ready (steps run in time order). Reports older than
the last step run are dropped (``late_scan``); reports of systems the registry does not know are
dropped (``unknown_sensor``).

Each BEARING_REPORT is checked before it reaches the assembler (:meth:`ScanGatherer.check`):
``invalid_value`` for a non-finite field, an azimuth outside [0, 2pi), an elevation outside
[-pi/2, pi/2], a standard deviation <= 0 or > pi, or an index >= a non-zero count; ``stale`` for a
scan time not after the last step run; ``future`` for a scan time more than the registry's
``future_s`` ahead of both the sensor's own telemetry and the fleet's clock (a vehicle back from
a silence may send a scan before its first position since).
What the assembler then refuses is ``duplicate`` (the same detection again) or ``stale`` (a
detection of a scan already emitted) or ``invalid_value`` (count or time differing from the
scan's first report).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from gcs.daemon.vehicles import VehicleRegistry
from gcs.link.codec import AssembledScan, ScanAssembler

MAVLinkMessage = Any

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi


@dataclass
class Bucket:
    """All scans of one scan time."""

    time_usec: int
    first_rx: float  # wall time of its first report
    last_rx: float  # wall time of the report that completed its newest scan
    scans: dict[int, AssembledScan] = field(default_factory=dict)  # by mission UAV index

    @property
    def time_s(self) -> float:
        return self.time_usec * 1e-6


class ScanGatherer:
    """Scans of the whole fleet, grouped by scan time."""

    def __init__(
        self, registry: VehicleRegistry, timeout_s: float = 0.5, assembler_timeout_s: float = 0.3
    ) -> None:
        self.registry = registry
        self.timeout_s = float(timeout_s)
        self.assembler = ScanAssembler(timeout_s=assembler_timeout_s, max_open=4)
        self.buckets: dict[int, Bucket] = {}
        self.last_step_usec: int | None = None
        self.counters: Counter[str] = Counter()

    def check(self, msg: MAVLinkMessage, now: float) -> str | None:
        """Why the BEARING_REPORT ``msg`` of a discovered vehicle is refused (None: it is fine)."""
        az, el = float(msg.azimuth), float(msg.elevation)
        saz, sel = float(msg.azimuth_std), float(msg.elevation_std)
        count, index = int(msg.count), int(msg.index)
        if count > 0 and not (
            math.isfinite(az)
            and math.isfinite(el)
            and math.isfinite(saz)
            and math.isfinite(sel)
            and 0.0 <= az < _TWO_PI
            and -_HALF_PI <= el <= _HALF_PI
            and 0.0 < saz <= math.pi
            and 0.0 < sel <= math.pi
            and index < count
        ):
            return "invalid_value"
        t_usec = int(msg.time_usec)
        if self.last_step_usec is not None and t_usec <= self.last_step_usec:
            self.counters["late_scan"] += 1
            return "stale"
        reg = self.registry
        v = reg.by_sysid.get(int(msg.get_srcSystem()))
        # the newer of the sensor's own telemetry and the fleet's clock: a vehicle back from a
        # silence may send its first scan before its first position, dated by the fleet's time
        own = v.samples[-1].time_s if v is not None and v.samples else None
        fleet = reg.fleet_clock_s(now)
        known = [x for x in (own, fleet) if x is not None]
        if known and t_usec * 1e-6 > max(known) + reg.future_s:
            return "future"
        return None

    def add(self, msg: MAVLinkMessage, now: float) -> str | None:
        """Feed one BEARING_REPORT; returns the reason it was refused (None: taken)."""
        reason = self.check(msg, now)
        if reason is not None:
            return reason
        a = self.assembler.counters
        before = (a["duplicate"], a["late"], a["inconsistent"], a["bad_index"])
        for scan in self.assembler.add(msg, now):
            self._file(scan, now)
        after = (a["duplicate"], a["late"], a["inconsistent"], a["bad_index"])
        if after[0] > before[0]:
            return "duplicate"
        if after[1] > before[1]:
            return "stale"
        if after[2] > before[2] or after[3] > before[3]:
            return "invalid_value"
        return None

    def poll(self, now: float) -> None:
        """Let timed-out partial scans out of the assembler."""
        for scan in self.assembler.poll(now):
            self._file(scan, now)

    def _file(self, scan: AssembledScan, now: float) -> None:
        v = self.registry.by_sysid.get(scan.sysid)
        if v is None:
            self.counters["unknown_sensor"] += 1
            return
        if self.last_step_usec is not None and scan.time_usec <= self.last_step_usec:
            self.counters["late_scan"] += 1
            return
        if not scan.complete:
            self.counters["partial_scan"] += 1
        b = self.buckets.get(scan.time_usec)
        if b is None:
            b = Bucket(scan.time_usec, now, now)
            self.buckets[scan.time_usec] = b
        if v.index in b.scans:
            self.counters["duplicate_scan"] += 1
            return
        b.scans[v.index] = scan
        b.last_rx = now

    def expected(self, now: float) -> set[int]:
        """Mission UAV indices whose scans a step waits for: the online vehicles and, for
        ``timeout_s`` after the first vehicle was discovered, every mission UAV (so that the first
        step does not go out before the whole fleet has been heard)."""
        need = {v.index for v in self.registry.online(now)}
        first = self.registry.first_discovery_wall
        if first is not None and now - first < self.timeout_s:
            need |= set(range(self.registry.mission.n_uavs))
        return need

    def _complete(self, b: Bucket, now: float) -> bool:
        return self.expected(now).issubset(b.scans)

    def ready(self, now: float) -> Bucket | None:
        """Pop the oldest bucket that may be stepped now (None: wait)."""
        if not self.buckets:
            return None
        times = sorted(self.buckets)
        oldest = self.buckets[times[0]]
        go = (
            self._complete(oldest, now)
            or now - oldest.first_rx >= self.timeout_s
            or any(self._complete(self.buckets[t], now) for t in times[1:])
        )
        if not go:
            return None
        del self.buckets[times[0]]
        if not self._complete(oldest, now):
            self.counters["incomplete_step"] += 1
        self.last_step_usec = oldest.time_usec
        return oldest
