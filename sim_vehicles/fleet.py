"""The emulated fleet: the offline :class:`~sim_vehicles.world.World` behind MAVLink vehicles.

Every UAV is its own MAVLink system (``UavSpec.sysid``) on its own ``udpout`` socket: the
autopilot is component 1 (HEARTBEAT fixed wing / ArduPilot or PX4, custom mode, telemetry, command
handling by :class:`~sim_vehicles.autopilot.Autopilot`) and the bearing sensor is component
MAV_COMP_ID_ONBOARD_COMPUTER (191) of the same system, sending one BEARING_REPORT scan per step.

Clock
-----
Simulated time starts at 0 (= mission time 0) and advances in slices of
``slice_s`` (0.25 s: telemetry at 4 Hz of simulated time), paced at ``speedup`` times the wall
clock (``speedup <= 0``: as fast as possible). Every message is stamped with its vehicle's own
boot clock (:mod:`sim_vehicles.clocks`: ``boot_offsets_s``, ``clock_drift_ppm``; ideal clocks,
the default, read simulated time) in ``time_boot_ms`` and ``time_usec``; SYSTEM_TIME's
``time_unix_usec`` is the wall time at start plus the simulated time. The autopilot answers
TIMESYNC requests (``tc1 = 0``) with its own clock in ``tc1``, and sends HOME_POSITION (the
mission origin, AMSL) with each heartbeat. ``latency_ms`` delays every frame each way.
At each step boundary t_k = k dt the world draws its scans
(:meth:`World.observe`), the telemetry of t_k goes out first and the scans after it. A command
received while a slice's wall interval runs applies to that whole slice. With ``lockstep`` the
clock also holds at a step boundary until every GUIDED vehicle with a live GCS has accepted a
heading, a speed and an altitude since the scans went out (or ``lockstep_timeout_s`` of wall
time passed), as SITL lockstep does; the ground station's latency then costs no simulated time.

The world is stepped in slices by :class:`SlicedWorld` with exactly the effect of
:meth:`World.advance` (hard-threat check every 0.5 s of the step, scans at step boundaries, the
same random streams), so the emulator and the offline loop see the same noise for a seed.

GCS failsafe: a vehicle that has heard a GCS HEARTBEAT and then hears none for
``gcs_timeout_s`` of WALL time (the GCS sends at 1 Hz of wall time whatever the speedup) starts
to loiter, as ArduPlane's GCS failsafe does, and resumes with the next heading command.

Truth (evaluation only, never on the link) goes to ``truth_log`` (npz): per step time_s,
uav_position_m, uav_heading_rad, uav_speed_mps, target_position_m, detected, hard_incursion
(:attr:`World.incursion_during_step` | :attr:`World.hard_incursion` after the step, as the
offline loop records it), soft_threat (G at t_k), plus mode, failsafe and silent (failed) per UAV.

Hostile links: with ``signing_key`` every vehicle signs what it sends and refuses unsigned or
badly signed frames (counted by its link); its signing timestamp follows the wall clock and is
reserved in ``signing_state`` (the sim CLI: ``KEYFILE.sim-timestamp.json`` unless
``--signing-state`` says otherwise), so an emulator started again never reuses a timestamp
(:mod:`gcs.link.signing`). A vehicle obeys commands (COMMAND_INT/LONG, SET_MODE) and takes
GCS heartbeats for its failsafe only from its ground station's system id ``gcs_sysid`` (255) and,
signed, only signed ones; the others are counted (``foreign_commands``, ``unsigned_commands``).
``loss`` drops that fraction of frames each way (the
draws come from their own generator seeded by ``loss_seed``, default ``seed``, so the sensor noise
stays the same as without loss). ``failures`` make a vehicle silent (nothing sent, everything
received ignored) from mission time t0 until t1 (or for ever): it then hears no GCS, so its GCS
failsafe makes it loiter, and it resumes with the next heading command once it talks again. A
silent vehicle is not waited for in lockstep. ``counters`` count what was dropped.

Frames: local ENU positions become WGS-84 through :class:`gcs.frames.LocalFrame` (exact);
headings and bearings are reported in the mission's ENU axes (compass = 90 deg - psi), i.e. the
flat local frame is taken as the vehicles' NED; the meridian convergence this ignores is below
0.2 deg over the 20 km of the paper's scenario and the ground station uses the same convention.
"""

from __future__ import annotations

import math
import os
import select
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, paper_to_compass, wrap_pi
from gcs.link import Link, Signing, encode_enu_state, open_link
from gcs.link.signing import read_signing_key
from gcs.mission import Mission
from sim_vehicles.autopilot import Autopilot, make_autopilot
from sim_vehicles.clocks import DelayLine, vehicle_clock_s
from sim_vehicles.reports import scan_reports
from sim_vehicles.world import World

FloatArray = NDArray[np.float64]
MAVLinkMessage = Any

SENSOR_COMPONENT = int(mav.MAV_COMP_ID_ONBOARD_COMPUTER)
GRAVITY_MSS = 9.80665


class SlicedWorld(World):
    """A :class:`World` that can be advanced through a step in slices.

    ``begin_step`` + ``advance_slice`` (summing to dt) + ``end_step`` has the same effect as
    :meth:`World.advance` with the commands already set on the kinematics: the hard threats are
    checked every ``incursion_check_s`` of the step and ``step_index`` moves on at the end.
    (Candidate for an upstream ``World.advance_partial``.)
    """

    def begin_step(self) -> None:
        if self._observed is None:
            self.observe()  # keep the random streams aligned with the step count
        self._step_elapsed_s = 0.0
        self._next_check_s = self.incursion_check_s
        self._inside = np.zeros(self.kinematics.n, dtype=bool)

    def advance_slice(self, h_s: float) -> None:
        """Integrate ``h_s`` seconds of the current step (threat checks on the 0.5 s grid)."""
        end = self._step_elapsed_s + h_s
        while self._next_check_s <= end + 1e-9:
            seg = self._next_check_s - self._step_elapsed_s
            if seg > 0.0:
                self.kinematics.step(seg)
            self._step_elapsed_s = self._next_check_s
            self._inside |= self.threat_map.inside_hard(self.kinematics.position_m)
            self._next_check_s += self.incursion_check_s
        rest = end - self._step_elapsed_s
        if rest > 1e-12:
            self.kinematics.step(rest)
        self._step_elapsed_s = end

    def end_step(self) -> None:
        self.incursion_during_step = self._inside | self.threat_map.inside_hard(
            self.kinematics.position_m
        )
        self.step_index += 1
        self._observed = None


@dataclass
class Vehicle:
    """One emulated system: its socket, autopilot and GCS-failsafe state."""

    index: int
    sysid: int
    link: Link
    autopilot: Autopilot
    scan_seq: int = 0
    gcs_last_hb_wall: float | None = None  # GCS HEARTBEATs only (the failsafe's clock)
    gcs_contact_wall: float | None = None  # any GCS heartbeat or command to this vehicle
    failsafe: bool = False
    failsafe_events: int = 0
    mark: dict[int, int] = field(default_factory=dict)  # accepted counts at the last boundary


@dataclass(frozen=True)
class Failure:
    """UAV ``index`` is silent for mission times in [t0_s, t1_s)."""

    index: int
    t0_s: float
    t1_s: float = math.inf

    def active(self, t_s: float) -> bool:
        return self.t0_s <= t_s < self.t1_s


def parse_failure(spec: str, mission: Mission) -> Failure:
    """``ID@T0[-T1]``: vehicle ID (its name or its system id) silent from T0 to T1 seconds of
    mission time (for ever without T1). Raises ValueError with a readable message."""
    ident, sep, when = spec.partition("@")
    if not sep or not ident or not when:
        raise ValueError(f"--fail {spec!r}: expected ID@T0 or ID@T0-T1")
    index = next((i for i, u in enumerate(mission.uavs) if u.name == ident), None)
    if index is None and ident.isdigit():
        index = next((i for i, u in enumerate(mission.uavs) if int(u.sysid) == int(ident)), None)
    if index is None:
        names = ", ".join(f"{u.name} ({u.sysid})" for u in mission.uavs)
        raise ValueError(f"--fail {spec!r}: no vehicle {ident!r} in the mission ({names})")
    t0_txt, dash, t1_txt = when.partition("-")
    try:
        t0 = float(t0_txt)
        t1 = float(t1_txt) if dash else math.inf
    except ValueError:
        raise ValueError(f"--fail {spec!r}: times must be numbers of seconds") from None
    if not (math.isfinite(t0) and t0 >= 0.0 and t1 > t0):
        raise ValueError(f"--fail {spec!r}: expected 0 <= T0 < T1")
    return Failure(index, t0, t1)


def add_fault_arguments(p: Any) -> None:
    """``--signing-key``, ``--loss`` and ``--fail`` of ``standoff-sim``."""
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds the 32-byte key as 64 hex characters",
    )
    p.add_argument(
        "--signing-state",
        default=None,
        metavar="FILE",
        help="where the signing timestamp is reserved across restarts "
        "(default: KEYFILE.sim-timestamp.json)",
    )
    p.add_argument(
        "--loss", type=float, default=0.0, help="drop this fraction of frames each way (seeded)"
    )
    p.add_argument("--loss-seed", type=int, default=None, help="seed of the drops (default --seed)")
    p.add_argument(
        "--fail",
        action="append",
        default=[],
        metavar="ID@T0[-T1]",
        help="vehicle ID (name or system id) silent from mission time T0 to T1 (or for ever); "
        "repeatable",
    )


def fault_options(args: Any, mission: Mission) -> dict[str, Any]:
    """FleetConfig keywords of :func:`add_fault_arguments`' options (ValueError if bad)."""
    if not 0.0 <= float(args.loss) < 1.0:
        raise ValueError(f"--loss must be in [0, 1), got {args.loss}")
    key = None if args.signing_key is None else read_signing_key(args.signing_key)
    state = getattr(args, "signing_state", None)
    if key is not None and state is None:
        state = f"{args.signing_key}.sim-timestamp.json"
    return {
        "signing_key": key,
        "signing_state": state,
        "loss": float(args.loss),
        "loss_seed": args.loss_seed,
        "failures": tuple(parse_failure(f, mission) for f in args.fail),
    }


@dataclass
class FleetConfig:
    gcs_url: str
    seed: int = 0
    noise_sigma_rad: float | None = None
    speedup: float = 1.0
    duration_s: float | None = None  # None: the mission's duration
    truth_log: str | None = None
    slice_s: float = 0.25
    gcs_timeout_s: float = 5.0
    lockstep: bool = False
    lockstep_timeout_s: float = 1.0
    truth_every_steps: int = 20  # also write the truth log every so many steps
    signing_key: bytes | None = None  # MAVLink 2 signing (sign and require)
    signing_state: str | None = None  # file reserving the signing timestamp (None: wall clock)
    gcs_sysid: int = 255  # the only system whose commands and heartbeats are obeyed
    loss: float = 0.0  # fraction of frames dropped each way
    loss_seed: int | None = None  # None: seed
    failures: tuple[Failure, ...] = ()
    boot_offsets_s: tuple[float, ...] = ()  # per vehicle (empty: all 0)
    clock_drift_ppm: tuple[float, ...] = ()  # per vehicle (empty: all 0)
    latency_ms: tuple[float, float] = (0.0, 0.0)  # one-way, each frame, simulated ms
    airframe: str = "kinematic"  # sim_vehicles.airframe.AIRFRAMES
    autopilot: str | None = None  # "ardupilot" / "px4" for every UAV (None: each UAV's own)


class EmulatedFleet:
    """The emulator: :meth:`run` flies the mission until its duration or :meth:`stop`."""

    def __init__(self, mission: Mission, config: FleetConfig) -> None:
        self.mission = mission
        self.cfg = config
        dt = float(mission.params.dt_s)
        n_slices = round(dt / config.slice_s)
        if n_slices < 1 or abs(n_slices * config.slice_s - dt) > 1e-9:
            raise ValueError(f"slice_s {config.slice_s} must divide dt {dt}")
        self.dt_s = dt
        self.n_slices = n_slices
        self.world = SlicedWorld(
            mission,
            seed=config.seed,
            noise_sigma_rad=config.noise_sigma_rad,
            airframe=config.airframe,
        )
        self.frame = LocalFrame(mission.origin)
        duration = mission.params.duration_s if config.duration_s is None else config.duration_s
        self.n_steps = int(round(duration / dt)) + 1
        self.boot_unix_usec = int(time.time() * 1e6)
        if not 0.0 <= config.loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {config.loss}")
        for f in config.failures:
            if not 0 <= f.index < mission.n_uavs:
                raise ValueError(f"failure of unknown UAV index {f.index}")
        seed = config.seed if config.loss_seed is None else config.loss_seed
        self._loss_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1055]))
        signing = None
        if config.signing_key is not None:
            signing = Signing(bytes(config.signing_key), state_path=config.signing_state)
        n = mission.n_uavs
        self.boot_offsets_s = tuple(config.boot_offsets_s) or (0.0,) * n
        self.clock_drift_ppm = tuple(config.clock_drift_ppm) or (0.0,) * n
        if len(self.boot_offsets_s) != n or len(self.clock_drift_ppm) != n:
            raise ValueError(f"boot offsets and clock drifts need {n} values each")
        self._lat_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1A7]))
        self._out = DelayLine(self._tx_now)
        self._in = DelayLine(self._handle)
        self.vehicles: list[Vehicle] = []
        for i, spec in enumerate(mission.uavs):
            link = open_link(
                config.gcs_url, int(spec.sysid), int(mav.MAV_COMP_ID_AUTOPILOT1), signing=signing
            )
            v = Vehicle(i, int(spec.sysid), link, None)  # type: ignore[arg-type]
            v.autopilot = make_autopilot(
                config.autopilot or spec.autopilot,
                i,
                spec,
                self.world.kinematics,
                mission.origin,
                send_message=self._sender(v),
            )
            self.vehicles.append(v)
        self._stop = False
        self.sim_time_s = 0.0
        self._truth: dict[str, list[Any]] = {k: [] for k in _TRUTH_KEYS}
        self.on_step: Callable[[int, float], None] | None = None
        self.counters: dict[str, float] = {
            "lockstep_timeouts": 0,
            "late_wall_s": 0.0,
            "lost_tx": 0,  # frames dropped by --loss on the way out
            "lost_rx": 0,  # ... and on the way in
            "silent_tx": 0,  # frames not sent by a failed (silent) vehicle
            "silent_rx": 0,  # frames a silent vehicle did not hear
            "foreign_commands": 0,  # commands/GCS heartbeats from another system id: ignored
            "unsigned_commands": 0,  # unsigned commands on a signed link: ignored
        }

    # ---- control -------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        for v in self.vehicles:
            v.link.close()

    # ---- messages ------------------------------------------------------------------------------
    def _sender(self, v: Vehicle) -> Callable[[int], bool]:
        def send(msg_id: int) -> bool:
            msg = self._make(v, msg_id)
            if msg is None:
                return False
            return self._tx(v, msg)

        return send

    def _make(self, v: Vehicle, msg_id: int) -> MAVLinkMessage | None:
        i = v.index
        k = self.world.kinematics
        t = self.sim_time_s
        tau = self.clock_s(v)
        boot_ms = int(round(tau * 1e3)) & 0xFFFFFFFF
        own = v.autopilot.make(msg_id)  # HEARTBEAT, SYS_STATUS, ...: per autopilot
        if own is not None:
            return own
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return encode_enu_state(
                self.frame,
                boot_ms,
                k.position_m[i],
                float(k.heading_rad[i]),
                float(k.speed_mps[i]),
                float(k.climb_rate_mps[i]),
            )
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            w = float(k.turn_rate_radps[i])
            speed = float(k.speed_mps[i])
            roll = -math.atan2(speed * w, GRAVITY_MSS)  # coordinated turn; left turn = roll < 0
            pitch = math.asin(max(-1.0, min(1.0, float(k.climb_rate_mps[i]) / max(speed, 1.0))))
            yaw = float(wrap_pi(float(paper_to_compass(float(k.heading_rad[i])))))
            return mav.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, 0.0, 0.0, -w)
        if msg_id == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mav.MAVLink_system_time_message(
                self.boot_unix_usec + int(round(t * 1e6)), boot_ms
            )
        if msg_id == mav.MAVLINK_MSG_ID_TIMESYNC:
            return mav.MAVLink_timesync_message(int(round(tau * 1e9)), 0)
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            o = self.mission.origin
            return mav.MAVLink_home_position_message(
                int(round(o.lat_deg * 1e7)),
                int(round(o.lon_deg * 1e7)),
                int(round(o.alt_m * 1e3)),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                int(round(tau * 1e6)),
            )
        return None

    def clock_s(self, v: Vehicle) -> float:
        """Vehicle ``v``'s own boot clock (s) now."""
        i = v.index
        return vehicle_clock_s(self.boot_offsets_s[i], self.clock_drift_ppm[i], self.sim_time_s)

    def _latency_wall_s(self) -> float:
        lo, hi = self.cfg.latency_ms
        if hi <= 0.0:
            return 0.0
        d = float(self._lat_rng.uniform(lo, hi)) * 1e-3
        return d / self.cfg.speedup if self.cfg.speedup > 0.0 else d

    def silent(self, v: Vehicle) -> bool:
        """The vehicle is failed (silent) at the current simulated time."""
        return any(f.index == v.index and f.active(self.sim_time_s) for f in self.cfg.failures)

    def _dropped(self, v: Vehicle, way: str) -> bool:
        if self.silent(v):
            self.counters[f"silent_{way}"] += 1
            return True
        if self.cfg.loss > 0.0 and self._loss_rng.random() < self.cfg.loss:
            self.counters[f"lost_{way}"] += 1
            return True
        return False

    def _tx(self, v: Vehicle, msg: MAVLinkMessage, component: int | None = None) -> bool:
        """Send ``msg`` from ``v`` (as ``component`` of its system), unless lost or silent."""
        if self._dropped(v, "tx"):
            return True  # gone into the air
        d = self._latency_wall_s()
        if d > 0.0:
            self._out.push(time.monotonic() + d, v, msg, component)
            return True
        return self._tx_now(v, msg, component)

    def _tx_now(self, v: Vehicle, msg: MAVLinkMessage, component: int | None = None) -> bool:
        if component is None:
            return v.link.send(msg)
        return v.link.send_as(msg, v.sysid, component)

    def link_counters(self) -> dict[str, int]:
        """The vehicles' link counters, summed (unsigned, bad_signature, ... on receive)."""
        out: dict[str, int] = {}
        for v in self.vehicles:
            for k, n in v.link.counters.items():
                out[k] = out.get(k, 0) + int(n)
        return out

    def _send_heartbeats(self) -> None:
        for v in self.vehicles:
            self._tx(v, self._make(v, mav.MAVLINK_MSG_ID_HEARTBEAT))
            self._tx(v, self._make(v, mav.MAVLINK_MSG_ID_HOME_POSITION))
            self._tx(v, self._make(v, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE))  # in the air
            self._tx(
                v,
                mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    mav.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mav.MAV_STATE_ACTIVE,
                    3,
                ),
                SENSOR_COMPONENT,
            )

    def _send_telemetry(self) -> None:
        for v in self.vehicles:
            for mid in _TELEMETRY:
                self._tx(v, self._make(v, mid))

    def _send_scans(self, scans: tuple[Any, ...]) -> None:
        for v in self.vehicles:
            t_usec = int(round(self.clock_s(v) * 1e6))  # the payload stamps in its vehicle's clock
            sc = scans[v.index]
            msgs = scan_reports(v.link.mav, t_usec, v.scan_seq, sc)
            v.scan_seq = (v.scan_seq + 1) & 0xFFFFFFFF
            for m in msgs:
                self._tx(v, m, SENSOR_COMPONENT)

    # ---- receive -------------------------------------------------------------------------------
    def _handle(self, v: Vehicle, msg: MAVLinkMessage, now: float) -> None:
        t = msg.get_type()
        if t in _OBEYED or (t == "HEARTBEAT" and int(msg.type) == mav.MAV_TYPE_GCS):
            if int(msg.get_srcSystem()) != self.cfg.gcs_sysid:
                self.counters["foreign_commands"] += 1
                return
            if self.cfg.signing_key is not None and not getattr(msg, "_signed", False):
                self.counters["unsigned_commands"] += 1
                return
        if t == "HEARTBEAT":
            if int(msg.type) == mav.MAV_TYPE_GCS:
                v.gcs_last_hb_wall = now
                v.gcs_contact_wall = now
                v.failsafe = False
            return
        if t == "TIMESYNC":
            if int(msg.tc1) == 0:  # a request: answer with this vehicle's own clock
                self._tx(
                    v, mav.MAVLink_timesync_message(int(round(self.clock_s(v) * 1e9)), int(msg.ts1))
                )
            return
        if t in ("COMMAND_INT", "COMMAND_LONG") and v.autopilot.addressed_to_me(msg):
            v.gcs_contact_wall = now
        replies = v.autopilot.handle(msg)
        for r in replies:
            self._tx(v, r)
        if replies:
            v.autopilot.after_reply()

    def pump(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for incoming frames and handle everything available."""
        fds = {v.link.fileno(): v for v in self.vehicles}
        now = time.monotonic()
        self._out.flush(now)
        self._in.flush(now)
        for line in (self._out, self._in):
            due = line.next_due()
            if due is not None:
                timeout_s = min(timeout_s, due - now)
        try:
            ready, _, _ = select.select(list(fds), [], [], max(0.0, timeout_s))
        except (InterruptedError, OSError):
            return
        now = time.monotonic()
        for fd in ready:
            v = fds[fd]
            for msg in v.link.recv(0.0):
                if not self._dropped(v, "rx"):
                    d = self._latency_wall_s()
                    if d > 0.0:
                        self._in.push(now + d, v, msg, now + d)
                    else:
                        self._handle(v, msg, now)
        self._out.flush(now)
        self._in.flush(now)

    def _check_failsafe(self, now: float) -> None:
        for v in self.vehicles:
            if (
                v.gcs_last_hb_wall is not None
                and not v.failsafe
                and now - v.gcs_last_hb_wall > self.cfg.gcs_timeout_s
            ):
                v.failsafe = True
                v.failsafe_events += 1
                self.world.kinematics.loiter(v.autopilot.mask)

    def _gcs_alive(self, v: Vehicle, now: float) -> bool:
        return v.gcs_last_hb_wall is not None and now - v.gcs_last_hb_wall <= self.cfg.gcs_timeout_s

    def _gcs_contact(self, v: Vehicle, now: float) -> bool:
        """A GCS heartbeat or command was heard lately (lockstep waits only for such vehicles)."""
        return v.gcs_contact_wall is not None and now - v.gcs_contact_wall <= self.cfg.gcs_timeout_s

    def _commanded_since_mark(self, v: Vehicle) -> bool:
        acc = v.autopilot.accepted
        return all(acc[c] > v.mark.get(c, 0) for c in v.autopilot.guided_commands)

    # ---- truth ---------------------------------------------------------------------------------
    def _record_truth_start(self) -> None:
        w = self.world
        tr = self._truth
        tr["time_s"].append(w.time_s)
        tr["uav_position_m"].append(w.uav_position_m)
        tr["uav_heading_rad"].append(w.uav_heading_rad)
        tr["uav_speed_mps"].append(w.uav_speed_mps)
        tr["target_position_m"].append(w.target_position_m)
        tr["detected"].append(w.last_detected.copy())
        tr["soft_threat"].append(w.soft_threat)
        tr["mode"].append(np.array([v.autopilot.mode for v in self.vehicles], np.int64))
        tr["failsafe"].append(np.array([v.failsafe for v in self.vehicles], bool))
        tr["silent"].append(np.array([self.silent(v) for v in self.vehicles], bool))
        tr["uav_clock_s"].append(np.array([self.clock_s(v) for v in self.vehicles], float))

    def _record_truth_end(self) -> None:
        w = self.world
        self._truth["hard_incursion"].append(w.incursion_during_step | w.hard_incursion)

    def write_truth(self) -> None:
        path = self.cfg.truth_log
        if path is None:
            return
        k = len(self._truth["hard_incursion"])  # complete steps only
        s, n = self.mission.n_uavs, self.mission.n_targets
        shapes = {
            "time_s": (0,),
            "uav_position_m": (0, s, 3),
            "uav_heading_rad": (0, s),
            "uav_speed_mps": (0, s),
            "target_position_m": (0, n, 3),
            "detected": (0, s, n),
            "soft_threat": (0, s),
            "mode": (0, s),
            "failsafe": (0, s),
            "silent": (0, s),
            "hard_incursion": (0, s),
            "uav_clock_s": (0, s),
        }
        arrays: dict[str, Any] = {}
        for key, shape in shapes.items():
            rows = self._truth[key][:k]
            arrays[key] = np.asarray(rows) if rows else np.zeros(shape)
        arrays["dt_s"] = np.asarray(self.dt_s)
        arrays["seed"] = np.asarray(self.cfg.seed)
        arrays["sysid"] = np.array([v.sysid for v in self.vehicles], np.int64)
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, p)

    # ---- main loop -----------------------------------------------------------------------------
    def run(self) -> int:
        """Fly ``n_steps`` steps (the last one integrated too); returns the steps completed."""
        cfg = self.cfg
        h = cfg.slice_s
        paced = cfg.speedup > 0.0
        wall_base = time.monotonic()
        sim_base = 0.0
        next_hb_s = 0.0
        done = 0
        for k in range(self.n_steps):
            if self._stop:
                break
            w = self.world
            self.sim_time_s = w.time_s
            obs = w.observe()
            self._record_truth_start()
            if self.sim_time_s >= next_hb_s - 1e-9:
                self._send_heartbeats()
                next_hb_s += 1.0
            self._send_telemetry()
            self._send_scans(obs.scans)
            for v in self.vehicles:
                v.mark = dict(v.autopilot.accepted)
            w.begin_step()
            if self.on_step is not None:
                self.on_step(k, self.sim_time_s)
            for j in range(self.n_slices):
                # wait for this slice's wall deadline, handling commands as they come
                deadline = (
                    wall_base + (self.sim_time_s + h - sim_base) / cfg.speedup if paced else 0.0
                )
                lock_until = time.monotonic() + cfg.lockstep_timeout_s
                while not self._stop:
                    now = time.monotonic()
                    waiting = (
                        cfg.lockstep
                        and j == 0
                        and now < lock_until
                        and any(
                            v.autopilot.guided
                            and not self.silent(v)
                            # at t = 0 no GCS has been heard yet: wait for the first one too
                            and (
                                self._gcs_contact(v, now) or (k == 0 and v.gcs_contact_wall is None)
                            )
                            and not self._commanded_since_mark(v)
                            for v in self.vehicles
                        )
                    )
                    if not waiting and now >= deadline:
                        if cfg.lockstep and j == 0 and now >= lock_until:
                            self.counters["lockstep_timeouts"] += 1
                        break
                    left = max(deadline - now, 0.0)
                    if waiting:
                        left = min(max(left, 0.002), lock_until - now)
                    self.pump(min(left, 0.05))
                self.pump(0.0)
                now = time.monotonic()
                if paced and now - deadline > 0.2:  # fell behind (or held): do not rush
                    self.counters["late_wall_s"] += now - deadline
                    wall_base, sim_base = now, self.sim_time_s + h
                self._check_failsafe(now)
                w.advance_slice(h)
                self.sim_time_s = w.time_s + (j + 1) * h
                if j < self.n_slices - 1:
                    if self.sim_time_s >= next_hb_s - 1e-9:
                        self._send_heartbeats()
                        next_hb_s += 1.0
                    self._send_telemetry()
            w.end_step()
            self._record_truth_end()
            done += 1
            if cfg.truth_every_steps > 0 and done % cfg.truth_every_steps == 0:
                self.write_truth()
        self.write_truth()
        return done


_OBEYED = ("COMMAND_INT", "COMMAND_LONG", "SET_MODE")  # what only the GCS may send

_TELEMETRY = (
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME,
)

_TRUTH_KEYS = (
    "time_s",
    "uav_position_m",
    "uav_heading_rad",
    "uav_speed_mps",
    "target_position_m",
    "detected",
    "soft_threat",
    "mode",
    "failsafe",
    "silent",
    "hard_incursion",
    "uav_clock_s",
)


def load_truth(path: str | os.PathLike[str]) -> dict[str, FloatArray]:
    """Read a truth log written by :meth:`EmulatedFleet.write_truth` (arrays by name)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def install_signal_handlers(stop: Callable[[], None]) -> None:
    """SIGINT/SIGTERM call ``stop`` (the loop notices within one slice)."""

    def handler(signum: int, frame: Any) -> None:
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


__all__ = [
    "EmulatedFleet",
    "Failure",
    "FleetConfig",
    "parse_failure",
    "read_signing_key",
    "SENSOR_COMPONENT",
    "SlicedWorld",
    "install_signal_handlers",
    "load_truth",
]
