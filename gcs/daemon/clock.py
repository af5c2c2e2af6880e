"""Each vehicle's own clock mapped onto one fleet clock, and the consensus that dates reports.

Every autopilot stamps its messages with its own boot clock (``time_boot_ms``, ``time_usec``):
clocks that started minutes or hours apart and drift by tens of ppm. :class:`FleetClock` maps
each vehicle's boot time tau onto the **fleet clock** F (seconds, on the ground station's
monotonic clock as far as the vehicles' rate allows) by a per-vehicle offset,
``F = tau - delta_v``, estimated continuously:

* **TIMESYNC** (ArduPilot, PX4 and the emulator answer it): the daemon broadcasts a request
  (``tc1 = 0``, ``ts1`` = its clock in ns) every ``timesync_s`` wall seconds; each reply gives
  the vehicle's clock ``tc1`` at the round's midpoint, so ``o = tau - g_mid`` (the vehicle's
  offset from the ground station's clock) with an error below half the round trip. The replies of
  one round are compared vehicle to vehicle, ``o_v - o_anchor``, which stays exact even when the
  vehicles' clocks do not run at the ground station's rate (an emulator at ``--speedup``, held
  in lockstep); of the last :data:`WINDOW` rounds the half with the shortest round trips is kept
  (outliers: late replies) and a line through them follows the relative drift.
* **Arrival times** (a vehicle that never answers TIMESYNC): ``tau - g_arrival`` of every
  stamped frame is at most the true offset (the link only delays); its upper envelope over the
  last ``arrival_window_s`` wall seconds is the estimate (min-filter on the latency).

The **anchor** (the first vehicle synchronised) fixes F: ``delta_anchor`` is frozen at its offset
from the ground station's clock when it was chosen, so F reads the ground station's monotonic
clock (at real time). When the anchor reboots or is lost another synchronised vehicle takes over
with its current delta (F goes on without a jump); when no vehicle is left to carry F (the whole
fleet restarted: an emulator restart, every autopilot rebooted) the next anchor is chosen so that
F continues from where it was plus the ground station's elapsed time: a **fleet clock reset** is
followed (``events["fleet_clock_reset"]``) and never stalls the steps.

**Consensus now** (:meth:`FleetClock.now`): the median over synchronised vehicles of their newest
accepted stamp mapped to F plus their clock's rate times the wall time since. A report whose
mapped time is more than ``future_s`` (a step) past the consensus is refused as ``future``, with
one vehicle as with many (the one vehicle's own history is then the consensus), so no single
source moves the step clock. A vehicle clock that jumps back by more than ``reorder_s`` is taken
as a reboot only when :data:`RESET_CONFIRM` consecutive stamps agree on the new clock (a single
forged old stamp is ``stale``).

Sync quality (:meth:`FleetClock.status`): ``sync`` is ``"timesync"``-based ``good`` when the kept
round trips are below ``tol_s``, ``poor`` above, ``arrival`` when only arrival times are known and
``none`` before any estimate; a vehicle with stamped traffic and no estimate after
``sync_timeout_s`` is named in the log (warning) once.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

WINDOW = 64  # TIMESYNC rounds kept per vehicle
RESET_CONFIRM = 3  # consecutive stamps on a new (earlier) clock that make a reboot
MAX_RATE = 1.0e4  # the clock rate (vehicle s per wall s) assumed at most, for the consensus


@dataclass(frozen=True)
class SyncChange:
    """A vehicle's clock became unsynchronisable (``synced=False``) or synchronised again."""

    sysid: int
    synced: bool
    why: str


@dataclass
class VehicleClock:
    """One vehicle's boot clock as the ground station hears it (all times in seconds)."""

    sysid: int
    arrivals: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=256))
    # TIMESYNC relative samples: (anchor offset sample time g, o_v - o_anchor, rtt_v + rtt_a)
    rel: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=WINDOW))
    ts: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=WINDOW))
    newest_tau: float | None = None
    newest_g: float = -math.inf
    first_g: float | None = None
    first_tau: float | None = None  # the first stamp taken (its own clock, s): when first heard
    back: list[tuple[float, float]] = field(default_factory=list)  # reboot candidates (tau, g)
    delta: float | None = None  # tau - F
    source: str | None = None  # "timesync" | "arrival"
    warned: bool = False
    resets: int = 0
    system_time: bool = False
    _rel_cache: tuple[int, tuple[float, float, float] | None] | None = None
    _rate_cache: tuple[float, float] | None = None  # (newest arrival g, rate)

    def clear(self) -> None:
        self.arrivals.clear()
        self.rel.clear()
        self.ts.clear()
        self.newest_tau = None
        self.newest_g = -math.inf
        self.first_tau = None
        self._rate_cache = None
        self._rel_cache = None
        self.back = []
        self.delta = None
        self.source = None

    def offset_arrival(self, g_ref: float, window_s: float) -> float | None:
        """Upper envelope of tau - g_arrival over the ``window_s`` up to ``g_ref`` (None: no
        arrival then; the nearest arrival before it if none falls in the window)."""
        best: float | None = None
        for g, tau in reversed(self.arrivals):
            if g > g_ref:
                continue
            if g < g_ref - window_s and best is not None:
                break
            o = tau - g
            best = o if best is None else max(best, o)
        if best is None and self.arrivals:
            g, tau = self.arrivals[0]
            best = tau - g
        return best

    def offset_timesync(self) -> tuple[float, float] | None:
        """(offset tau - g, half the best round trip) of the kept TIMESYNC replies."""
        if not self.ts:
            return None
        rows = sorted(self.ts, key=lambda r: r[2])
        keep = rows[: max(1, len(rows) // 2)]
        newest = max(keep, key=lambda r: r[0])
        return newest[1], 0.5 * keep[0][2]

    def rate(self) -> float:
        """Vehicle clock seconds per ground-station second over the recent arrivals (>= 0;
        re-estimated at most every 0.25 ground s)."""
        if len(self.arrivals) < 2:
            return 1.0
        g_new = self.arrivals[-1][0]
        if self._rate_cache is not None and 0.0 <= g_new - self._rate_cache[0] < 0.25:
            return self._rate_cache[1]
        r = self._rate()
        self._rate_cache = (g_new, r)
        return r

    def _rate(self) -> float:
        g1, t1 = self.arrivals[-1]
        for g0, t0 in self.arrivals:
            if g1 - g0 >= 1.0 or (g0, t0) == self.arrivals[-2]:
                if g1 - g0 <= 0.0:
                    return 1.0
                return float(min(max((t1 - t0) / (g1 - g0), 0.0), MAX_RATE))
        return 1.0

    def relative(self) -> tuple[float, float, float] | None:
        """(o_v - o_anchor now, relative drift, spread) from the TIMESYNC rounds; the spread is
        the median distance (s) of the readings from the estimate.

        Late replies (round trip over twice the median) are dropped; of the rest the densest
        cluster (the most samples within :data:`CLUSTER_S` of one another) is kept, the others
        being outliers (readings taken while the clocks moved); a line through the cluster follows
        the relative drift once it spans :data:`DRIFT_SPAN_S`, else its mean is the estimate."""
        key = id(self.rel[-1]) if self.rel else 0
        key = hash((key, len(self.rel)))
        if self._rel_cache is not None and self._rel_cache[0] == key:
            return self._rel_cache[1]
        out = self._relative()
        self._rel_cache = (key, out)
        return out

    def _relative(self) -> tuple[float, float, float] | None:
        rel = list(self.rel)
        if not rel:
            return None
        late = 2.0 * median([r[2] for r in rel]) + 1e-9  # once, not once per row (np.median's)
        rows = [r for r in rel if r[2] <= late]
        x = np.array([r[0] for r in rows])
        y = np.array([r[1] for r in rows])
        x_now = float(max(r[0] for r in rel))
        counts = np.sum(np.abs(y[:, None] - y[None, :]) <= CLUSTER_S, axis=1)
        best = int(np.argmax(counts))
        keep = np.abs(y - y[best]) <= CLUSTER_S
        xk, yk = x[keep], y[keep]
        est, slope = float(np.mean(yk)), 0.0
        if yk.size >= 6 and float(np.ptp(xk)) >= DRIFT_SPAN_S:
            sl, icpt = line_fit(xk - x_now, yk)
            if abs(sl) <= 0.02:  # per ground second: 1000 ppm of a clock run 20x (an emulator)
                est, slope = icpt, sl
        # quality: median distance of all (timely) readings from the estimate
        spread = median(np.abs(y - (est + slope * (x - x_now))).tolist())
        return est, slope, spread


def line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(slope, intercept) of the least-squares line through (x, y), closed form about the mean
    of x: ``np.polyfit(x, y, 1)``'s line without its SVD (within 1e-12 of it, relative;
    tests/test_loop_latency.py). Needs two distinct x."""
    xm = float(np.mean(x))
    ym = float(np.mean(y))
    dx = x - xm
    sl = float(dx @ (y - ym)) / float(dx @ dx)
    return sl, ym - sl * xm


def median(vals: list[float]) -> float:
    """``float(np.median(vals))`` of a short list, without numpy's per-call cost (called for
    every stamped message; the same value: the middle one, or the two middle ones' sum / 2)."""
    if any(v != v for v in vals):
        return math.nan  # as numpy: a NaN makes the median NaN
    s = sorted(vals)
    n = len(s)
    mid = n // 2
    return float(s[mid]) if n % 2 else float((s[mid - 1] + s[mid]) / 2.0)


FRESH_S = 2.0  # a vehicle stamped within this (ground s) counts for the consensus first
CLUSTER_S = 0.03  # TIMESYNC offsets within this of one another agree (s)
DRIFT_SPAN_S = 5.0  # ground seconds of rounds needed before a drift is fitted


class FleetClock:
    """The vehicles' clocks mapped onto one fleet clock (see module docs)."""

    def __init__(
        self,
        dt_s: float,
        future_s: float | None = None,
        reorder_s: float = 10.0,
        tol_s: float | None = None,
        arrival_window_s: float = 10.0,
        sync_timeout_s: float = 5.0,
        timesync_s: float = 0.25,
    ) -> None:
        self.dt_s = float(dt_s)
        self.future_s = float(dt_s if future_s is None else future_s)
        self.reorder_s = float(reorder_s)
        self.tol_s = float(0.3 * dt_s if tol_s is None else tol_s)
        self.arrival_window_s = float(arrival_window_s)
        self.sync_timeout_s = float(sync_timeout_s)
        self.timesync_s = float(timesync_s)
        self.clocks: dict[int, VehicleClock] = {}
        self.anchor: int | None = None
        self.anchor_delta = 0.0
        self.last_f: float | None = None  # newest consensus seen (for a fleet reset)
        self.last_f_g = 0.0
        self.events: dict[str, int] = {}
        self._rounds: dict[int, dict[int, tuple[float, float]]] = {}  # ts1_ns -> sysid -> (o, rtt)
        self._round_order: deque[int] = deque(maxlen=16)
        self._next_request = -math.inf
        self._next_sync_check = -math.inf
        self.seed: dict[int, float] = {}  # deltas from a checkpoint (sysid -> delta)

    # ---- bookkeeping ---------------------------------------------------------------------------
    def clock(self, sysid: int) -> VehicleClock:
        c = self.clocks.get(sysid)
        if c is None:
            c = VehicleClock(sysid)
            self.clocks[sysid] = c
        return c

    def _event(self, name: str) -> None:
        self.events[name] = self.events.get(name, 0) + 1

    # ---- input ---------------------------------------------------------------------------------
    def observe(self, sysid: int, tau: float, g: float, accept: bool = True) -> str | None:
        """A stamped frame of ``sysid`` (its clock ``tau`` s) arrived at ground time ``g``.

        Returns None (taken), ``"stale"`` (older than the newest by less than a reboot, or a
        reboot not yet confirmed), ``"future"`` or ``"reset"`` (a confirmed reboot: the vehicle's
        clock started again; the caller drops its history).
        """
        c = self.clock(sysid)
        if c.first_g is None:
            c.first_g = g
        if c.newest_tau is not None and tau < c.newest_tau - self.reorder_s:
            if c.back and not (
                c.back[-1][0] - self.reorder_s <= tau <= c.back[-1][0] + self.reorder_s
            ):
                c.back = []
            c.back.append((tau, g))
            if len(c.back) < RESET_CONFIRM:
                return "stale"
            back = c.back
            self._reset_vehicle(sysid)
            for t, gg in back:
                c.arrivals.append((gg, t))
            c.newest_tau, c.newest_g = max(t for t, _ in back), g
            self._update(sysid, g)
            return "reset"
        c.back = []
        if self.is_future(sysid, tau, g):
            return "future"
        if not accept:
            return None
        c.arrivals.append((g, tau))
        if c.first_tau is None:
            c.first_tau = tau
        if c.newest_tau is None or tau > c.newest_tau:
            c.newest_tau, c.newest_g = tau, g
        self._update(sysid, g)
        return None

    def request(self, g: float) -> int | None:
        """The ``ts1`` (ns) of a TIMESYNC request to broadcast now (None: not due yet)."""
        if g < self._next_request:
            return None
        self._next_request = g + self.timesync_s
        ts1 = int(round(g * 1e9))
        self._rounds[ts1] = {}
        self._round_order.append(ts1)
        while len(self._rounds) > len(self._round_order):
            for k in list(self._rounds):
                if k not in self._round_order:
                    del self._rounds[k]
        return ts1

    def on_timesync(self, sysid: int, tc1_ns: int, ts1_ns: int, g_recv: float) -> str | None:
        """A TIMESYNC reply (``tc1`` = the vehicle's clock, ``ts1`` = our request's stamp)."""
        rnd = self._rounds.get(int(ts1_ns))
        if rnd is None or tc1_ns <= 0:
            return "stale"  # not one of our open requests (or a request, not a reply)
        g_send = ts1_ns * 1e-9
        rtt = g_recv - g_send
        if rtt < 0.0:
            return "invalid_value"
        tau = tc1_ns * 1e-9
        c = self.clock(sysid)
        if c.newest_tau is not None and tau < c.newest_tau - self.reorder_s:
            return self.observe(sysid, tau, g_recv)  # a reboot shows in TIMESYNC first
        if c.newest_tau is not None and tau > c.newest_tau + self.future_s + (
            (g_recv - c.newest_g) * min(c.rate(), MAX_RATE) * 1.5 + self.future_s
        ):
            return "future"
        o = tau - 0.5 * (g_send + g_recv)
        c.ts.append((g_recv, o, rtt))
        rnd[sysid] = (o, rtt)
        a = self.anchor
        if a is not None and a in rnd:
            oa, ra = rnd[a]
            if sysid == a:
                for s, (ov, rv) in rnd.items():
                    if s != a:
                        self.clock(s).rel.append((g_send, ov - oa, rv + ra))
            else:
                c.rel.append((g_send, o - oa, rtt + ra))
        self._update(sysid, g_recv)
        return None

    # ---- estimate ------------------------------------------------------------------------------
    def _offset(self, c: VehicleClock, g: float) -> float | None:
        ts = c.offset_timesync()
        if (
            ts is not None
            and c.arrivals
            and c.arrivals[-1][0] - c.ts[-1][0] > 2.0 * self.timesync_s
        ):
            ts = None  # replies stopped: the arrivals are fresher
        if ts is not None:
            return ts[0]
        return c.offset_arrival(g, self.arrival_window_s)

    def _update(self, sysid: int, g: float) -> None:
        c = self.clocks[sysid]
        if self.anchor is None or self.anchor not in self.clocks:
            o = self._offset(c, g)
            if o is None:
                return
            self._set_anchor(sysid, o, g)
        a = self.clocks[self.anchor]  # type: ignore[index]
        if sysid == self.anchor:
            c.delta = self.anchor_delta
            c.source = "timesync" if c.ts else "arrival"
            return
        rel = c.relative()
        if rel is not None:
            c.delta = self.anchor_delta + rel[0]
            c.source = "timesync"
            return
        g_v = c.arrivals[-1][0] if c.arrivals else g  # compare both at v's newest arrival
        ov = c.offset_arrival(g_v, self.arrival_window_s)
        oa = a.offset_arrival(g_v, self.arrival_window_s)
        if ov is not None and oa is not None:
            c.delta = self.anchor_delta + (ov - oa)
            c.source = "arrival"

    def _set_anchor(self, sysid: int, o: float, g: float) -> None:
        self.anchor = sysid
        c = self.clocks[sysid]
        if sysid in self.seed:
            self.anchor_delta = self.seed[sysid]
        elif self.last_f is not None and c.newest_tau is not None:
            # nothing carries F any more: continue it from its last reading plus elapsed time
            f_cont = self.last_f + max(0.0, g - self.last_f_g)
            self.anchor_delta = c.newest_tau - f_cont
            self._event("fleet_clock_reset")
            log.warning(
                "fleet clock reset: no synchronised vehicle left; system %d now carries the "
                "fleet clock from F=%.3f s",
                sysid,
                f_cont,
            )
        else:
            self.anchor_delta = o
        c.delta = self.anchor_delta
        for other in self.clocks.values():
            other.rel.clear()

    def _reset_vehicle(self, sysid: int) -> None:
        c = self.clocks[sysid]
        c.clear()
        c.resets += 1
        self._event("clock_reset")
        for rnd in self._rounds.values():
            rnd.pop(sysid, None)
        if self.anchor == sysid:
            self.anchor = None
            others = [
                s
                for s, o in self.clocks.items()
                if s != sysid and o.delta is not None and o.newest_tau is not None
            ]
            if others:
                new = others[0]
                self.anchor = new
                self.anchor_delta = float(self.clocks[new].delta)  # type: ignore[arg-type]
                for o in self.clocks.values():
                    o.rel.clear()
                log.info("system %d rebooted: system %d now carries the fleet clock", sysid, new)
            else:
                log.info("system %d rebooted", sysid)

    def restart_fresh(self, g: float) -> None:
        """Forget the fleet clock (and a checkpoint's seed), keep the vehicles' readings: the
        map is rebuilt from them as for a fleet heard for the first time at ground time ``g``."""
        self.seed = {}
        self.anchor = None
        self.last_f = None
        for c in self.clocks.values():
            c.delta = None
            c.rel.clear()
        for c in self.clocks.values():
            if c.newest_tau is not None:
                self._update(c.sysid, g)

    def forget(self, sysid: int) -> None:
        """``sysid`` is lost: another vehicle carries the fleet clock if it did."""
        if self.anchor == sysid:
            others = [s for s, o in self.clocks.items() if s != sysid and o.delta is not None]
            if others:
                self.anchor = others[0]
                self.anchor_delta = float(self.clocks[others[0]].delta)  # type: ignore[arg-type]
                for o in self.clocks.values():
                    o.rel.clear()

    # ---- output --------------------------------------------------------------------------------
    def delta(self, sysid: int) -> float | None:
        c = self.clocks.get(sysid)
        return None if c is None else c.delta

    def to_fleet(self, sysid: int, tau: float) -> float | None:
        """Fleet time of ``sysid``'s clock reading ``tau`` (None: not synchronised)."""
        d = self.delta(sysid)
        return None if d is None else tau - d

    def first_heard(self, sysids: set[int] | None = None) -> float | None:
        """Fleet time of the earliest stamp taken from the vehicles ``sysids`` (None: all)
        that are synchronised now (None: none is): when the daemon first heard the fleet, as
        the fleet's own clock dated it (a backlog read in one turn: its oldest report, not the
        consensus after it)."""
        vals = [
            c.first_tau - c.delta
            for s, c in self.clocks.items()
            if (sysids is None or s in sysids) and c.first_tau is not None and c.delta is not None
        ]
        return min(vals) if vals else None

    def to_vehicle(self, sysid: int, f: float) -> float | None:
        """``sysid``'s clock reading at fleet time ``f`` (None: not synchronised)."""
        d = self.delta(sysid)
        return None if d is None else f + d

    def _predicted(self, c: VehicleClock, g: float) -> float | None:
        if c.newest_tau is None:
            return None
        return c.newest_tau + c.rate() * max(0.0, g - c.newest_g)

    def now(self, g: float, online: set[int] | None = None) -> float | None:
        """Consensus fleet time at ground time ``g`` (None: no synchronised vehicle heard)."""
        vals: list[float] = []
        fresh: list[float] = []
        for s, c in self.clocks.items():
            if online is not None and s not in online:
                continue
            tau = c.newest_tau
            if tau is None:
                continue
            d = c.delta
            # _predicted, inline (every stamped message); rate() is called for every clock, also
            # one heard at g itself (its rate multiplies 0): its cache's refreshes stay the same
            since = g - c.newest_g
            r = c.rate()
            p = tau + r * since if since > 0.0 else tau + r * 0.0
            if d is not None:
                vals.append(p - d)
                if since <= FRESH_S:
                    fresh.append(p - d)
        if fresh:
            vals = fresh  # vehicles heard lately: a silent one's extrapolation is a guess
        if not vals:
            return None
        f = median(vals)
        self.last_f, self.last_f_g = f, g
        return f

    def is_future(self, sysid: int, tau: float, g: float) -> bool:
        """``tau`` of ``sysid`` is more than ``future_s`` past the consensus (or, unsynchronised,
        past the vehicle's own clock as predicted from its history)."""
        c = self.clocks.get(sysid)
        f = self.to_fleet(sysid, tau)
        if f is not None:
            ref = self.now(g)
            if ref is not None:
                return f > ref + self.future_s
        if c is not None:
            p = self._predicted(c, g)
            if p is not None:
                return tau > p + self.future_s
        return False

    def sync_changes(self, g: float) -> list[SyncChange]:
        """Vehicles whose synchronisation changed (checked once a second): newly found
        unsynchronisable (stamped traffic for ``sync_timeout_s`` and no estimate, or TIMESYNC
        readings that do not agree to ``tol_s``: ``sync == "poor"``), each said once, and, once
        said, synchronised again."""
        if g < self._next_sync_check:
            return []
        self._next_sync_check = g + 1.0
        out = []
        for s, c in self.clocks.items():
            if c.first_g is None or g - c.first_g < self.sync_timeout_s:
                continue
            rel = c.relative() if c.delta is not None else None
            bad = c.delta is None or (rel is not None and rel[2] > self.tol_s)
            if bad and not c.warned:
                c.warned = True
                why = (
                    "no clock estimate"
                    if c.delta is None
                    else f"TIMESYNC readings spread {rel[2] if rel else 0.0:.3f} s"
                )
                out.append(SyncChange(s, False, why))
            elif not bad and c.warned:
                c.warned = False
                out.append(SyncChange(s, True, f"synchronised ({c.source})"))
        return out

    def status(self, g: float) -> dict[int, dict[str, Any]]:
        """Per vehicle: offset from the ground station's clock (s), drift (ppm), sync, source."""
        out: dict[int, dict[str, Any]] = {}
        for s, c in self.clocks.items():
            o = self._offset(c, g)
            rel = c.relative()
            drift_ppm = None
            if len(c.arrivals) >= 2:
                drift_ppm = (c.rate() - 1.0) * 1e6
            if rel is not None:
                sync = "good" if rel[2] <= self.tol_s else "poor"
            elif c.delta is not None:
                sync = "good" if s == self.anchor else "arrival"
            else:
                sync = "none"
            out[s] = {
                "offset_s": None if o is None else round(float(-o), 6),
                "delta_s": None if c.delta is None else round(float(c.delta), 6),
                "drift_ppm": None if drift_ppm is None else round(float(drift_ppm), 1),
                "rel_drift_ppm": None if rel is None else round(rel[1] * 1e6, 1),
                "spread_s": None if rel is None else round(rel[2], 4),
                "sync": sync,
                "source": c.source,
                "anchor": s == self.anchor,
                "resets": c.resets,
            }
        return out
