"""The daemon's loop: MAVLink in, one :class:`~gcs.pipeline.pipeline.Pipeline` step per scan time,
setpoints out. All the math is the pipeline's; this module only moves data.

Steps run on the ground station's mission clock: every vehicle's own boot clock is mapped onto
the fleet clock (:class:`gcs.daemon.clock.FleetClock`: TIMESYNC, broadcast every 0.25 s, and
arrival times), and mission time is the fleet clock minus its value at the first step (t = 0 at
the first step; ``duration_s`` counts mission time). When the bucket of fleet time F_k is ready
(:class:`~gcs.daemon.scans.ScanGatherer`), the fleet state is the telemetry of every online
vehicle interpolated to F_k in that vehicle's own clock, each scan's sensor position is its
vehicle's telemetry at the scan's own stamp, and the commands of the step
go to every vehicle that is online and in GUIDED (the others are reported and not commanded, and
are inactive for the pipeline). Wall-clock jitter and the speedup of an emulator change nothing.

Per step the daemon log (:class:`~gcs.daemon.gcs_log.GcsLog`: ``DIR/gcs_log.chunks`` appended
in chunks by a writer thread while flying, ``DIR/gcs_log.npz`` when the daemon stops) records the
time, the fleet as seen, the estimates, the one-step predictions, the assignment, the cases, the
commands and the latency from the arrival of the scan's last report to the setpoints leaving.
``DIR/flight.tlog`` is rotated by size (``tlog_max_bytes``).

Strangers: the link records routes only for the mission's system ids and sends the GCS heartbeat
only to discovered vehicles (:mod:`gcs.link.connection`); a vehicle's mode changes are acted on
(logged, setpoints resent) in a burst of :data:`MODE_EVENT_BURST`, then at most once per
``mode_event_min_s`` wall seconds; the changes beyond are counted
(``events["mode_changes_suppressed"]``) and the newest state acted on a period later. With
signing, the outgoing timestamp is reserved in ``DIR/signing-timestamp.json``
(:mod:`gcs.link.signing`).

Hostile links (see :mod:`gcs.daemon.vehicles` and :mod:`gcs.daemon.scans` for the checks):
every decoded message goes through :meth:`Daemon.dispatch`, which either takes it (counted by
type in ``received``) or refuses it (counted by reason in ``rejected``); frames the link refuses
(``malformed``, ``bad_crc``, ``unknown_id``, ``unsigned``, ``bad_signature``) are counted by the
link. :meth:`Daemon.rejections` merges both. With ``signing_key`` the link requires and checks
MAVLink 2 signatures (:mod:`gcs.link.signing`) and signs everything it sends.

Link loss: a vehicle heard of nothing acceptable for ``lost_after_s`` wall seconds is lost: it
is inactive for the pipeline (the allocation re-runs without it; with fewer UAVs than N*K the
allocator covers targets in mission order, K each, see :mod:`gcs.pipeline.allocation`) and its
setpoints are cancelled; it rejoins with its next accepted report. ``counters()`` reports
``lost``, ``degraded`` and ``uncovered_targets``.

Restart: with ``out_dir`` the daemon checkpoints after every step (:mod:`gcs.daemon.checkpoint`,
fsynced, before the ``progress`` line; it carries the log rows not yet on disk) and, started
again with the same mission and folder, resumes from it: the pipeline's state, the last step's
time (older reports are stale), the vehicle map and the log so far, every reported step kept.
If the vehicles' clock turns out to be older than the checkpoint (the fleet restarted), the
checkpoint is dropped and the mission rebuilt from fresh reports.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from gcs.daemon.checkpoint import FILE_NAME as CHECKPOINT_NAME
from gcs.daemon.checkpoint import load_checkpoint, save_checkpoint
from gcs.daemon.gcs_log import GcsLog, load_gcs_log  # noqa: F401 - re-exported
from gcs.daemon.problems import STEP_LATE_S, UNKNOWN_QUIET_S, Problems
from gcs.daemon.scans import Bucket, ScanGatherer
from gcs.daemon.setpoints import Setpoint, SetpointSender
from gcs.daemon.stdout_lines import listening_line, progress_line
from gcs.daemon.vehicles import Event, VehicleRegistry, VehicleState
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame, compass_to_paper, paper_to_compass_deg
from gcs.link import Link, Signing, bound_address, open_link
from gcs.link.autopilots import ARDUPILOT, cmd_engage, is_guided, mode_name
from gcs.link.codec import gcs_heartbeat
from gcs.mission import Mission
from gcs.pipeline.pipeline import Pipeline
from gcs.types import BearingScan, FleetState, StepInput, StepOutput

FloatArray = NDArray[np.float64]
MAVLinkMessage = Any

log = logging.getLogger(__name__)

LINK_REJECTS = ("malformed", "bad_crc", "unknown_id", "unsigned", "bad_signature")
GCS_SYSID = 255
SIGNING_STATE_NAME = "signing-timestamp.json"
MODE_EVENT_BURST = 3  # mode changes of one vehicle acted on at once before the rate limit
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
    signing_key: bytes | None = None  # 32 bytes: require signed frames and sign what is sent
    lost_after_s: float | None = None  # wall s of silence before a vehicle is lost (None: mission)
    future_s: float | None = None  # reports this far past the fleet's consensus are refused
    # (None: one step)
    reorder_s: float = 10.0  # telemetry this far behind the newest sample is stale (else reboot)
    checkpoint: bool = True  # write/resume DIR/checkpoint.npz (needs out_dir)
    log_every_steps: int = 10  # append a chunk to DIR/gcs_log.chunks every so many steps
    timesync_s: float = 0.25  # TIMESYNC request broadcast period (wall s)
    mission_path: str | None = None  # recorded in gcs_log's meta, for scoring the run later
    tlog_max_bytes: int | None = 100 * 1024 * 1024  # rotate DIR/flight.tlog at this size
    mode_event_min_s: float = 1.0  # act on one vehicle's mode changes at most this often


def mission_with_alpha(mission: Mission, alpha: float | None) -> Mission:
    if alpha is None:
        return mission
    return replace(mission, params=replace(mission.params, alpha=float(alpha)))


def enu_z_to_relative_alt(
    frame: LocalFrame, position_m: FloatArray, z_m: float, home_amsl_m: float | None = None
) -> float:
    """Height above the vehicle's home (m) of the point at ENU z ``z_m`` above ``position_m``'s
    x, y: its AMSL altitude minus ``home_amsl_m`` (the vehicle's HOME_POSITION altitude, AMSL),
    or minus the mission origin's altitude while no HOME_POSITION was heard."""
    _, _, h = frame.to_geodetic(float(position_m[0]), float(position_m[1]), float(z_m))
    home = frame.origin.alt_m if home_amsl_m is None else float(home_amsl_m)
    return float(h) - home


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
            signing = None
            if config.signing_key is not None:
                state = None if self.out_dir is None else str(self.out_dir / SIGNING_STATE_NAME)
                signing = Signing(bytes(config.signing_key), state_path=state)
            link = open_link(
                config.mavlink_url,
                config.sysid,
                config.compid,
                signing=signing,
                tlog=tlog,
                tlog_max_bytes=config.tlog_max_bytes,
            )
        elif tlog is not None:
            link.write_tlog(tlog, max_bytes=config.tlog_max_bytes)
        self.link = link
        # per-sender state only for the mission's systems; heartbeats only to discovered ones
        link.allowed_systems = frozenset(int(u.sysid) for u in mission.uavs)
        link.broadcast_filter = self._discovered
        self.frame = LocalFrame(mission.origin)
        self.registry = VehicleRegistry(
            mission, config.lost_after_s, future_s=config.future_s, reorder_s=config.reorder_s
        )
        self.gatherer = ScanGatherer(self.registry, timeout_s=config.scan_timeout_s)
        self.registry.clock.timesync_s = config.timesync_s
        self.setpoints = SetpointSender(
            link, config.resend_s, config.max_tries, autopilot_of=self._autopilot_of
        )
        self.pipeline = Pipeline(mission)
        self.log = GcsLog(mission, self.out_dir, chunk_rows=config.log_every_steps)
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
        self.received: Counter[str] = Counter()  # accepted messages by type
        self.events: Counter[str] = Counter()  # lost, rejoined, resumed, step_error ...
        self._online: dict[int, bool] = {}
        self.restart: dict[str, Any] | None = None  # what resuming from a checkpoint did
        self._resume_pending = False
        self._restarts: list[dict[str, Any]] = []
        # what is wrong now, said once when it starts and once when it ends (gcs.daemon.problems)
        self.problems = Problems(log)
        self.late_s = STEP_LATE_S
        self._unknown_heard: dict[int, float] = {}  # unknown system id -> wall time last heard
        self._handler_errors: set[str] = set()  # message types whose handler failed
        self.epoch_f: float | None = None  # fleet-clock time of mission time 0 (the first step)
        self._mode_acted: dict[int, tuple[float, float]] = {}  # sysid -> (tokens, when)
        self._mode_due: dict[int, float] = {}  # sysid -> when a suppressed change is acted on
        if self.out_dir is not None and config.checkpoint:
            self._resume()
        if self.restart is None:
            self.log.start_fresh()

    # ---- control -------------------------------------------------------------------------------
    def _autopilot_of(self, sysid: int) -> str | None:
        v = self.registry.by_sysid.get(sysid)
        return None if v is None else v.autopilot

    def stop(self) -> None:
        self._stop = True

    def _discovered(self, sysid: int) -> bool:
        return sysid in self.registry.by_sysid

    def info(self, text: str, level: int = logging.INFO, exc: bool = False, **fields: Any) -> None:
        """Log ``text`` (``fields``: extras such as sysid, uav, t_s; ``exc``: attach the
        traceback of the exception being handled)."""
        log.log(level, text, extra=fields, exc_info=exc)

    def mission_time_s(self) -> float:
        """The daemon's mission time: the last step's time (0 before the first)."""
        t = self.log.rows["time_s"]  # the newest rows in memory (may be flushed to a chunk)
        return float(t[-1]) if t else float(getattr(self, "_t_last", 0.0))

    # ---- loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        host, port = bound_address(self.link) if self.link.is_udp_server else ("", 0)
        if self.link.is_udp_server:
            print(listening_line(host, port), file=self.out, flush=True)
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
        self.advance(now)

    def receive(self, data: bytes, now: float, addr: tuple[str, int] | None = None) -> int:
        """Feed raw bytes (one datagram) through the link's parser and :meth:`dispatch`;
        returns how many messages were decoded. Never raises on bad input."""
        msgs = self.link.feed(data, addr)
        for msg in msgs:
            self.dispatch(msg, now)
        return len(msgs)

    def advance(self, now: float) -> None:
        """Everything of a loop turn after receiving: lost vehicles, steps, resends, heartbeat."""
        self._check_links(now)
        if self._resume_pending:
            self._check_resume(now)
        self.gatherer.poll(now)
        while not self.finished:
            bucket = self.gatherer.ready(now)
            if bucket is None:
                break
            try:
                self.step(bucket)
            except Exception as exc:  # one bad step must not ground the fleet
                self.events["step_error"] += 1
                self.info(
                    f"step at t={bucket.time_s:.3f} s failed: {exc!r}",
                    logging.ERROR,
                    exc=True,
                    t_s=float(bucket.time_s),
                )
                self.problems.raise_(
                    "step_failed",
                    None,
                    f"step at t={bucket.time_s:.1f} s failed: {exc!r}",
                    float(bucket.time_s),
                )
            now = time.perf_counter()
        if self._mode_due:
            self._mode_catch_up(now)
        self.setpoints.poll(now)
        clock = self.registry.clock
        if self.registry.by_sysid:
            ts1 = clock.request(now)
            if ts1 is not None:
                self.link.send(mav.MAVLink_timesync_message(0, ts1))
        for sysid in clock.unsynced(now):
            v = self.registry.by_sysid.get(sysid)
            why = (
                f"no consistent clock estimate after {clock.sync_timeout_s:.0f} s "
                f"(status {clock.status(now).get(sysid)})"
            )
            if v is not None:  # the clock_unsynced problem, said once (gcs.daemon.problems)
                self.clock_sync(v, False, why)
            else:
                log.warning("system %d cannot be synchronised: %s", sysid, why)
        if now >= self._next_hb:
            self.link.send(gcs_heartbeat())
            self._next_hb = now + self.cfg.heartbeat_s
        if self.cfg.engage:
            self._engage(now)

    def dispatch(self, msg: MAVLinkMessage, now: float) -> str | None:
        """Take or refuse one decoded message; returns the reason it was refused (None: taken).

        Every call counts exactly once: in ``received[type]``, in ``rejected[reason]``, or (a
        mission vehicle heard before its HEARTBEAT) in the registry's ``ignored[reason]``.
        """
        reg = self.registry
        reg.last_rejected = None
        try:
            reason = self._dispatch(msg, now)
        except Exception as exc:  # a message must never stop the daemon
            kind = str(msg.get_type())
            first = kind not in self._handler_errors  # said once per type, then at debug
            self._handler_errors.add(kind)
            self.info(
                f"message {kind} refused: {exc!r}"
                + (" (further ones at debug level, counted as handler_error)" if first else ""),
                logging.WARNING if first else logging.DEBUG,
                exc=log.isEnabledFor(logging.DEBUG),
                sysid=_src_system(msg),
            )
            reason = "handler_error"
        if reason is not None:
            if reason == "undiscovered":  # ordinary traffic heard before its HEARTBEAT
                reg.ignore(reason)
            else:
                reg.reject(reason)
        elif reg.last_rejected is not None:
            reason = reg.last_rejected
        if reason == "unknown_system":
            self._unknown_system(msg, now)
        if reason is not None:
            return reason
        self.received[str(msg.get_type())] += 1
        return None

    def _dispatch(self, msg: MAVLinkMessage, now: float) -> str | None:
        t = msg.get_type()
        sysid = int(msg.get_srcSystem())
        if t == "BEARING_REPORT":
            if sysid not in self.registry.by_sysid:
                return "unknown_system" if sysid not in self.registry.expected else "undiscovered"
            reason = self.gatherer.add(msg, now)
            if reason is None:
                v = self.registry.by_sysid[sysid]
                v.last_heard_wall = now
            return reason
        if t == "COMMAND_ACK":
            if sysid not in self.registry.by_sysid:
                return "unknown_system" if sysid not in self.registry.expected else "undiscovered"
            self.setpoints.on_ack(msg)
            return None
        ev = self.registry.handle(msg, now)
        if ev is not None:
            self._event(ev, now)
        return None

    def rejections(self) -> dict[str, int]:
        """Every refused input by reason: the link's frame checks and the daemon's own."""
        out = {k: int(self.link.counters.get(k, 0)) for k in LINK_REJECTS}
        for k, v in self.registry.rejected.items():
            out[k] = out.get(k, 0) + int(v)
        return out

    def _unknown_system(self, msg: MAVLinkMessage, now: float) -> None:
        sysid = _src_system(msg)
        if sysid is None:
            return
        first = sysid not in self._unknown_heard
        self._unknown_heard[sysid] = now
        if first or not self.problems.is_open("unknown_system", f"system {sysid}"):
            self.problems.raise_(
                "unknown_system",
                f"system {sysid}",
                f"unknown system {sysid} is talking (not in the mission): its frames are refused",
                self.mission_time_s(),
                sysid=sysid,
            )

    def _check_links(self, now: float) -> None:
        t_s = self.mission_time_s()
        for sysid, heard in list(self._unknown_heard.items()):
            if now - heard > UNKNOWN_QUIET_S:
                del self._unknown_heard[sysid]
                self.problems.clear("unknown_system", f"system {sysid}", t_s, "silent since")
        if self.finished or self._stop:
            return  # the mission is flown: vehicles going quiet now are not lost
        for v in self.registry.by_sysid.values():
            online = v.online(now, self.registry.lost_after_s)
            was = self._online.get(v.sysid)
            self._online[v.sysid] = online
            if was is None or was == online:
                continue
            if online:
                self.events["rejoined"] += 1
                self.info(
                    f"{v.name} (system {v.sysid}) heard again: rejoins the allocation",
                    sysid=v.sysid,
                    uav=v.name,
                    t_s=t_s,
                )
                self.problems.clear("vehicle_lost", v.name, t_s, "heard again", sysid=v.sysid)
            else:
                self.events["lost"] += 1
                self.setpoints.cancel(v.sysid)
                self.problems.raise_(
                    "vehicle_lost",
                    v.name,
                    f"{v.name} (system {v.sysid}) silent for {self.registry.lost_after_s:g} s: "
                    "lost, allocation re-runs without it",
                    t_s,
                    sysid=v.sysid,
                    uav=v.name,
                )

    def _event(self, ev: Event, now: float) -> None:
        v = ev.vehicle
        mode = _mode_name(v.custom_mode, v.autopilot)
        t_s = self.mission_time_s()
        ids: dict[str, Any] = {"sysid": v.sysid, "uav": v.name}
        if ev.kind == "discovered":
            self.link.send(gcs_heartbeat())  # let it know a GCS is there straight away
            ap = v.autopilot or "unknown autopilot"
            self.info(
                f"discovered system {v.sysid} as {v.name} ({ap}, mode {mode})", t_s=t_s, **ids
            )
            if not v.guided:
                self.problems.raise_(
                    "not_guided",
                    v.name,
                    f"{v.name} (system {v.sysid}) is in {mode}, not GUIDED: not commanded",
                    t_s,
                    **ids,
                )
            return
        if not v.guided:
            self.setpoints.cancel(v.sysid)  # never command a vehicle out of GUIDED (sends nothing)
        if not self._mode_token(v.sysid, now):
            # a vehicle toggling modes (or someone forging its heartbeats): act once per period
            self.events["mode_changes_suppressed"] += 1
            self._mode_due.setdefault(v.sysid, now + self.cfg.mode_event_min_s)
            return
        old = _mode_name(ev.old_mode, v.autopilot)
        if v.guided:
            self.info(
                f"{v.name} (system {v.sysid}) back in GUIDED from {old}: resending", t_s=t_s, **ids
            )
            self.problems.clear("not_guided", v.name, t_s, "back in GUIDED", **ids)
            self.setpoints.resend_last(v.sysid, now)
        elif is_guided(v.autopilot, ev.old_mode):
            self.problems.raise_(
                "not_guided",
                v.name,
                f"{v.name} (system {v.sysid}) left GUIDED for {mode}: not commanded",
                t_s,
                **ids,
            )
            self.setpoints.cancel(v.sysid)
        else:
            self.info(f"{v.name} (system {v.sysid}) mode {old} -> {mode}", t_s=t_s, **ids)

    def clock_sync(self, v: VehicleState, synced: bool, why: str = "") -> None:
        """Hook for the per-vehicle clock synchronisation (see gcs.daemon.problems,
        ``clock_unsynced``): call it whenever vehicle ``v``'s clock mapping onto the mission
        clock is lost (``synced=False``, ``why`` says how) or found again (``synced=True``);
        the problem is said once when it starts and once when it ends."""
        t_s = self.mission_time_s()
        if synced:
            self.problems.clear("clock_unsynced", v.name, t_s, why, sysid=v.sysid, uav=v.name)
            return
        msg = f"{v.name} (system {v.sysid}): clock cannot be synchronised" + (
            f" ({why})" if why else ""
        )
        self.problems.raise_("clock_unsynced", v.name, msg, t_s, sysid=v.sysid, uav=v.name)

    def _mode_token(self, sysid: int, now: float) -> bool:
        """Token bucket per vehicle: a burst of MODE_EVENT_BURST mode changes is acted on at
        once (an operator switching out and back), then one per ``mode_event_min_s``."""
        period = max(self.cfg.mode_event_min_s, 1e-9)
        tokens, last = self._mode_acted.get(sysid, (float(MODE_EVENT_BURST), now))
        tokens = min(float(MODE_EVENT_BURST), tokens + (now - last) / period)
        if tokens < 1.0:
            self._mode_acted[sysid] = (tokens, now)
            return False
        self._mode_acted[sysid] = (tokens - 1.0, now)
        return True

    def _mode_catch_up(self, now: float) -> None:
        """Act on the newest mode of vehicles whose changes were suppressed, once due."""
        for sysid, due in list(self._mode_due.items()):
            if now < due:
                continue
            del self._mode_due[sysid]
            v = self.registry.by_sysid.get(sysid)
            if v is None:
                continue
            if v.guided:
                self.info(f"{v.name} (system {sysid}) in GUIDED after mode changes: resending")
                self.setpoints.resend_last(sysid, now)
            else:
                mode = _mode_name(v.custom_mode, v.autopilot)
                self.info(f"{v.name} (system {sysid}) in {mode}: not commanded")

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
            ap = v.autopilot or ARDUPILOT
            target = "GUIDED_COURSE" if ap != ARDUPILOT else "GUIDED"
            self.info(
                f"engaging {v.name} (system {v.sysid}, {ap}): DO_SET_MODE {target}",
                sysid=v.sysid,
                uav=v.name,
            )
            self.link.send(cmd_engage(ap, v.sysid, 1))

    # ---- one step ------------------------------------------------------------------------------
    def build_input(self, bucket: Bucket, now: float) -> tuple[StepInput, list[int]]:
        """The pipeline input of one scan time, and the indices of the UAVs to command."""
        m = self.mission
        clock = self.registry.clock
        if self.epoch_f is None:
            self.epoch_f = bucket.time_s
        t = bucket.time_s - self.epoch_f
        s = m.n_uavs
        pos = np.full((s, 3), np.nan)
        hdg = np.full(s, np.nan)
        spd = np.full(s, np.nan)
        vg = np.full((s, 2), np.nan)  # ground velocity and reported wind (gcs.pipeline.wind)
        wind = np.full((s, 2), np.nan)
        active = np.zeros(s, dtype=bool)
        commanded: list[int] = []
        for v in self.registry.online(now):
            tau = clock.to_vehicle(v.sysid, bucket.time_s)
            st = None if tau is None else v.state_at(tau)
            if st is None:
                continue
            pos[v.index] = st.position_m
            hdg[v.index] = st.heading_rad
            spd[v.index] = st.speed_mps
            if st.ground_velocity_mps is not None:
                vg[v.index] = st.ground_velocity_mps
            if v.wind_mps is not None:
                wind[v.index] = v.wind_mps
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
            f_scan = bucket.fleet_time_s.get(idx, bucket.time_s)
            scans.append(
                BearingScan(
                    uav_index=idx,
                    time_s=f_scan - self.epoch_f,
                    sensor_position_m=st.position_m.copy(),
                    azimuth_rad=np.asarray(compass_to_paper(sc.azimuth_compass_rad), float),
                    elevation_rad=sc.elevation_rad.copy(),
                    sigma_az_rad=sc.azimuth_std_rad.copy(),
                    sigma_el_rad=sc.elevation_std_rad.copy(),
                )
            )
        fleet = FleetState(t, pos, hdg, spd, active, vg, wind)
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
            veh = self.registry.by_sysid.get(sysid)
            home = None if veh is None else veh.home_amsl_m
            rel = enu_z_to_relative_alt(self.frame, inp.fleet.position_m[i], z, home)
            course = None if cmd.course_rad is None else float(cmd.course_rad[i])
            if course is not None and math.isfinite(course):
                h = course  # the course over ground the guidance planned (wind-aware)
            sp = Setpoint(
                heading_deg=float(paper_to_compass_deg(h)),
                airspeed_mps=float(np.clip(v, self.speed_min[i], self.speed_max[i])),
                altitude_rel_m=rel,
                # above the vehicle's own home (HOME_POSITION), else the mission origin
                altitude_amsl_m=rel + (self.frame.origin.alt_m if home is None else home),
                course=course is not None and math.isfinite(course),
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
            fleet_clock_s=bucket.time_s,
            scan_clock_s=np.array(
                [
                    bucket.scans[i].time_usec * 1e-6 if i in bucket.scans else np.nan
                    for i in range(self.mission.n_uavs)
                ]
            ),
        )
        self._prev_pred = np.asarray(out.estimates.predicted_position_m, float).copy()
        self.last_output = out
        self._step_problems(inp.time_s, bool(complete), sent - bucket.last_rx, out)
        for listener in self.step_listeners:
            try:
                listener(inp, out)
            except Exception as exc:  # a listener never stops the flight
                self.gatherer.counters["listener_errors"] += 1
                self.info(f"step listener failed: {exc!r}", logging.ERROR, exc=True, t_s=inp.time_s)
        if self._resume_pending:
            self._resume_pending = False
            if self.restart is not None:
                self.restart["first_step_s"] = inp.time_s
                self.info(
                    f"resumed: first step at t={inp.time_s:.1f} s "
                    f"(checkpoint t={self.restart['checkpoint_s']:.1f} s)"
                )
        if self.out_dir is not None and self.cfg.checkpoint:
            self.write_checkpoint()
        if self.cfg.progress:  # after the checkpoint: a step reported is a step kept
            print(progress_line(inp.time_s, len(self.log)), file=self.out, flush=True)
        self.log.maybe_flush()  # the writer thread appends the chunk
        tol = self.gatherer.tol_s
        if self.cfg.duration_s is not None and inp.time_s >= self.cfg.duration_s - tol:
            self.finished = True
        return out

    def _step_problems(self, t_s: float, complete: bool, latency_s: float, out: StepOutput) -> None:
        """The problems one step shows: incomplete, late, coverage (and the end of a failure)."""
        self._t_last = float(t_s)
        pr = self.problems
        pr.clear("step_failed", None, t_s, "the next step succeeded")
        pr.streak(
            "step_incomplete",
            not complete,
            f"step at t={t_s:.1f} s ran without every scan (scan timeout "
            f"{self.cfg.scan_timeout_s:g} s)",
            t_s,
        )
        pr.streak(
            "step_late",
            latency_s > self.late_s,
            f"step at t={t_s:.1f} s: setpoints left {latency_s:.2f} s after its last report "
            f"(over {self.late_s:g} s)",
            t_s,
        )
        m = self.mission
        a = np.asarray(out.assignment)
        counts = np.bincount(a[a >= 0], minlength=m.n_targets)
        k = int(m.params.coverage_k)
        uncovered: dict[str | None, str] = {}
        degraded: dict[str | None, str] = {}
        for i, tgt in enumerate(m.targets):
            c = int(counts[i])
            if c == 0:
                uncovered[tgt.name] = f"target {tgt.name} has no UAV following it (K={k})"
            elif c < k:
                degraded[tgt.name] = f"target {tgt.name} followed by {c} of K={k} UAVs"
        pr.sync("target_uncovered", uncovered, t_s)
        pr.sync("coverage_degraded", degraded, t_s)

    # ---- output --------------------------------------------------------------------------------
    def coverage(self) -> tuple[list[str], list[str]]:
        """(lost vehicle names, names of the targets the last step left without K followers)."""
        reg = self.registry
        now = time.perf_counter()
        lost = [v.name for v in reg.by_sysid.values() if not v.online(now, reg.lost_after_s)]
        uncovered: list[str] = []
        out = self.last_output
        if out is not None:
            a = np.asarray(out.assignment)
            n = self.mission.n_targets
            counts = np.bincount(a[a >= 0], minlength=n)
            k = self.mission.params.coverage_k
            uncovered = [self.mission.targets[i].name for i in range(n) if counts[i] < k]
        return lost, uncovered

    def counters(self) -> dict[str, Any]:
        now = time.perf_counter()
        lost, uncovered = self.coverage()
        return {
            "link": dict(self.link.counters),
            "rejected": dict(self.registry.rejected),
            "ignored": dict(self.registry.ignored),
            "received": dict(self.received),
            "events": dict(self.events)
            | dict(self.registry.events)
            | {"fleet_clock_reset": self.registry.clock.events.get("fleet_clock_reset", 0)},
            "scans": dict(self.gatherer.counters),
            "assembler": dict(self.gatherer.assembler.counters),
            "setpoints": dict(self.setpoints.counters),
            "steps": len(self.log),
            "wall_s": time.perf_counter() - self.wall_start,
            "lost": lost,
            "degraded": bool(uncovered),
            "uncovered_targets": uncovered,
            "restarts": list(self._restarts) + ([self.restart] if self.restart else []),
            "vehicles": {
                str(v.sysid): {
                    "uav": v.name,
                    "mode": v.custom_mode,
                    "mode_name": _mode_name(v.custom_mode, v.autopilot),
                    "autopilot": v.autopilot,
                }
                for v in self.registry.by_sysid.values()
            },
            "problems": self.problems.active(),
            "clocks": self.clock_status(now),
        }

    def clock_status(self, now: float) -> dict[str, dict[str, Any]]:
        """Per UAV name: its clock's offset from the ground station (s), drift (ppm), sync."""
        st = self.registry.clock.status(now)
        out: dict[str, dict[str, Any]] = {}
        for v in self.registry.by_sysid.values():
            if v.sysid in st:
                out[v.name] = st[v.sysid]
        return out

    def save(self) -> None:
        """Write everything of the log and then ``DIR/gcs_log.npz`` with the counters (at the
        end: while flying, the writer thread appends chunks)."""
        if self.out_dir is None:
            return
        self.log.meta = {
            "mission": self.mission.name,
            "mission_path": self.cfg.mission_path,
            "alpha": self.mission.params.alpha,
            "counters": self.counters(),
            "rejections": self.rejections(),
        }
        self.log.finish()

    # ---- checkpoint / restart ------------------------------------------------------------------
    def write_checkpoint(self) -> None:
        assert self.out_dir is not None
        if self.gatherer.last_step_s is None or self.epoch_f is None:
            return
        last = int(round((self.gatherer.last_step_s - self.epoch_f) * 1e6))  # mission time
        clock = {
            "epoch_f": self.epoch_f,
            "deltas": {str(k): c.delta for k, c in self.registry.clock.clocks.items()},
        }
        try:
            save_checkpoint(
                self.out_dir / CHECKPOINT_NAME,
                self.mission,
                len(self.log),
                last,
                {v.sysid: v.custom_mode for v in self.registry.by_sysid.values()},
                self._prev_pred,
                self.pipeline.state,
                clock=clock,
                log_rows=self.log.pending_arrays(),
                extra={"restarts": list(self._restarts) + ([self.restart] if self.restart else [])},
            )
        except OSError as exc:
            self.events["checkpoint_error"] += 1
            self.info(f"checkpoint not written: {exc!r}", logging.WARNING)

    def _resume(self) -> None:
        """Pick the mission up from DIR/checkpoint.npz (and DIR/gcs_log.npz) if they fit."""
        assert self.out_dir is not None
        ck = load_checkpoint(self.out_dir / CHECKPOINT_NAME, self.mission, self.pipeline.state)
        if ck is None:
            if (self.out_dir / CHECKPOINT_NAME).exists():
                self.info("checkpoint does not fit this mission: starting from fresh reports")
            return
        self.pipeline.state = ck.state
        t_ck = ck.last_step_usec * 1e-6  # mission time of the last step
        ckc = ck.clock or {}
        self.epoch_f = float(ckc.get("epoch_f", 0.0))
        self.gatherer.last_step_s = self.epoch_f + t_ck
        deltas = ckc.get("deltas")
        if deltas is None:  # a checkpoint without a clock map: its times were the vehicles'
            deltas = {str(int(u.sysid)): 0.0 for u in self.mission.uavs}
        self.registry.clock.seed = {
            int(k): float(d) for k, d in dict(deltas).items() if d is not None
        }
        self._prev_pred = ck.prev_pred
        for sysid, mode in ck.vehicles.items():
            idx = self.registry.expected.get(sysid)
            if idx is None:
                continue
            v = VehicleState(sysid, idx, self.mission.uavs[idx].name, custom_mode=mode)
            self.registry.by_sysid[sysid] = v
        try:
            self.log.restore(t_ck, ck.log_rows)
        except Exception as exc:  # an unreadable log is not a reason to stay on the ground
            self.info(f"previous gcs log not restored: {exc!r}")
            self.log.start_fresh()
        self._restarts = [r for r in ck.extra.get("restarts", []) if isinstance(r, dict)]
        self.restart = {"checkpoint_s": t_ck, "steps": ck.steps, "first_step_s": None}
        self._resume_pending = True
        self.events["resumed"] += 1
        self.info(f"resuming from checkpoint: step {ck.steps}, t={t_ck:.1f} s")

    def _restore_log(self, t_ck: float) -> None:
        assert self.out_dir is not None
        path = self.out_dir / "gcs_log.npz"
        if not path.is_file():
            return
        try:
            arrays, meta = load_gcs_log(path)
            t = np.asarray(arrays["time_s"], float)
            keep = int(np.sum(t <= t_ck + 1e-6))
            rows = {k: list(np.asarray(arrays[k])[:keep]) for k in GcsLog.KEYS}
        except Exception as exc:  # an unreadable log is not a reason to stay on the ground
            self.info(f"previous gcs_log.npz not restored: {exc!r}", logging.WARNING, exc=True)
            return
        self.log.rows = rows
        self._restarts = list(dict(meta.get("counters") or {}).get("restarts") or [])

    def _check_resume(self, now: float) -> None:
        """Drop the checkpoint if the vehicles' clock is older than it (the fleet restarted)."""
        if self.restart is None:
            return
        f = self.registry.fleet_clock_s(now)
        if f is None or self.epoch_f is None:
            return
        ref = f - self.epoch_f  # mission time of the vehicles' clocks as mapped
        if self.restart.get("first_heard_s") is None:
            self.restart["first_heard_s"] = ref  # the vehicles' clock when first heard again
        t_ck = float(self.restart["checkpoint_s"])
        if ref >= t_ck - self.mission.params.dt_s:
            return
        self.info(
            f"vehicles' clock t={ref:.1f} s is older than the checkpoint (t={t_ck:.1f} s): "
            "rebuilding from fresh reports",
            logging.WARNING,
        )
        self.events["checkpoint_dropped"] += 1
        self.pipeline = Pipeline(self.mission)
        self.gatherer.last_step_s = None
        self.gatherer.buckets.clear()
        self.epoch_f = None
        clock = self.registry.clock
        clock.seed = {}
        clock.anchor = None
        clock.last_f = None
        for c in clock.clocks.values():
            c.delta = None
            c.rel.clear()
        for c in clock.clocks.values():
            if c.newest_tau is not None:
                clock._update(c.sysid, now)
        self._prev_pred = np.full((self.mission.n_targets, 3), np.nan)
        self.log.drain()
        self.log = GcsLog(self.mission, self.out_dir, chunk_rows=self.cfg.log_every_steps)
        self.log.start_fresh()
        self.restart = None
        self._resume_pending = False

    def close(self) -> None:
        try:
            if self.out_dir is None:
                self.log.drain()
            self.save()
            if self.finished and self.out_dir is not None:
                # the mission is flown: nothing to resume
                (self.out_dir / CHECKPOINT_NAME).unlink(missing_ok=True)
        finally:
            self.link.close()
            for hook in self.close_hooks:
                try:
                    hook()
                except Exception as exc:
                    self.info(f"close hook failed: {exc!r}", logging.ERROR, exc=True)


def _src_system(msg: MAVLinkMessage) -> int | None:
    try:
        return int(msg.get_srcSystem())
    except Exception:
        return None


def _mode_name(mode: int | None, autopilot: str | None = None) -> str:
    """Name of ``mode`` on ``autopilot`` (pymavlink's mode mappings, see gcs.link.autopilots)."""
    return mode_name(autopilot, mode)
