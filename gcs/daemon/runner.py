"""The daemon's loop: MAVLink in, one :class:`~gcs.pipeline.pipeline.Pipeline` step per scan time,
setpoints out. All the math is the pipeline's; this module only moves data.

Step k runs on the vehicles' clock: when the bucket of scan time t_k is ready
(:class:`~gcs.daemon.scans.ScanGatherer`), the fleet state is the telemetry of every online
vehicle interpolated to t_k, the scans' sensor positions likewise, and the commands of the step
go to every vehicle that is online and in GUIDED (the others are reported and not commanded, and
are inactive for the pipeline). Wall-clock jitter and the speedup of an emulator change nothing.

Per step the daemon log (:class:`GcsLog`, ``DIR/gcs_log.npz``) records the time, the fleet as
seen, the estimates, the one-step predictions, the assignment, the cases, the commands and the
latency from the arrival of the scan's last report to the setpoints leaving.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from gcs.daemon.scans import Bucket, ScanGatherer
from gcs.daemon.setpoints import Setpoint, SetpointSender
from gcs.daemon.vehicles import Event, VehicleRegistry
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_to_paper, paper_to_compass_deg
from gcs.link import Link, bound_address, open_link
from gcs.link.codec import PLANE_MODE_GUIDED, cmd_set_mode, gcs_heartbeat
from gcs.mission import Mission
from gcs.pipeline.pipeline import Pipeline
from gcs.types import BearingScan, FleetState, StepInput, StepOutput

FloatArray = NDArray[np.float64]
MAVLinkMessage = Any

GCS_SYSID = 255
GCS_COMPID = int(mav.MAV_COMP_ID_MISSIONPLANNER)


@dataclass
class DaemonConfig:
    mavlink_url: str
    out_dir: str | None = None
    duration_s: float | None = None  # stop after the step at this mission time (None: never)
    engage: bool = False
    scan_timeout_s: float = 0.5
    resend_s: float = 0.3
    max_tries: int = 5
    heartbeat_s: float = 1.0
    progress: bool = False
    sysid: int = GCS_SYSID
    compid: int = GCS_COMPID


def mission_with_alpha(mission: Mission, alpha: float | None) -> Mission:
    if alpha is None:
        return mission
    return replace(mission, params=replace(mission.params, alpha=float(alpha)))


def enu_z_to_relative_alt(frame: LocalFrame, position_m: FloatArray, z_m: float) -> float:
    """Height above home (origin) of the point at ENU z ``z_m`` above ``position_m``'s x, y."""
    _, _, h = frame.to_geodetic(float(position_m[0]), float(position_m[1]), float(z_m))
    return float(h) - frame.origin.alt_m


class GcsLog:
    """Per-step record of the daemon, written as ``gcs_log.npz`` (no pickle)."""

    KEYS = (
        "time_s",
        "fleet_position_m",
        "fleet_heading_rad",
        "fleet_speed_mps",
        "active",
        "estimate_m",
        "predicted_m",
        "assignment",
        "case",
        "n_sensors",
        "n_scans",
        "complete",
        "cmd_heading_rad",
        "cmd_speed_mps",
        "cmd_altitude_m",
        "latency_s",
        "pipeline_ms",
        "wait_s",
        "wall_s",
    )

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.rows: dict[str, list[Any]] = {k: [] for k in self.KEYS}
        self.meta: dict[str, Any] = {}

    def append(self, **row: Any) -> None:
        for k in self.KEYS:
            self.rows[k].append(row[k])

    def __len__(self) -> int:
        return len(self.rows["time_s"])

    def arrays(self) -> dict[str, Any]:
        s, n = self.mission.n_uavs, self.mission.n_targets
        empty = {
            "time_s": (0,),
            "fleet_position_m": (0, s, 3),
            "estimate_m": (0, n, 3),
            "predicted_m": (0, n, 3),
            "n_sensors": (0, n),
            "n_scans": (0,),
            "complete": (0,),
            "latency_s": (0,),
            "pipeline_ms": (0,),
            "wait_s": (0,),
            "wall_s": (0,),
        }
        out: dict[str, Any] = {}
        for k in self.KEYS:
            rows = self.rows[k]
            out[k] = np.asarray(rows) if rows else np.zeros(empty.get(k, (0, s)))
        out["meta_json"] = np.asarray(json.dumps(self.meta, default=_json_default))
        return out

    def save(self, path: str | os.PathLike[str]) -> None:
        p = Path(path)
        tmp = p.with_name(p.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **self.arrays())
        os.replace(tmp, p)


def load_gcs_log(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read ``gcs_log.npz``: (arrays by name, meta dict)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta_json"}
        meta = json.loads(str(z["meta_json"])) if "meta_json" in z.files else {}
    return arrays, meta


def _json_default(x: Any) -> Any:
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return str(x)


class Daemon:
    """The ground-station daemon for one mission (see module docs); :meth:`run` until stopped."""

    def __init__(
        self,
        mission: Mission,
        config: DaemonConfig,
        link: Link | None = None,
        out: IO[str] | None = None,
    ) -> None:
        self.mission = mission
        self.cfg = config
        self.out = out if out is not None else sys.stdout
        self.out_dir = Path(config.out_dir) if config.out_dir else None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        tlog = None if self.out_dir is None else self.out_dir / "flight.tlog"
        if link is None:
            link = open_link(config.mavlink_url, config.sysid, config.compid, tlog=tlog)
        elif tlog is not None:
            link.write_tlog(tlog)
        self.link = link
        self.frame = LocalFrame(mission.origin)
        self.registry = VehicleRegistry(mission)
        self.gatherer = ScanGatherer(self.registry, timeout_s=config.scan_timeout_s)
        self.setpoints = SetpointSender(link, config.resend_s, config.max_tries)
        self.pipeline = Pipeline(mission)
        self.log = GcsLog(mission)
        self.speed_min = np.array([u.speed_min_mps for u in mission.uavs], float)
        self.speed_max = np.array([u.speed_max_mps for u in mission.uavs], float)
        self._stop = False
        self._prev_pred = np.full((mission.n_targets, 3), np.nan)
        self._engage_tries: dict[int, int] = {}
        self._engage_last: dict[int, float] = {}
        self._next_hb = 0.0
        self.last_output: StepOutput | None = None
        # called after each step's setpoints left (so they add no latency), e.g. the status feed
        self.step_listeners: list[Callable[[StepInput, StepOutput], None]] = []
        self.close_hooks: list[Callable[[], None]] = []
        self.finished = False  # the duration was reached
        self.wall_start = time.perf_counter()

    # ---- control -------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop = True

    def info(self, text: str) -> None:
        print(f"standoff-gcs: {text}", file=sys.stderr, flush=True)

    # ---- loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        host, port = bound_address(self.link) if self.link.is_udp_server else ("", 0)
        if self.link.is_udp_server:
            print(f"listening {host}:{port}", file=self.out, flush=True)
        self.wall_start = time.perf_counter()
        linger_until: float | None = None
        try:
            while not self._stop:
                now = time.perf_counter()
                timeout = min(0.02, self.setpoints.next_due(now), max(0.0, self._next_hb - now))
                self.poll_once(timeout)
                if self.finished:
                    # give the last setpoints a moment to be acknowledged, then leave
                    if linger_until is None:
                        linger_until = time.perf_counter() + 0.5
                    if self.setpoints.pending() == 0 or time.perf_counter() >= linger_until:
                        break
        finally:
            self.close()
        return 0

    def poll_once(self, timeout_s: float) -> None:
        """One turn of the loop: receive, step what is ready, resend, heartbeat, engage."""
        msgs = self.link.recv(timeout_s)
        now = time.perf_counter()
        for msg in msgs:
            self.dispatch(msg, now)
        self.gatherer.poll(now)
        while not self.finished:
            bucket = self.gatherer.ready(now)
            if bucket is None:
                break
            self.step(bucket)
            now = time.perf_counter()
        self.setpoints.poll(now)
        if now >= self._next_hb:
            self.link.send(gcs_heartbeat())
            self._next_hb = now + self.cfg.heartbeat_s
        if self.cfg.engage:
            self._engage(now)

    def dispatch(self, msg: MAVLinkMessage, now: float) -> None:
        t = msg.get_type()
        if t == "BEARING_REPORT":
            if int(msg.get_srcSystem()) in self.registry.by_sysid:
                self.gatherer.add(msg, now)
            else:
                self.registry.rejected[
                    "unknown_system"
                    if int(msg.get_srcSystem()) not in self.registry.expected
                    else "undiscovered"
                ] += 1
            return
        if t == "COMMAND_ACK":
            if int(msg.get_srcSystem()) in self.registry.by_sysid:
                self.setpoints.on_ack(msg)
            return
        ev = self.registry.handle(msg, now)
        if ev is not None:
            self._event(ev, now)

    def _event(self, ev: Event, now: float) -> None:
        v = ev.vehicle
        mode = _mode_name(v.custom_mode)
        if ev.kind == "discovered":
            self.link.send(gcs_heartbeat())  # let it know a GCS is there straight away
            self.info(f"discovered system {v.sysid} as {v.name} (mode {mode})")
            if not v.guided:
                self.info(f"{v.name} (system {v.sysid}) is in {mode}, not GUIDED: not commanded")
            return
        old = _mode_name(ev.old_mode)
        if v.guided:
            self.info(f"{v.name} (system {v.sysid}) back in GUIDED from {old}: resending")
            self.setpoints.resend_last(v.sysid, now)
        elif ev.old_mode == PLANE_MODE_GUIDED:
            self.info(f"{v.name} (system {v.sysid}) left GUIDED for {mode}: not commanded")
            self.setpoints.cancel(v.sysid)

    def _engage(self, now: float) -> None:
        for v in self.registry.by_sysid.values():
            if v.sysid in self._engage_tries and v.guided:
                self._engage_tries[v.sysid] = 10**9  # engaged once; the operator decides after
            tries = self._engage_tries.get(v.sysid, 0)
            if v.guided and tries == 0:
                self._engage_tries[v.sysid] = 10**9
                continue
            if tries >= 10 or now - self._engage_last.get(v.sysid, -math.inf) < 1.0:
                continue
            self._engage_tries[v.sysid] = tries + 1
            self._engage_last[v.sysid] = now
            self.info(f"engaging {v.name} (system {v.sysid}): DO_SET_MODE GUIDED")
            self.link.send(cmd_set_mode(v.sysid, 1, PLANE_MODE_GUIDED))

    # ---- one step ------------------------------------------------------------------------------
    def build_input(self, bucket: Bucket, now: float) -> tuple[StepInput, list[int]]:
        """The pipeline input of one scan time, and the indices of the UAVs to command."""
        m = self.mission
        t = bucket.time_s
        s = m.n_uavs
        pos = np.full((s, 3), np.nan)
        hdg = np.full(s, np.nan)
        spd = np.full(s, np.nan)
        active = np.zeros(s, dtype=bool)
        commanded: list[int] = []
        for v in self.registry.online(now):
            st = v.state_at(t)
            if st is None:
                continue
            pos[v.index] = st.position_m
            hdg[v.index] = st.heading_rad
            spd[v.index] = st.speed_mps
            if v.guided:
                active[v.index] = True
                commanded.append(v.index)
        scans: list[BearingScan] = []
        for idx in sorted(bucket.scans):
            sc = bucket.scans[idx]
            sensor = self.registry.by_index(idx)
            st = None if sensor is None else sensor.state_at(sc.time_usec * 1e-6)
            if st is None:
                self.gatherer.counters["scan_without_position"] += 1
                continue
            scans.append(
                BearingScan(
                    uav_index=idx,
                    time_s=sc.time_usec * 1e-6,
                    sensor_position_m=st.position_m.copy(),
                    azimuth_rad=np.asarray(compass_to_paper(sc.azimuth_compass_rad), float),
                    elevation_rad=sc.elevation_rad.copy(),
                    sigma_az_rad=sc.azimuth_std_rad.copy(),
                    sigma_el_rad=sc.elevation_std_rad.copy(),
                )
            )
        fleet = FleetState(t, pos, hdg, spd, active)
        return StepInput(time_s=t, fleet=fleet, scans=tuple(scans)), commanded

    def step(self, bucket: Bucket) -> StepOutput:
        now = time.perf_counter()
        inp, commanded = self.build_input(bucket, now)
        t0 = time.perf_counter()
        out = self.pipeline.step(inp)
        t1 = time.perf_counter()
        cmd = out.commands
        for i in commanded:
            h, v, z = float(cmd.heading_rad[i]), float(cmd.speed_mps[i]), float(cmd.altitude_m[i])
            if not (math.isfinite(h) and math.isfinite(v) and math.isfinite(z)):
                continue
            sysid = int(self.mission.uavs[i].sysid)
            sp = Setpoint(
                heading_deg=float(paper_to_compass_deg(h)),
                airspeed_mps=float(np.clip(v, self.speed_min[i], self.speed_max[i])),
                altitude_rel_m=enu_z_to_relative_alt(self.frame, inp.fleet.position_m[i], z),
            )
            self.setpoints.send(sysid, sp, t1)
        sent = time.perf_counter()
        complete = all(sc.complete for sc in bucket.scans.values()) and self.gatherer._complete(
            bucket, now
        )
        self.log.append(
            time_s=inp.time_s,
            fleet_position_m=inp.fleet.position_m,
            fleet_heading_rad=inp.fleet.heading_rad,
            fleet_speed_mps=inp.fleet.speed_mps,
            active=inp.fleet.active,
            estimate_m=out.estimates.position_m,
            predicted_m=self._prev_pred,
            assignment=out.assignment,
            case=out.commands.case,
            n_sensors=out.estimates.n_sensors,
            n_scans=len(inp.scans),
            complete=complete,
            cmd_heading_rad=cmd.heading_rad,
            cmd_speed_mps=cmd.speed_mps,
            cmd_altitude_m=cmd.altitude_m,
            latency_s=sent - bucket.last_rx,
            pipeline_ms=(t1 - t0) * 1e3,
            wait_s=bucket.last_rx - bucket.first_rx,
            wall_s=sent - self.wall_start,
        )
        self._prev_pred = np.asarray(out.estimates.predicted_position_m, float).copy()
        self.last_output = out
        for listener in self.step_listeners:
            try:
                listener(inp, out)
            except Exception as exc:  # a listener never stops the flight
                self.gatherer.counters["listener_errors"] += 1
                self.info(f"step listener failed: {exc!r}")
        if self.cfg.progress:
            print(f"progress {inp.time_s:.3f} {len(self.log)}", file=self.out, flush=True)
        if self.out_dir is not None and len(self.log) % 50 == 0:
            self.save()
        if self.cfg.duration_s is not None and inp.time_s >= self.cfg.duration_s - 1e-6:
            self.finished = True
        return out

    # ---- output --------------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        return {
            "link": dict(self.link.counters),
            "rejected": dict(self.registry.rejected),
            "scans": dict(self.gatherer.counters),
            "assembler": dict(self.gatherer.assembler.counters),
            "setpoints": dict(self.setpoints.counters),
            "steps": len(self.log),
            "wall_s": time.perf_counter() - self.wall_start,
            "vehicles": {
                str(v.sysid): {"uav": v.name, "mode": v.custom_mode}
                for v in self.registry.by_sysid.values()
            },
        }

    def save(self) -> None:
        if self.out_dir is None:
            return
        self.log.meta = {"mission": self.mission.name, "counters": self.counters()}
        self.log.save(self.out_dir / "gcs_log.npz")

    def close(self) -> None:
        try:
            self.save()
        finally:
            self.link.close()
            for hook in self.close_hooks:
                try:
                    hook()
                except Exception as exc:
                    self.info(f"close hook failed: {exc!r}")


_MODES = {0: "MANUAL", 10: "AUTO", 11: "RTL", 12: "LOITER", 15: "GUIDED"}


def _mode_name(mode: int | None) -> str:
    if mode is None:
        return "unknown"
    return _MODES.get(mode, f"mode {mode}")
