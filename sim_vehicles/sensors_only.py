"""Sensors only: emulated targets and bearing sensors on vehicles flown by real autopilots.

``standoff-sim --sensors-only --vehicles ENDPOINT [ENDPOINT ...] --gcs udpout:HOST:PORT``
emulates only what a real aircraft cannot give us yet: the mission's true targets and each
vehicle's bearing sensor. The vehicles themselves are real autopilots (ArduPlane SITL, a real
plane) that talk to the ground station on their own; this process only *listens* to them.

Vehicles
--------
Each ``--vehicles`` endpoint is a MAVLink URL where one or more autopilots can be heard (e.g.
``udpin:127.0.0.1:14560`` receiving a SITL's ``--out`` stream, or ``tcp:127.0.0.1:5762``). A
vehicle is discovered by a HEARTBEAT from its component 1 (any type but GCS) and mapped to the
mission UAV with that ``UavSpec.sysid`` (other system ids are ignored and counted). Its position
is its autopilot's GLOBAL_POSITION_INT (lat/lon/alt -> local ENU through
:class:`gcs.frames.LocalFrame`, exactly as the ground station converts it) stamped with the
autopilot's ``time_boot_ms``; ATTITUDE is kept too. If no GLOBAL_POSITION_INT arrives within
``request_after_s`` of the first HEARTBEAT, MAV_CMD_SET_MESSAGE_INTERVAL asks the autopilot for
it on that endpoint (``request_position_hz``; ArduPilot applies it to that channel only).

Clock
-----
Every autopilot has its own boot clock (started at its own boot, drifting). Mission time 0 is
the ``time_boot_ms`` T0 of the first GLOBAL_POSITION_INT of the first vehicle heard (the
reference); every other vehicle v gets its own T0_v, the reference's T0 read on v's clock:
``T0_v = T0 + (o_v - o_ref)``, where o is the upper envelope of ``time_boot_ms - arrival time``
over the last ``offset_window_s`` of wall time (the link only delays, so the largest value is the
least delayed; re-estimated continuously, so drift is followed). Scan k of vehicle v is at
T_k^v = T0_v + k dt on ITS OWN clock, i.e. at the same instant for every vehicle: its position is
interpolated linearly between the two GLOBAL_POSITION_INT samples around T_k^v (the same
interpolation the daemon does; refused across a gap over ``max_gap_s``), the targets are at
mission time k dt (:class:`sim_vehicles.targets.TargetMotion`), and the BEARING_REPORTs carry
``time_usec = T_k^v`` on that autopilot's clock, as an on-board payload stamps them; the ground
station maps each vehicle's clock onto its own (:mod:`gcs.daemon.clock`). The arrival-time
estimate assumes the autopilots run at real time (with SITL ``--speedup`` its error grows with
the speedup).

Sensors
-------
The sensor of vehicle i is component MAV_COMP_ID_ONBOARD_COMPUTER (191) of system
``UavSpec.sysid``, as in the full emulator, each with its own ``udpout`` socket to the GCS
(a companion computer per aircraft): HEARTBEAT (ONBOARD_CONTROLLER) at 1 Hz of wall time and one
BEARING_REPORT scan per step (:class:`sim_vehicles.sensor.BearingSensorModel`: noise, detection
probability exp(-r/r0), terrain masking, detections shuffled, no target identity). Each vehicle
has its own random streams (``SeedSequence(seed)`` spawned per mission UAV, then into noise,
detection and shuffle), so its noise does not depend on when the others are heard. With
``noise_sigma_rad = 0`` the bearings are exact and the reported standard deviations are
``MIN_REPORTED_STD_RAD`` (the link refuses sigma 0).

Nothing of the autopilots is relayed (they talk to the GCS themselves) and no truth goes on the
link. Frames the GCS sends to a sensor socket are read and dropped; COMMAND_INT/COMMAND_LONG
among them are counted as ``commands_at_sensor``: a ground station that routes by system id
alone sends a vehicle's commands to whichever address of that system spoke last.

Truth (evaluation only) goes to ``truth_log`` (npz, :func:`load_truth`): per step k time_s,
uav_position_m / uav_heading_rad / uav_speed_mps (the interpolated autopilot telemetry; NaN where
the vehicle had no scan), target_position_m, detected, soft_threat and hard_incursion (at the
scan position), mode, scanned, scan_time_usec (each vehicle's own clock: the stamps the ground
station logs as ``scan_clock_s``, so :func:`gcs.tools.demo.score_run` aligns the two logs step by
step), plus dt_s, seed, sysid and t0_usec (the reference vehicle's T0).

The run ends with :meth:`SensorsOnly.stop` or once every vehicle heard has sent its last scan of
the mission's duration (or ``duration_s``), or has gone silent for ``lost_after_s`` while the
others finished.
"""

from __future__ import annotations

import logging
import math
import os
import select
import signal
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_deg_to_paper, interpolate_state
from gcs.link import Link, decode_global_position_int, open_link
from gcs.link.codec import cmd_set_message_interval
from gcs.mission import Mission
from gcs.threats import ThreatMap
from sim_vehicles.reports import MIN_REPORTED_STD_RAD, scan_reports
from sim_vehicles.sensor import BearingSensorModel
from sim_vehicles.targets import TargetMotion

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
MAVLinkMessage = Any

SENSOR_COMPONENT = int(mav.MAV_COMP_ID_ONBOARD_COMPUTER)
AUTOPILOT_COMPONENT = int(mav.MAV_COMP_ID_AUTOPILOT1)
"""Standard deviation reported for exact (noise 0) bearings: BEARING_REPORT requires sigma > 0."""
_LISTEN_ID = (254, SENSOR_COMPONENT)  # our ids on the vehicle endpoints (we only listen there)


@dataclass(frozen=True)
class Sample:
    """One GLOBAL_POSITION_INT of an autopilot in the mission frame."""

    time_ms: int  # the autopilot's time_boot_ms
    position_m: FloatArray  # (3,) ENU
    heading_rad: float  # paper psi
    speed_mps: float  # horizontal ground speed


@dataclass
class SensedVehicle:
    """A vehicle heard on an endpoint and the emulated sensor riding on it."""

    index: int  # mission UAV index
    sysid: int
    endpoint: Link  # where its autopilot is heard
    gcs: Link  # the sensor's own socket to the GCS (system sysid, component 191)
    sensor: BearingSensorModel
    custom_mode: int | None = None
    discovered_wall: float = 0.0
    last_position_wall: float = -math.inf
    yaw_rad: float | None = None  # ATTITUDE yaw (compass, rad), kept for inspection
    samples: deque[Sample] = field(default_factory=lambda: deque(maxlen=256))
    arrivals: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=512))
    next_k: int | None = None  # next scan index to draw
    scan_seq: int = 0
    scans_sent: int = 0
    requests_sent: int = 0
    last_request_wall: float = -math.inf

    def interpolate(self, t_ms: float, max_gap_ms: float) -> Sample | None:
        """Telemetry at autopilot time ``t_ms`` between the samples around it (None: none)."""
        prev: Sample | None = None
        nxt: Sample | None = None
        for s in reversed(self.samples):
            if s.time_ms <= t_ms:
                prev = s
                break
            nxt = s
        if prev is None:
            return None
        if prev.time_ms == t_ms:
            return prev
        if nxt is None or nxt.time_ms - prev.time_ms > max_gap_ms:
            return None
        f = (t_ms - prev.time_ms) / (nxt.time_ms - prev.time_ms)
        p, psi, v = interpolate_state(
            prev.position_m, prev.heading_rad, prev.speed_mps,
            nxt.position_m, nxt.heading_rad, nxt.speed_mps, f,
        )  # fmt: skip
        return Sample(int(round(t_ms)), p, psi, v)


class SensorsOnly:
    """Targets and bearing sensors for autopilots heard on ``vehicle_urls``; see module docs."""

    def __init__(
        self,
        mission: Mission,
        vehicle_urls: Sequence[str],
        gcs_url: str,
        *,
        seed: int = 0,
        noise_sigma_rad: float | None = None,
        duration_s: float | None = None,
        truth_log: str | os.PathLike[str] | None = None,
        max_gap_s: float = 2.0,
        lost_after_s: float = 5.0,
        heartbeat_s: float = 1.0,
        request_position_hz: float | None = 4.0,
        request_after_s: float = 2.0,
        truth_every_steps: int = 20,
    ) -> None:
        if mission.truth is None:
            raise ValueError("sensors-only needs the mission's target truth (include_truth=True)")
        if not vehicle_urls:
            raise ValueError("give at least one vehicle endpoint")
        self.mission = mission
        self.gcs_url = gcs_url
        self.seed = int(seed)
        self.dt_s = float(mission.params.dt_s)
        self.dt_us = int(round(self.dt_s * 1e6))
        duration = mission.params.duration_s if duration_s is None else float(duration_s)
        self.n_steps = int(round(duration / self.dt_s)) + 1
        self.frame = LocalFrame(mission.origin)
        self.threat_map = ThreatMap.from_mission(mission)
        self.targets = TargetMotion(mission.truth)
        s = mission.n_uavs
        if noise_sigma_rad is None:
            self.sigma_az_rad: FloatArray = np.array([u.sigma_az_rad for u in mission.uavs], float)
            self.sigma_el_rad: FloatArray = np.array([u.sigma_el_rad for u in mission.uavs], float)
        else:
            self.sigma_az_rad = np.full(s, float(noise_sigma_rad))
            self.sigma_el_rad = np.full(s, float(noise_sigma_rad))
        self.expected = {int(u.sysid): i for i, u in enumerate(mission.uavs)}
        self._streams = np.random.SeedSequence(self.seed).spawn(s)
        self.max_gap_ms = max_gap_s * 1e3
        self.lost_after_s = float(lost_after_s)
        self.heartbeat_s = float(heartbeat_s)
        self.request_position_hz = request_position_hz
        self.request_after_s = float(request_after_s)
        self.truth_log = None if truth_log is None else str(truth_log)
        self.truth_every_steps = int(truth_every_steps)
        self.endpoints: list[Link] = []
        try:
            for url in vehicle_urls:
                self.endpoints.append(open_link(url, *_LISTEN_ID))
        except Exception:
            self.close()
            raise
        self.vehicles: dict[int, SensedVehicle] = {}  # by sysid
        self.t0_ms: int | None = None
        self.ref_sysid: int | None = None  # the vehicle whose clock T0 is read on
        self.offset_window_s = 10.0
        self.counters: Counter[str] = Counter()
        self._truth: dict[int, dict[str, Any]] = {}
        self._next_hb_wall = 0.0
        self._stop = False
        self.on_scan: Callable[[SensedVehicle, int, int], None] | None = None  # (v, k, time_usec)

    # ---- control -------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        for link in self.endpoints:
            link.close()
        for v in self.vehicles.values():
            v.gcs.close()

    @property
    def mission_time_s(self) -> float | None:
        """Mission time of the newest telemetry heard (None before the first position)."""
        if self.t0_ms is None:
            return None
        newest = [
            (v.samples[-1].time_ms - self.t0_of(v) * 1e-3) * 1e-3
            for v in self.vehicles.values()
            if v.samples
        ]
        return max(newest) if newest else 0.0

    # ---- receive -------------------------------------------------------------------------------
    def handle(self, msg: MAVLinkMessage, endpoint: Link, now: float) -> None:
        """One frame heard on a vehicle endpoint."""
        sysid = int(msg.get_srcSystem())
        comp = int(msg.get_srcComponent())
        mtype = msg.get_type()
        if comp != AUTOPILOT_COMPONENT:
            return  # other components (cameras, a GCS on a shared endpoint) are not autopilots
        v = self.vehicles.get(sysid)
        if mtype == "HEARTBEAT":
            if int(msg.type) == mav.MAV_TYPE_GCS:
                return
            if sysid not in self.expected:
                self.counters["unknown_system"] += 1
                return
            if v is None:
                v = self._discover(sysid, endpoint, now)
            v.custom_mode = int(msg.custom_mode)
            return
        if v is None:
            if mtype in ("GLOBAL_POSITION_INT", "ATTITUDE"):
                self.counters[
                    "unknown_system" if sysid not in self.expected else "undiscovered"
                ] += 1
            return
        if mtype == "GLOBAL_POSITION_INT":
            self._position(v, msg, now)
        elif mtype == "ATTITUDE":
            yaw = float(msg.yaw)
            v.yaw_rad = yaw if math.isfinite(yaw) else None

    def _discover(self, sysid: int, endpoint: Link, now: float) -> SensedVehicle:
        i = self.expected[sysid]
        noise_ss, detect_ss, shuffle_ss = self._streams[i].spawn(3)
        sensor = BearingSensorModel(
            replace(self.mission, uavs=(self.mission.uavs[i],)),
            self.threat_map,
            np.random.default_rng(noise_ss),
            detection_rng=np.random.default_rng(detect_ss),
            shuffle_rng=np.random.default_rng(shuffle_ss),
        )
        gcs = open_link(self.gcs_url, sysid, SENSOR_COMPONENT)
        v = SensedVehicle(i, sysid, endpoint, gcs, sensor, discovered_wall=now)
        self.vehicles[sysid] = v
        self.counters["discovered"] += 1
        self._send_heartbeat(v)
        return v

    def _position(self, v: SensedVehicle, msg: MAVLinkMessage, now: float) -> None:
        g = decode_global_position_int(msg)
        x, y, z = self.frame.to_enu(g.lat_deg, g.lon_deg, g.alt_m)
        pos = np.array([x, y, z], dtype=float)
        if not np.all(np.isfinite(pos)):
            self.counters["non_finite"] += 1
            return
        if math.isfinite(g.hdg_deg):
            psi = float(compass_deg_to_paper(g.hdg_deg))
        else:
            psi = math.atan2(g.vn_mps, g.ve_mps)
        t_ms = int(g.time_boot_ms)
        if v.samples and t_ms < v.samples[-1].time_ms:
            self.counters["clock_reset"] += 1  # the autopilot rebooted: start its history again
            v.samples.clear()
        elif v.samples and t_ms == v.samples[-1].time_ms:
            v.samples.pop()
        v.samples.append(Sample(t_ms, pos, psi, math.hypot(g.vn_mps, g.ve_mps)))
        if v.arrivals and t_ms * 1e-3 < v.arrivals[-1][1] - 10.0:
            v.arrivals.clear()  # rebooted: its old clock says nothing about the new one
        v.arrivals.append((now, t_ms * 1e-3))
        v.last_position_wall = now
        if self.t0_ms is None:
            self.t0_ms = t_ms  # mission time 0: the first position of the first vehicle
            self.ref_sysid = v.sysid
        if v.next_k is None:
            t0_us = self.t0_of(v)
            v.next_k = max(0, math.ceil((t_ms * 1e3 - t0_us) / self.dt_us - 1e-9))
        self._draw_due(v)

    # ---- clocks --------------------------------------------------------------------------------
    def clock_offset_s(self, v: SensedVehicle, g_ref: float) -> float | None:
        """Upper envelope of v's ``time_boot_ms - arrival`` (s) over the window up to ``g_ref``."""
        best: float | None = None
        for g, tau in reversed(v.arrivals):
            if g > g_ref:
                continue
            if g < g_ref - self.offset_window_s and best is not None:
                break
            best = tau - g if best is None else max(best, tau - g)
        if best is None and v.arrivals:
            g, tau = v.arrivals[0]
            best = tau - g
        return best

    def t0_of(self, v: SensedVehicle) -> float:
        """Mission time 0 on vehicle v's own clock (us)."""
        assert self.t0_ms is not None
        ref = self.vehicles.get(self.ref_sysid) if self.ref_sysid is not None else None
        if ref is None or ref is v or not v.arrivals or not ref.arrivals:
            return self.t0_ms * 1000.0
        g = v.arrivals[-1][0]
        ov, oref = self.clock_offset_s(v, g), self.clock_offset_s(ref, g)
        if ov is None or oref is None:
            return self.t0_ms * 1000.0
        return self.t0_ms * 1000.0 + (ov - oref) * 1e6

    # ---- scans ---------------------------------------------------------------------------------
    def scan_time_usec(self, k: int, v: SensedVehicle | None = None) -> int:
        """Scan k's time on vehicle v's own clock (us; v None: the reference vehicle's)."""
        assert self.t0_ms is not None
        t0 = self.t0_ms * 1000.0 if v is None else self.t0_of(v)
        return int(round(t0)) + k * self.dt_us

    def _draw_due(self, v: SensedVehicle) -> None:
        newest_us = v.samples[-1].time_ms * 1000
        while v.next_k is not None and v.next_k < self.n_steps:
            k = v.next_k
            t_us = self.scan_time_usec(k, v)
            if t_us > newest_us:
                return
            v.next_k = k + 1
            st = v.interpolate(t_us * 1e-3, self.max_gap_ms)
            if st is None:
                self.counters["skipped_no_position"] += 1
                continue
            self._scan(v, k, t_us, st)

    def _scan(self, v: SensedVehicle, k: int, t_us: int, st: Sample) -> None:
        i = v.index
        t_mission = k * self.dt_s
        targets = self.targets.position(t_mission)
        scans, detected = v.sensor.scan(
            t_mission,
            st.position_m[None, :],
            targets,
            self.sigma_az_rad[i : i + 1],
            self.sigma_el_rad[i : i + 1],
        )
        sc = scans[0]
        msgs = scan_reports(v.gcs.mav, t_us, v.scan_seq, sc)
        v.scan_seq = (v.scan_seq + 1) & 0xFFFFFFFF
        for m in msgs:
            v.gcs.send(m)
        v.scans_sent += 1
        self.counters["scans"] += 1
        self._record_truth(v, k, t_us, st, targets, detected[0])
        if self.on_scan is not None:
            self.on_scan(v, k, t_us)
        if self.truth_every_steps > 0 and self.counters["scans"] % self.truth_every_steps == 0:
            self.write_truth()

    # ---- periodic ------------------------------------------------------------------------------
    def _send_heartbeat(self, v: SensedVehicle) -> None:
        v.gcs.send(
            mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_ONBOARD_CONTROLLER,
                mav.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mav.MAV_STATE_ACTIVE,
                3,
            )
        )

    def _periodic(self, now: float) -> None:
        if now >= self._next_hb_wall:
            for v in self.vehicles.values():
                self._send_heartbeat(v)
            self._next_hb_wall = now + self.heartbeat_s
        if self.request_position_hz is None or self.request_position_hz <= 0:
            return
        for v in self.vehicles.values():
            if (
                not v.samples
                and now - v.discovered_wall >= self.request_after_s
                and now - v.last_request_wall >= self.request_after_s
                and v.requests_sent < 5
            ):
                msg = cmd_set_message_interval(
                    v.sysid,
                    AUTOPILOT_COMPONENT,
                    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                    1.0 / self.request_position_hz,
                )
                v.endpoint.send_as(msg, v.sysid, SENSOR_COMPONENT)
                v.requests_sent += 1
                v.last_request_wall = now
                self.counters["position_requests"] += 1

    def _drain_gcs(self, v: SensedVehicle) -> None:
        for m in v.gcs.recv(0.0):
            if m.get_type() in ("COMMAND_INT", "COMMAND_LONG") and int(m.target_system) == v.sysid:
                self.counters["commands_at_sensor"] += 1

    def finished(self, now: float) -> bool:
        """Every vehicle heard has sent its last scan, or is silent while the others finished."""
        if not self.vehicles:
            return False
        done = [v.next_k is not None and v.next_k >= self.n_steps for v in self.vehicles.values()]
        if not any(done):
            return False
        return all(
            d or now - v.last_position_wall > self.lost_after_s
            for d, v in zip(done, self.vehicles.values(), strict=True)
        )

    def pump(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for frames, handle all of them, and do the periodic work."""
        fds: dict[int, tuple[str, Any]] = {ep.fileno(): ("ep", ep) for ep in self.endpoints}
        for v in self.vehicles.values():
            fds[v.gcs.fileno()] = ("gcs", v)
        now = time.monotonic()
        left = max(0.0, min(timeout_s, self._next_hb_wall - now))
        try:
            ready, _, _ = select.select(list(fds), [], [], left)
        except (InterruptedError, OSError, ValueError):
            ready = []
        now = time.monotonic()
        for fd in ready:
            kind, obj = fds[fd]
            if kind == "ep":
                for msg in obj.recv(0.0):
                    self.handle(msg, obj, now)
            else:
                self._drain_gcs(obj)
        self._periodic(now)

    def run(self) -> int:
        """Serve until :meth:`stop` or :meth:`finished`; returns the scans sent."""
        try:
            while not self._stop and not self.finished(time.monotonic()):
                self.pump(0.05)
        finally:
            self.write_truth()
        return int(self.counters["scans"])

    # ---- truth ---------------------------------------------------------------------------------
    def _truth_row(self, k: int) -> dict[str, Any]:
        row = self._truth.get(k)
        if row is None:
            s, n = self.mission.n_uavs, self.mission.n_targets
            row = {
                "time_s": k * self.dt_s,
                "uav_position_m": np.full((s, 3), np.nan),
                "uav_heading_rad": np.full(s, np.nan),
                "uav_speed_mps": np.full(s, np.nan),
                "target_position_m": self.targets.position(k * self.dt_s),
                "detected": np.zeros((s, n), dtype=bool),
                "soft_threat": np.full(s, np.nan),
                "hard_incursion": np.zeros(s, dtype=bool),
                "mode": np.full(s, -1, dtype=np.int64),
                "scanned": np.zeros(s, dtype=bool),
                "scan_time_usec": np.full(s, -1, dtype=np.int64),
            }
            self._truth[k] = row
        return row

    def _record_truth(
        self,
        v: SensedVehicle,
        k: int,
        t_us: int,
        st: Sample,
        targets: FloatArray,
        detected: NDArray[np.bool_],
    ) -> None:
        row = self._truth_row(k)
        i = v.index
        row["uav_position_m"][i] = st.position_m
        row["uav_heading_rad"][i] = st.heading_rad
        row["uav_speed_mps"][i] = st.speed_mps
        row["target_position_m"] = targets
        row["detected"][i] = detected
        row["soft_threat"][i] = float(self.threat_map.soft_g(st.position_m[None, :])[0])
        row["hard_incursion"][i] = bool(self.threat_map.inside_hard(st.position_m[None, :])[0])
        row["mode"][i] = -1 if v.custom_mode is None else v.custom_mode
        row["scanned"][i] = True
        row["scan_time_usec"][i] = t_us

    def truth_arrays(self) -> dict[str, Any]:
        keys = list(self._truth_row_keys())
        if self._truth:
            rows = [self._truth_row(k) for k in range(max(self._truth) + 1)]
            arrays: dict[str, Any] = {key: np.asarray([r[key] for r in rows]) for key in keys}
        else:
            s, n = self.mission.n_uavs, self.mission.n_targets
            shapes = {
                "time_s": (0,),
                "uav_position_m": (0, s, 3),
                "target_position_m": (0, n, 3),
                "detected": (0, s, n),
            }
            arrays = {key: np.zeros(shapes.get(key, (0, s))) for key in keys}
        arrays["dt_s"] = np.asarray(self.dt_s)
        arrays["seed"] = np.asarray(self.seed)
        arrays["sysid"] = np.array([int(u.sysid) for u in self.mission.uavs], np.int64)
        arrays["t0_usec"] = np.asarray(-1 if self.t0_ms is None else self.t0_ms * 1000, np.int64)
        return arrays

    @staticmethod
    def _truth_row_keys() -> tuple[str, ...]:
        return (
            "time_s",
            "uav_position_m",
            "uav_heading_rad",
            "uav_speed_mps",
            "target_position_m",
            "detected",
            "soft_threat",
            "hard_incursion",
            "mode",
            "scanned",
            "scan_time_usec",
        )

    def write_truth(self) -> None:
        if self.truth_log is None:
            return
        p = Path(self.truth_log)
        tmp = p.with_name(p.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self.truth_arrays())
        os.replace(tmp, p)


def load_truth(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a truth log written by :meth:`SensorsOnly.write_truth` (arrays by name)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def run_from_args(args: Any, mission: Mission) -> int:
    """``standoff-sim --sensors-only``: the body of :func:`sim_vehicles.cli.main` for that mode."""
    try:
        so = SensorsOnly(
            mission,
            list(args.vehicles),
            args.gcs,
            seed=args.seed,
            noise_sigma_rad=None if args.noise_deg is None else math.radians(args.noise_deg),
            duration_s=args.duration,
            truth_log=args.truth_log,
        )
    except (ValueError, OSError) as exc:
        log.error("standoff-sim: %s", exc)
        return 2

    def handler(signum: int, frame: Any) -> None:
        so.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    quiet = bool(getattr(args, "quiet", False))
    if not quiet:
        ids = ", ".join(str(int(u.sysid)) for u in mission.uavs)
        log.info(
            "standoff-sim: %s, sensors only for systems %s heard on %s -> %s",
            mission.name,
            ids,
            " ".join(args.vehicles),
            args.gcs,
        )
        last = [0.0]

        def progress(v: SensedVehicle, k: int, t_us: int) -> None:
            now = time.monotonic()
            if now - last[0] >= 5.0:
                last[0] = now
                heard = ", ".join(
                    f"{x.sysid}:{x.scans_sent}" for x in sorted(so.vehicles.values(), key=_sysid)
                )
                log.info(
                    "sim t=%.0f s step %d/%d, scans %s",
                    k * so.dt_s,
                    k,
                    so.n_steps,
                    heard,
                    extra={"t_s": float(k * so.dt_s)},
                )

        so.on_scan = progress
    try:
        scans = so.run()
    finally:
        so.close()
    if not quiet:
        log.info("standoff-sim: done, %d scans, counters %s", scans, dict(so.counters))
    return 0


def _sysid(v: SensedVehicle) -> int:
    return v.sysid


__all__ = [
    "MIN_REPORTED_STD_RAD",
    "SENSOR_COMPONENT",
    "SensedVehicle",
    "SensorsOnly",
    "load_truth",
    "run_from_args",
]
