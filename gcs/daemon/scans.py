"""Gathering the fleet's bearing scans by scan time on the fleet clock.

BEARING_REPORTs are put back together per source and scan_seq by
:class:`gcs.link.codec.ScanAssembler`; each assembled scan's ``time_usec`` (the sensor's OWN
vehicle clock) is mapped onto the fleet clock (:class:`gcs.daemon.clock.FleetClock`) and the scan
is filed in the open bucket whose time is within ``tol_s`` (default 0.3 dt) of it, else in a new
bucket: scans of one instant group together whatever their vehicles' boot offsets and drift.
A bucket is ready for a pipeline step when every online vehicle (at start-up: every mission UAV,
for ``timeout_s`` after the first discovery) has delivered its scan for it, when ``timeout_s``
(wall) has passed since its first report arrived, or when a newer bucket is already ready (steps
run in time order). A late scan joins its bucket while that bucket is still open; once its step
has run, reports dated at or before it are dropped (``late_scan``); reports of systems the
registry does not know are dropped (``unknown_sensor``).

Each BEARING_REPORT is checked before it reaches the assembler (:meth:`ScanGatherer.check`):
``invalid_value`` for a non-finite field, an azimuth outside [0, 2pi), an elevation outside
[-pi/2, pi/2], a standard deviation <= 0 or > pi, or an index >= a non-zero count; ``stale`` for a
scan time not after the last step run; ``future`` for a scan time more than the registry's
``future_s`` (a step) past the fleet's consensus clock (or, for a vehicle not synchronised yet,
past its own clock); ``unsynced`` for a vehicle whose clock is not mapped yet.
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

# the assembler's refusals (gcs.link.codec.Offered) as the daemon counts them
ASSEMBLER_REASONS = {
    "duplicate": "duplicate",
    "late": "stale",
    "inconsistent": "invalid_value",
    "bad_index": "invalid_value",
}

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi


@dataclass
class Bucket:
    """All scans of one instant (``time_s`` on the fleet clock: its first scan's mapped time)."""

    time_s: float
    first_rx: float  # wall time of its first report
    last_rx: float  # wall time of the report that completed its newest scan
    scans: dict[int, AssembledScan] = field(default_factory=dict)  # by mission UAV index
    fleet_time_s: dict[int, float] = field(default_factory=dict)  # each scan's mapped time
    # set by ScanGatherer.ready: every vehicle the step waited for had delivered its scan
    covered: bool = False

    @property
    def complete(self) -> bool:
        """Covered, and every scan whole (no partial scan let out by the assembler)."""
        return self.covered and all(sc.complete for sc in self.scans.values())

    @property
    def time_usec(self) -> int:
        return int(round(self.time_s * 1e6))


class ScanGatherer:
    """Scans of the whole fleet, grouped by scan time."""

    def __init__(
        self,
        registry: VehicleRegistry,
        timeout_s: float = 0.5,
        assembler_timeout_s: float = 0.3,
        tol_s: float | None = None,
    ) -> None:
        self.registry = registry
        self.timeout_s = float(timeout_s)
        self.tol_s = float(registry.clock.tol_s if tol_s is None else tol_s)
        self.assembler = ScanAssembler(timeout_s=assembler_timeout_s, max_open=4)
        self.buckets: dict[int, Bucket] = {}
        self._next_id = 0
        self.last_step_s: float | None = None  # fleet-clock time of the last step run
        self.counters: Counter[str] = Counter()
        registry.reset_listeners.append(self.assembler.forget)  # a reboot restarts scan_seq

    def _closed(self, f: float) -> bool:
        return self.last_step_s is not None and f <= self.last_step_s + self.tol_s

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
        tau = int(msg.time_usec) * 1e-6
        clock = self.registry.clock
        sysid = int(msg.get_srcSystem())
        if clock.is_future(sysid, tau, now):
            return "future"
        f = clock.to_fleet(sysid, tau)
        if f is None:
            # the scan's own stamp is a reading of its vehicle's clock too
            r = clock.observe(sysid, tau, now)
            if r == "reset":
                self.registry.clock_reset(sysid)
            elif r is not None:
                return r
            f = clock.to_fleet(sysid, tau)
            if f is None:
                return "unsynced"
        if self._closed(f):
            self.counters["late_scan"] += 1
            return "stale"
        return None

    def add(self, msg: MAVLinkMessage, now: float) -> str | None:
        """Feed one BEARING_REPORT; returns the reason it was refused (None: taken)."""
        reason = self.check(msg, now)
        if reason is not None:
            return reason
        offered = self.assembler.offer(msg, now)
        for scan in offered.scans:
            self._file(scan, now)
        return None if offered.refused is None else ASSEMBLER_REASONS[offered.refused]

    def poll(self, now: float) -> None:
        """Let timed-out partial scans out of the assembler."""
        for scan in self.assembler.poll(now):
            self._file(scan, now)

    def _file(self, scan: AssembledScan, now: float) -> None:
        v = self.registry.by_sysid.get(scan.sysid)
        if v is None:
            self.counters["unknown_sensor"] += 1
            return
        f = self.registry.clock.to_fleet(scan.sysid, scan.time_usec * 1e-6)
        if f is None:
            self.counters["unsynced_scan"] += 1
            return
        if self._closed(f):
            self.counters["late_scan"] += 1
            return
        if not scan.complete:
            self.counters["partial_scan"] += 1
        b = None
        for cand in self.buckets.values():
            if abs(cand.time_s - f) <= self.tol_s:
                b = cand
                break
        if b is None:
            b = Bucket(f, now, now)
            self.buckets[self._next_id] = b
            self._next_id += 1
        if v.index in b.scans:
            self.counters["duplicate_scan"] += 1
            return
        b.scans[v.index] = scan
        b.fleet_time_s[v.index] = f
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

    def covers(self, b: Bucket, now: float) -> bool:
        """Every vehicle a step waits for now (:meth:`expected`) has its scan in ``b``."""
        return self.expected(now).issubset(b.scans)

    def ready(self, now: float) -> Bucket | None:
        """Pop the oldest bucket that may be stepped now (None: wait); its ``covered`` says
        whether it held the scan of every vehicle waited for."""
        if not self.buckets:
            return None
        keys = sorted(self.buckets, key=lambda k: self.buckets[k].time_s)
        oldest = self.buckets[keys[0]]
        covered = self.covers(oldest, now)
        go = (
            covered
            or now - oldest.first_rx >= self.timeout_s
            or any(self.covers(self.buckets[k], now) for k in keys[1:])
        )
        if not go:
            return None
        del self.buckets[keys[0]]
        if oldest.fleet_time_s:  # the median of its scans' mapped times (robust to one)
            vals = sorted(oldest.fleet_time_s.values())
            mid = len(vals) // 2
            oldest.time_s = vals[mid] if len(vals) % 2 else 0.5 * (vals[mid - 1] + vals[mid])
        oldest.covered = covered
        if not covered:
            self.counters["incomplete_step"] += 1
        self.last_step_s = oldest.time_s
        # buckets that now fall within the closed step's tolerance are late
        for k in [k for k, b in self.buckets.items() if self._closed(b.time_s)]:
            self.counters["late_scan"] += len(self.buckets[k].scans)
            del self.buckets[k]
        return oldest
