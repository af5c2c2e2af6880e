"""Vehicle registry of the daemon: discovery by HEARTBEAT, sysid -> mission UAV, telemetry.

A vehicle is discovered by a HEARTBEAT from its autopilot (component 1, any type but GCS) and
mapped to the mission UAV with that ``UavSpec.sysid``; a system id the mission does not know is
rejected (counted as ``unknown_system``) and ignored. Each HEARTBEAT also records the vehicle's
autopilot (``HEARTBEAT.autopilot``: ArduPilot or PX4, :mod:`gcs.link.autopilots`), which decides
what its guided mode is and which setpoint commands it gets. Telemetry of a discovered vehicle
is kept as a short history of GLOBAL_POSITION_INT samples converted to the mission frame:

* position: WGS-84 lat/lon/alt (AMSL) -> local ENU through :class:`gcs.frames.LocalFrame`;
* heading: ``hdg`` (compass, centidegrees) -> paper psi; from the velocity if ``hdg`` is unknown;
* speed: VFR_HUD airspeed when the vehicle sends it, else the horizontal ground speed
  |(vx, vy)| of GLOBAL_POSITION_INT (equal to the airspeed without wind, as in the emulator);
* ground velocity: ``vx``/``vy`` of GLOBAL_POSITION_INT (ENU), and the wind of ArduPilot's WIND
  message (``VehicleState.wind_mps``), for the pipeline's wind estimate (gcs.pipeline.wind);
* time: ``time_boot_ms``, the vehicle's OWN boot clock (each vehicle has its own, started at its
  own boot and drifting); :attr:`VehicleRegistry.clock` (:class:`gcs.daemon.clock.FleetClock`)
  maps every vehicle's clock onto the fleet clock from TIMESYNC replies and arrival times;
* home: HOME_POSITION (lat/lon AMSL alt) per vehicle, for altitudes relative to its own home.

:meth:`VehicleState.state_at` interpolates the history to a time of the vehicle's own clock
(position linearly, heading on the circle) and extrapolates at most ``max_extrapolate_s`` past
the newest sample.

Hostile or broken input (each dropped and counted in :attr:`VehicleRegistry.rejected`):

* ``unknown_system``: a system id the mission does not know;
* ``invalid_value``: NaN/inf, latitude outside [-90, 90], longitude outside [-180, 180], an
  altitude outside [-1 km, 50 km], a position more than 2000 km from the mission origin, a heading
  outside [0, 360) deg (65535 = unknown is allowed), a negative or non-finite airspeed;
* ``duplicate``: a GLOBAL_POSITION_INT with the time of a sample already kept;
* ``events["reordered"]``: one up to ``REORDER_INSERT_S`` (2 s) older than the newest
  (reordered by the link's jitter): put in its place;
* ``stale``: one older than the newest sample by 2 s up to ``reorder_s`` (replayed);
  further back, once a few consecutive samples agree, the vehicle's clock is taken to have
  restarted (reboot) and its history starts again (``events["clock_reset"]``);
* ``future``: dated more than ``future_s`` (default: one step) past the fleet's consensus clock
  (:meth:`gcs.daemon.clock.FleetClock.is_future`), with one vehicle as with many.

A mission system heard before its autopilot's HEARTBEAT (``undiscovered``: a lost or late
first heartbeat, ordinary on a lossy link) is dropped too but counted in
:attr:`VehicleRegistry.ignored`, not as a rejection.

Only accepted messages refresh ``last_heard_wall``: a vehicle silent (or sending only rejected
frames) for longer than ``lost_after_s`` of wall time is lost.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, overload

import numpy as np
from numpy.typing import NDArray

from gcs.daemon.clock import FleetClock
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_deg_to_paper, interpolate_state
from gcs.link.autopilots import autopilot_name, is_guided
from gcs.mission import Mission

FloatArray = NDArray[np.float64]
MAVLinkMessage = Any

AUTOPILOT_COMPONENT = int(mav.MAV_COMP_ID_AUTOPILOT1)
MAX_BACK_EXTRAPOLATE_S = 0.1  # a time this much before the oldest sample is extrapolated to
REORDER_INSERT_S = 2.0  # telemetry this much older than the newest is put in place, not refused
MAX_RANGE_M = 2.0e6  # telemetry farther than this from the mission origin is refused


class Sample(NamedTuple):
    """One telemetry sample in the mission frame (immutable; a NamedTuple rather than a frozen
    dataclass: one is built for every GLOBAL_POSITION_INT and every interpolation, and a
    frozen dataclass's ``__init__`` costs ~4x a tuple's)."""

    time_s: float
    position_m: FloatArray  # (3,) ENU
    heading_rad: float  # paper psi
    speed_mps: float
    ground_velocity_mps: tuple[float, float] | None = None  # ENU (vx/vy of GLOBAL_POSITION_INT)
    climb_rate_mps: float | None = None  # m/s up (-vz of GLOBAL_POSITION_INT), for the wind


def _lerp_climb(a: Sample, b: Sample, f: float) -> float | None:
    if a.climb_rate_mps is None or b.climb_rate_mps is None:
        return a.climb_rate_mps if a.climb_rate_mps is not None else b.climb_rate_mps
    return a.climb_rate_mps + f * (b.climb_rate_mps - a.climb_rate_mps)


def _lerp_velocity(a: Sample, b: Sample, f: float) -> tuple[float, float] | None:
    if a.ground_velocity_mps is None or b.ground_velocity_mps is None:
        return a.ground_velocity_mps or b.ground_velocity_mps
    (ax, ay), (bx, by) = a.ground_velocity_mps, b.ground_velocity_mps
    return (ax + f * (bx - ax), ay + f * (by - ay))


@dataclass
class VehicleState:
    """What the daemon knows about one discovered vehicle."""

    sysid: int
    index: int  # mission UAV index
    name: str
    custom_mode: int | None = None
    base_mode: int = 0
    mav_type: int = 0
    autopilot: str | None = None  # "ardupilot" / "px4" from HEARTBEAT.autopilot (None: other)
    last_heard_wall: float = -math.inf
    airspeed_mps: float | None = None
    wind_mps: tuple[float, float] | None = None  # ENU wind from ArduPilot's WIND (moving to)
    home_amsl_m: float | None = None  # HOME_POSITION altitude (AMSL, m); None: not heard
    home_enu_m: FloatArray | None = None  # HOME_POSITION in the mission's ENU frame
    home_key: tuple[int, int, int] | None = None  # the HOME_POSITION those two came from
    samples: deque[Sample] = field(default_factory=lambda: deque(maxlen=64))

    @property
    def guided(self) -> bool:
        return is_guided(self.autopilot, self.custom_mode)

    def online(self, now_wall: float, lost_after_s: float) -> bool:
        return now_wall - self.last_heard_wall <= lost_after_s

    def state_at(self, t_s: float, max_extrapolate_s: float = 1.0) -> Sample | None:
        """Telemetry interpolated to mission time ``t_s`` (None: no sample brackets it)."""
        if not self.samples:
            return None
        newest = self.samples[-1]
        if t_s >= newest.time_s:
            dt = t_s - newest.time_s
            if dt > max_extrapolate_s:
                return None
            if dt == 0.0:
                return newest
            v = newest.speed_mps
            psi = newest.heading_rad
            vg = newest.ground_velocity_mps
            gx, gy = (v * math.cos(psi), v * math.sin(psi)) if vg is None else vg
            p = newest.position_m + np.array([gx * dt, gy * dt, 0.0])
            return Sample(t_s, p, psi, v, vg, newest.climb_rate_mps)
        prev = None
        nxt = newest
        for s in reversed(self.samples):
            if s.time_s <= t_s:
                prev = s
                break
            nxt = s
        if prev is None:
            # before the history: a mapped time a few ms early (clock estimate) still gets the
            # oldest sample, extrapolated back; further back there is nothing to say
            dt = t_s - nxt.time_s
            if dt < -MAX_BACK_EXTRAPOLATE_S:
                return None
            v, psi, vg = nxt.speed_mps, nxt.heading_rad, nxt.ground_velocity_mps
            gx, gy = (v * math.cos(psi), v * math.sin(psi)) if vg is None else vg
            p = nxt.position_m + np.array([gx * dt, gy * dt, 0.0])
            return Sample(t_s, p, psi, v, vg, nxt.climb_rate_mps)
        if prev.time_s == t_s:
            return prev
        f = (t_s - prev.time_s) / (nxt.time_s - prev.time_s)
        p, psi, v = interpolate_state(
            prev.position_m, prev.heading_rad, prev.speed_mps,
            nxt.position_m, nxt.heading_rad, nxt.speed_mps, f,
        )  # fmt: skip
        return Sample(t_s, p, psi, v, _lerp_velocity(prev, nxt, f), _lerp_climb(prev, nxt, f))


@dataclass(frozen=True)
class Event:
    """Something the runner may want to react to or report."""

    kind: str  # "discovered" | "mode"
    vehicle: VehicleState
    old_mode: int | None = None


@dataclass(frozen=True)
class Taken:
    """What :meth:`VehicleRegistry.handle` did with one message (``verdict=True``).

    ``refused``: why it was dropped (None: taken; counted in ``rejected``, or in ``ignored``
    for ``undiscovered``); ``event``: a discovery or mode change; ``time_request``: the ``ts1``
    (ns) of the vehicle's own TIMESYNC request (``tc1 = 0``), for the caller to answer."""

    event: Event | None = None
    refused: str | None = None
    time_request: int | None = None


TAKEN = Taken()


class VehicleRegistry:
    """Discovered vehicles of one mission, keyed by system id."""

    def __init__(
        self,
        mission: Mission,
        lost_after_s: float | None = None,
        future_s: float | None = None,
        reorder_s: float = 10.0,
    ) -> None:
        self.mission = mission
        dt = float(mission.params.dt_s)
        self.future_s = dt if future_s is None else float(future_s)
        self.reorder_s = float(reorder_s)
        self.frame = LocalFrame(mission.origin)
        self.lost_after_s = float(
            mission.params.lost_after_s if lost_after_s is None else lost_after_s
        )
        self.expected = {int(u.sysid): i for i, u in enumerate(mission.uavs)}
        self.by_sysid: dict[int, VehicleState] = {}
        self.rejected: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()  # dropped, but not bad input (undiscovered)
        self.events: Counter[str] = Counter()
        self.first_discovery_wall: float | None = None
        self.clock = FleetClock(dt, future_s=self.future_s, reorder_s=self.reorder_s)
        self.reset_listeners: list[Callable[[int], None]] = []  # called with a rebooted sysid

    def reject(self, reason: str) -> Taken:
        """Count one refused message; returns the verdict that says why."""
        self.rejected[reason] += 1
        return Taken(refused=reason)

    def ignore(self, reason: str) -> Taken:
        """Count one dropped message that is not bad input; returns the verdict."""
        self.ignored[reason] += 1
        return Taken(refused=reason)

    def by_index(self, index: int) -> VehicleState | None:
        sysid = int(self.mission.uavs[index].sysid)
        return self.by_sysid.get(sysid)

    def online(self, now_wall: float) -> list[VehicleState]:
        return [v for v in self.by_sysid.values() if v.online(now_wall, self.lost_after_s)]

    @overload
    def handle(self, msg: MAVLinkMessage, now_wall: float) -> Event | None: ...

    @overload
    def handle(self, msg: MAVLinkMessage, now_wall: float, verdict: Literal[True]) -> Taken: ...

    def handle(
        self, msg: MAVLinkMessage, now_wall: float, verdict: bool = False
    ) -> Event | Taken | None:
        """Update from one received message; returns a discovery / mode-change event, or with
        ``verdict`` the whole :class:`Taken` (why it was refused, what to answer)."""
        taken = self._take(msg, now_wall)
        return taken if verdict else taken.event

    def _take(self, msg: MAVLinkMessage, now_wall: float) -> Taken:
        sysid = int(msg.get_srcSystem())
        mtype = msg.get_type()
        v = self.by_sysid.get(sysid)
        if mtype == "HEARTBEAT":
            if int(msg.type) == mav.MAV_TYPE_GCS:
                return TAKEN  # another ground station: not a vehicle
            if int(msg.get_srcComponent()) != AUTOPILOT_COMPONENT:
                if v is not None:
                    v.last_heard_wall = now_wall
                return TAKEN  # companion components (the bearing sensor) do not make a vehicle
            if sysid not in self.expected:
                return self.reject("unknown_system")
            event: Event | None = None
            if v is None:
                idx = self.expected[sysid]
                v = VehicleState(sysid, idx, self.mission.uavs[idx].name)
                self.by_sysid[sysid] = v
                if self.first_discovery_wall is None:
                    self.first_discovery_wall = now_wall
                event = Event("discovered", v)
            old = v.custom_mode
            v.custom_mode = int(msg.custom_mode)
            v.base_mode = int(msg.base_mode)
            v.mav_type = int(msg.type)
            v.autopilot = autopilot_name(int(msg.autopilot))
            v.last_heard_wall = now_wall
            if event is None and old != v.custom_mode:
                event = Event("mode", v, old)
            return TAKEN if event is None else Taken(event)
        if v is None:
            if sysid not in self.expected:
                return self.reject("unknown_system")
            return self.ignore("undiscovered")
        if mtype == "GLOBAL_POSITION_INT":
            why = self._position(v, msg, now_wall)
            if why is not None:
                return self.reject(why)
            v.last_heard_wall = now_wall
        elif mtype == "TIMESYNC":
            if int(msg.tc1) == 0:  # the vehicle asking for our time: the caller answers
                v.last_heard_wall = now_wall
                return Taken(time_request=int(msg.ts1))
            r = self.clock.on_timesync(sysid, int(msg.tc1), int(msg.ts1), now_wall)
            if r == "reset":
                self._clock_reset(v)
            elif r is not None:
                return self.reject(r)
            v.last_heard_wall = now_wall
        elif mtype == "SYSTEM_TIME":
            self.clock.clock(sysid).system_time = True
            r = self.clock.observe(sysid, int(msg.time_boot_ms) * 1e-3, now_wall)
            if r == "reset":
                self._clock_reset(v)
            elif r is not None:
                return self.reject(r)
            v.last_heard_wall = now_wall
        elif mtype == "HOME_POSITION":
            lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -1000 <= alt <= 50000):
                return self.reject("invalid_value")
            key = (msg.latitude, msg.longitude, msg.altitude)
            if v.home_enu_m is None or key != v.home_key:  # the same home: its ENU is known
                v.home_amsl_m = float(alt)
                v.home_enu_m = np.array(self.frame.to_enu(lat, lon, alt), float)
                v.home_key = key
            v.last_heard_wall = now_wall
        elif mtype == "VFR_HUD":
            a = float(msg.airspeed)
            if not (math.isfinite(a) and a >= 0.0):
                return self.reject("invalid_value")
            v.airspeed_mps = a
            v.last_heard_wall = now_wall
        elif mtype == "WIND":
            frm, spd = float(msg.direction), float(msg.speed)
            if not (math.isfinite(frm) and math.isfinite(spd) and 0.0 <= spd < 100.0):
                return self.reject("invalid_value")
            a = math.radians(frm)  # where it blows FROM (compass) -> ENU vector it moves to
            v.wind_mps = (-spd * math.sin(a), -spd * math.cos(a))
            v.last_heard_wall = now_wall
        else:
            v.last_heard_wall = now_wall
        return TAKEN

    def fleet_clock_s(self, now_wall: float) -> float | None:
        """The fleet clock's consensus now (None: no synchronised vehicle heard lately)."""
        online = {v.sysid for v in self.online(now_wall)}
        return self.clock.now(now_wall, online) if online else None

    def _clock_reset(self, v: VehicleState) -> None:
        self.clock_reset(v.sysid)

    def clock_reset(self, sysid: int) -> None:
        """``sysid``'s clock started again (confirmed by :class:`FleetClock`): drop its history."""
        v = self.by_sysid.get(sysid)
        if v is not None:
            v.samples.clear()
        self.events["clock_reset"] += 1
        for listener in self.reset_listeners:
            listener(sysid)

    def _position(self, v: VehicleState, msg: MAVLinkMessage, now_wall: float) -> str | None:
        """Add one GLOBAL_POSITION_INT sample; returns why it is refused (None: taken)."""
        # decode_global_position_int's values, read straight off the message (no GlobalPosition
        # tuple for each of them; tests/test_daemon_parts.py checks they agree)
        lat_deg, lon_deg, alt_m = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        hdg = int(msg.hdg)
        hdg_deg = math.nan if hdg == 65535 else hdg * 1e-2
        if not (
            -90.0 <= lat_deg <= 90.0
            and -180.0 <= lon_deg <= 180.0
            and -1000.0 <= alt_m <= 50000.0
            and (hdg_deg != hdg_deg or 0.0 <= hdg_deg < 360.0)
        ):
            return "invalid_value"
        x, y, z = self.frame.to_enu(lat_deg, lon_deg, alt_m)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return "invalid_value"  # (np.isfinite's verdict on the three, without its ~5 us)
        if math.hypot(x, y) > MAX_RANGE_M:
            return "invalid_value"
        pos = np.array([x, y, z], dtype=float)
        vn_mps, ve_mps = msg.vx * 1e-2, msg.vy * 1e-2
        if math.isfinite(hdg_deg):
            psi = float(compass_deg_to_paper(hdg_deg))
        else:
            psi = math.atan2(vn_mps, ve_mps)
        speed = v.airspeed_mps if v.airspeed_mps is not None else math.hypot(vn_mps, ve_mps)
        climb = -(msg.vz * 1e-2)  # GLOBAL_POSITION_INT vz is positive down
        t = int(msg.time_boot_ms) * 1e-3
        if v.samples:
            newest = v.samples[-1].time_s
            if t == newest:
                return "duplicate"
            if newest - REORDER_INSERT_S <= t < newest and any(
                abs(x.time_s - t) <= 1e-4 for x in v.samples
            ):
                return "duplicate"  # the same sample again, reordered on the link
            if newest - REORDER_INSERT_S <= t < newest:
                # reordered on the link by less than REORDER_INSERT_S: put it in its place
                sample = Sample(t, pos, psi, float(speed), (ve_mps, vn_mps), climb)
                samples = sorted([*v.samples, sample], key=_time)
                v.samples.clear()
                v.samples.extend(samples)
                self.events["reordered"] += 1
                return None
            if newest - self.reorder_s <= t < newest:
                return "stale"
        r = self.clock.observe(v.sysid, t, now_wall)
        if r == "reset":  # the vehicle's clock went back by more than reorder_s (reboot)
            self._clock_reset(v)
        elif r is not None:
            return r
        v.samples.append(Sample(t, pos, psi, float(speed), (ve_mps, vn_mps), climb))
        return None


def _time(s: Sample) -> float:
    return s.time_s
