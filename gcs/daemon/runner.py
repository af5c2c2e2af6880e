"""The daemon's loop: MAVLink in, one :class:`~gcs.pipeline.pipeline.Pipeline` step per scan time,
setpoints out. All the math is the pipeline's; this module only moves data between the parts,
one job each, that pass typed values (never side channels):

* :mod:`gcs.daemon.dispatch`: every decoded message taken or refused, the reason returned
  (:class:`~gcs.daemon.dispatch.Dispatched`, from the registry's
  :class:`~gcs.daemon.vehicles.Taken` and the gatherer's and assembler's refusals);
* :mod:`gcs.daemon.vehicles`, :mod:`gcs.daemon.scans`, :mod:`gcs.daemon.clock`: the vehicles,
  their scans gathered by scan time (a ready :class:`~gcs.daemon.scans.Bucket` says whether it
  was complete), their clocks mapped onto one fleet clock;
* :mod:`gcs.daemon.inputs`: one scan time's pipeline input and the step's setpoints
  (:class:`~gcs.daemon.inputs.StepPlan`);
* :mod:`gcs.daemon.modes` and :mod:`gcs.daemon.engage`: discovery and mode changes
  (:class:`~gcs.daemon.modes.ModeAction`), and the engage state machine
  (:class:`~gcs.daemon.engage.EngageOrder`);
* :mod:`gcs.daemon.health`: the problems of links, clocks and steps
  (:class:`~gcs.daemon.health.LinkChange`);
* :mod:`gcs.daemon.run_log` and :mod:`gcs.daemon.gcs_log`: each step's row and the run log;
  :mod:`gcs.daemon.resume`: the checkpoint;
* :mod:`gcs.daemon.time_answers`: answers to a vehicle's own TIMESYNC requests;
* :mod:`gcs.link.ground_clock`: the ground clock, injected (the replay runs the daemon on a
  recorded flight's times).

Ground time: the loop reads the ground clock once per turn (the link ticks it as data arrives)
and decides everything of that turn on that one time; the tlog stamps every frame in and out
with it (plus a fixed offset to UNIX time), so a replay of the tlog sees the same times.

Steps run on the ground station's mission clock: every vehicle's own boot clock is mapped onto
the fleet clock (:class:`gcs.daemon.clock.FleetClock`: TIMESYNC, broadcast every 0.25 s, and
arrival times), and mission time is the fleet clock minus its value at the first step (t = 0 at
the first step; ``duration_s`` counts mission time). When the bucket of fleet time F_k is ready
(:class:`~gcs.daemon.scans.ScanGatherer`), the fleet state is the telemetry of every online
vehicle interpolated to F_k in that vehicle's own clock, each scan's sensor position is its
vehicle's telemetry at the scan's own stamp, and the commands of the step
go to every vehicle that is online and in GUIDED (the others are reported and not commanded, and
are inactive for the pipeline). Wall-clock jitter and the speedup of an emulator change nothing.
A vehicle's own TIMESYNC request (``tc1 = 0``) is answered by the MAVLink convention (``tc1`` =
the ground time in ns, ``ts1`` echoed), to that vehicle, at most every 50 ms.

Per step the daemon log (:class:`~gcs.daemon.gcs_log.GcsLog`: ``DIR/gcs_log.chunks`` appended
in chunks by a writer thread while flying, ``DIR/gcs_log.npz`` when the daemon stops) records the
time, the fleet as seen, the estimates, the one-step predictions, the assignment, the cases, the
commands and the latency from the arrival of the scan's last report to the setpoints leaving,
cut into its phases, wall and CPU (:mod:`gcs.daemon.phases`).
``DIR/flight.tlog`` is rotated by size (``tlog_max_bytes``).

Strangers: the link records routes only for the mission's system ids and sends the GCS heartbeat
only to discovered vehicles (:mod:`gcs.link.connection`); a vehicle's mode changes are acted on
(logged, setpoints resent) in a burst of :data:`~gcs.daemon.modes.MODE_EVENT_BURST`, then at most
once per ``mode_event_min_s`` wall seconds; the changes beyond are counted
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

Restart: with ``out_dir`` the daemon checkpoints after every step (:mod:`gcs.daemon.resume`,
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
from math import nan
from pathlib import Path
from typing import IO, Any

from gcs.daemon.dispatch import Dispatched, Dispatcher, after_step, src_system
from gcs.daemon.engage import Engager
from gcs.daemon.gc_policy import IdleCollector
from gcs.daemon.gcs_log import GcsLog, load_gcs_log  # noqa: F401 - re-exported
from gcs.daemon.health import Health
from gcs.daemon.inputs import InputBuilder, enu_z_to_relative_alt  # noqa: F401 - re-exported
from gcs.daemon.modes import MODE_EVENT_BURST, ModeAction, ModeWatcher  # noqa: F401
from gcs.daemon.phases import PhaseClock
from gcs.daemon.problems import Problems
from gcs.daemon.resume import CheckpointData, Resume
from gcs.daemon.run_log import StepRecorder, StepTiming
from gcs.daemon.scans import Bucket, ScanGatherer
from gcs.daemon.setpoints import SetpointSender
from gcs.daemon.stdout_lines import listening_line, progress_line
from gcs.daemon.time_answers import TIME_ANSWER_MIN_S, TimeAnswers  # noqa: F401 - re-exported
from gcs.daemon.vehicles import VehicleRegistry, VehicleState
from gcs.dialect import mavlink as mav
from gcs.frames import LocalFrame
from gcs.link import Link, Signing, bound_address, open_link
from gcs.link.autopilots import cmd_engage, mode_name
from gcs.link.codec import gcs_heartbeat
from gcs.link.ground_clock import GroundClock, LiveClock
from gcs.mission import Mission
from gcs.pipeline.pipeline import Pipeline
from gcs.types import StepInput, StepOutput

MAVLinkMessage = Any

log = logging.getLogger(__name__)

LINK_REJECTS = ("malformed", "bad_crc", "unknown_id", "unsigned", "bad_signature")
GCS_SYSID = 255
SIGNING_STATE_NAME = "signing-timestamp.json"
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
    # "idle": collect garbage after each step, never on its critical path (gc.freeze after
    # start-up, gc.disable in the loop; gcs.daemon.gc_policy); "auto" (the default): Python's
    # own collector, which measured as good or better on the quiet machine (README, loop)
    gc_policy: str = "auto"
    # datagrams read per loop turn (None, the default: every one waiting). 1: each datagram is
    # its own turn, so a step's turn holds only its last report's datagram: a smaller latency_s,
    # but each turn's own work (select, marks, advance: ~25 us) makes a busy or loaded daemon
    # fall behind the fleet's burst, and arrival-to-setpoint (latency + rx_queue_ms) grows
    turn_datagrams: int | None = None
    # of the buckets ready in one turn, those more than this many steps older than the newest
    # are a stale backlog, skipped (Daemon._ready_buckets; None: step every one)
    backlog_steps: int | None = 2
    # a loop turn's TIMESYNC replies, status-only telemetry and the SYSTEM_TIMEs of vehicles
    # whose clock TIMESYNC maps are dispatched after the turn's steps (Daemon.dispatch,
    # in_turn; gcs.daemon.dispatch.after_step), not before them
    defer_bookkeeping: bool = True


def mission_with_alpha(mission: Mission, alpha: float | None) -> Mission:
    if alpha is None:
        return mission
    return replace(mission, params=replace(mission.params, alpha=float(alpha)))


class Daemon:
    """The ground-station daemon for one mission (see module docs); :meth:`run` until stopped.

    ``clock``: the ground clock (:mod:`gcs.link.ground_clock`; default the live one), injected
    by the replay (:mod:`gcs.tools.replay`) to re-run a recorded flight on its recorded times."""

    def __init__(
        self,
        mission: Mission,
        config: DaemonConfig,
        link: Link | None = None,
        out: IO[str] | None = None,
        clock: GroundClock | None = None,
    ) -> None:
        self.mission = mission
        self.cfg = config
        self.out = out if out is not None else sys.stdout
        self.clock: GroundClock = LiveClock() if clock is None else clock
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
        # a real link ticks the ground clock as data arrives and stamps its tlog with it
        self._link_ticks = isinstance(link, Link)
        if self._link_ticks:
            link.clock = self.clock
            if link.is_udp_server:  # when each turn's last datagram had arrived (kernel stamp)
                link.enable_rx_stamps()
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
        t_kernels = time.perf_counter()
        log.info(
            "loading the pipeline's compiled kernels (the first start after an install "
            "compiles them: a minute or two on 2 cores)"
        )
        self.pipeline = Pipeline(mission)
        log.info("pipeline ready in %.1f s", time.perf_counter() - t_kernels)
        self.log = GcsLog(mission, self.out_dir, chunk_rows=config.log_every_steps)
        # what is wrong now, said once when it starts and once when it ends (gcs.daemon.problems)
        self.problems = Problems(log)
        self.health = Health(mission, self.registry, self.problems, config.scan_timeout_s)
        self.modes = ModeWatcher(self.registry, self.problems, config.mode_event_min_s)
        self.dispatcher = Dispatcher(self.registry, self.gatherer, self.setpoints)
        self.engager = Engager()
        self.inputs = InputBuilder(mission, self.registry, self.frame)
        self.resume = None if self.out_dir is None else Resume(mission, self.out_dir)
        self._stop = False
        self.recorder = StepRecorder(mission)
        self.phases = PhaseClock()  # the latency's phases (gcs.daemon.phases)
        self.time_answers = TimeAnswers()
        if config.gc_policy not in ("idle", "auto"):
            raise ValueError(f"gc_policy: expected 'idle' or 'auto', got {config.gc_policy!r}")
        self.collector = IdleCollector()  # started by run() with gc_policy "idle"
        self._steps_in_turn = 0
        # a turn's messages no step reads, dispatched after its steps (Daemon.dispatch)
        self._deferred: list[tuple[MAVLinkMessage, float]] = []
        self._next_hb = -math.inf
        self._t_last = 0.0
        self.last_output: StepOutput | None = None
        # called after each step's setpoints left (so they add no latency), e.g. the status feed
        self.step_listeners: list[Callable[[StepInput, StepOutput], None]] = []
        self.close_hooks: list[Callable[[], None]] = []
        self.finished = False  # the duration was reached
        self.wall_start = self.clock.read()
        self.events: Counter[str] = Counter()  # lost, rejoined, resumed, step_error ...
        self.epoch_f: float | None = None  # fleet-clock time of mission time 0 (the first step)
        if self.resume is not None and config.checkpoint:
            self._resume()
        if self.restart is None:
            self.log.start_fresh()

    # ---- parts' state, as the daemon shows it -------------------------------------------------
    @property
    def received(self) -> Counter[str]:
        """Accepted messages by type."""
        return self.dispatcher.received

    @property
    def restart(self) -> dict[str, Any] | None:
        """What resuming from a checkpoint did (None: started fresh)."""
        return None if self.resume is None else self.resume.restart

    @property
    def late_s(self) -> float:
        return self.health.late_s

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
        return float(t[-1]) if t else self._t_last

    # ---- loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        host, port = bound_address(self.link) if self.link.is_udp_server else ("", 0)
        if self.link.is_udp_server:
            print(listening_line(host, port), file=self.out, flush=True)
        self.wall_start = self.clock.read()
        linger_until: float | None = None
        if self.cfg.gc_policy == "idle":
            self.collector.start()
        try:
            while not self._stop:
                now = self.clock.read()
                timeout = min(0.02, self.setpoints.next_due(now), max(0.0, self._next_hb - now))
                self.poll_once(timeout)
                if self.finished:
                    # give the last setpoints a moment to be acknowledged, then leave
                    if linger_until is None:
                        linger_until = self.clock.read() + 0.5
                    if self.setpoints.pending() == 0 or self.clock.read() >= linger_until:
                        break
        finally:
            self.collector.stop()
            self.close()
        return 0

    def poll_once(self, timeout_s: float) -> None:
        """One turn of the loop: receive, step what is ready, resend, heartbeat, engage, all at
        the one ground time the link read when its data arrived."""
        ph = self.phases
        ph.turn_start()
        if self._link_ticks and self.cfg.turn_datagrams is not None:
            msgs = self.link.recv(timeout_s, max_reads=self.cfg.turn_datagrams)
        else:
            msgs = self.link.recv(timeout_s)
        now = self.clock.now() if self._link_ticks else self.clock.tick()
        ph.read_done(now, self.clock.read(), len(msgs), getattr(self.link, "last_rx_kernel", nan))
        for msg in msgs:
            self.dispatch(msg, now, in_turn=True)
        ph.dispatch_done(self.clock.read())
        self._steps_in_turn = 0
        try:
            self.advance(now)
        finally:
            ph.reset_turn()
            self.dispatch_deferred()
        # garbage collected after the turn's steps went out (gcs.daemon.gc_policy)
        if self._steps_in_turn:
            self.collector.after_step(now)
        else:
            self.collector.idle(now)

    def receive(self, data: bytes, now: float, addr: tuple[str, int] | None = None) -> int:
        """Feed raw bytes (one datagram) through the link's parser and :meth:`dispatch`;
        returns how many messages were decoded. Never raises on bad input."""
        msgs = self.link.feed(data, addr)
        for msg in msgs:
            self.dispatch(msg, now)
        return len(msgs)

    def dispatch(self, msg: MAVLinkMessage, now: float, in_turn: bool = False) -> str | None:
        """Take or refuse one decoded message; returns the reason it was refused (None: taken).
        See :mod:`gcs.daemon.dispatch`; the daemon acts on what it returns.

        ``in_turn`` (a loop turn's messages, :meth:`poll_once` and the replay): a message no
        step reads (:func:`gcs.daemon.dispatch.after_step`: a TIMESYNC reply, whose clock fit
        costs ~250 us, the status-only telemetry, and a SYSTEM_TIME of a vehicle whose clock
        TIMESYNC maps: :meth:`_system_time_after_step`) is queued and dispatched by
        :meth:`dispatch_deferred` at the end of the turn, after its steps' setpoints left, at
        the same ground time ``now`` (returns None for it). Its sender counts as heard at once,
        but for a TIMESYNC reply (heard when the clock takes it, at the turn's end)."""
        if (
            in_turn
            and self.cfg.defer_bookkeeping
            and (after_step(msg) or self._system_time_after_step(msg))
        ):
            if msg.get_type() != "TIMESYNC":  # a reply counts as heard once it is taken
                v = self.registry.by_sysid.get(int(msg.get_srcSystem()))
                if v is not None:
                    v.last_heard_wall = now
            self._deferred.append((msg, now))
            return None
        d = self.dispatcher.dispatch(msg, now)
        self._act_on(msg, d, now)
        return d.reason

    def _system_time_after_step(self, msg: MAVLinkMessage) -> bool:
        """A SYSTEM_TIME of a vehicle whose clock is mapped by TIMESYNC may wait for the turn's
        steps too: its stamp only adds an arrival (and moves the newest stamp the consensus
        extrapolates from, which a step reads only through the ``future`` check, a step's
        margin); the vehicle's clock delta comes from the TIMESYNC rounds. A vehicle mapped by
        arrival times (no TIMESYNC) or not mapped yet is not deferred: there the stamp moves
        the map the step uses."""
        if msg.get_type() != "SYSTEM_TIME":
            return False
        c = self.registry.clock.clocks.get(int(msg.get_srcSystem()))
        return c is not None and c.source == "timesync" and c.delta is not None

    def dispatch_deferred(self) -> int:
        """Dispatch the messages :meth:`dispatch` queued (``in_turn``), in their order, each at
        its own turn's ground time; returns how many."""
        queued, self._deferred = self._deferred, []
        for msg, now in queued:
            self._act_on(msg, self.dispatcher.dispatch(msg, now), now)
        return len(queued)

    def _act_on(self, msg: MAVLinkMessage, d: Dispatched, now: float) -> None:
        if d.reason == "unknown_system":
            sysid = src_system(msg)
            if sysid is not None:
                self.health.unknown_system(sysid, now, self.mission_time_s())
        if d.event is not None:
            self._apply(self.modes.on_event(d.event, now, self.mission_time_s()), now)
        if d.time_request is not None:
            self._answer_time(int(msg.get_srcSystem()), d.time_request, now)

    def _apply(self, actions: list[ModeAction], now: float) -> None:
        for a in actions:
            if a.kind == "heartbeat":
                self.link.send(gcs_heartbeat())  # let it know a GCS is there straight away
            elif a.kind == "cancel":
                self.setpoints.cancel(a.sysid)
            elif a.kind == "resend":
                self.setpoints.resend_last(a.sysid, now)
            else:
                self.events["mode_changes_suppressed"] += 1

    def _answer_time(self, sysid: int, ts1: int, now: float) -> None:
        """Answer a vehicle's own TIMESYNC request (:mod:`gcs.daemon.time_answers`), to that
        vehicle only."""
        reply = self.time_answers.answer(sysid, ts1, now)
        if reply is None:
            self.events["timesync_requests_unanswered"] += 1
            return
        send_to = getattr(self.link, "send_to", None)
        if send_to is not None:
            send_to(reply, sysid)
        else:
            self.link.send(reply)
        self.events["timesync_answered"] += 1

    def advance(self, now: float) -> None:
        """Everything of a loop turn after receiving, at ground time ``now``: lost vehicles,
        steps, resends, TIMESYNC, heartbeat, engage."""
        t_s = self.mission_time_s()
        flying = not (self.finished or self._stop)
        for ch in self.health.check_links(now, t_s, flying):
            if ch.online:
                self.events["rejoined"] += 1
            else:
                self.events["lost"] += 1
                self.setpoints.cancel(ch.sysid)
        if self.resume is not None and self.resume.pending:
            self._check_resume(now)
        self.gatherer.poll(now)
        for bucket in self._ready_buckets(now):
            if self.finished:
                break
            try:
                self.step(bucket, now)
            except Exception as exc:  # one bad step must not ground the fleet
                self.events["step_error"] += 1
                self.info(
                    f"step at t={bucket.time_s:.3f} s failed: {exc!r}",
                    logging.ERROR,
                    exc=True,
                    t_s=float(bucket.time_s),
                )
                self.health.step_failed(float(bucket.time_s), exc)
        if self.modes.pending():
            self._apply(self.modes.catch_up(now), now)
        self.setpoints.poll(now)
        clock = self.registry.clock
        if self.registry.by_sysid:
            ts1 = clock.request(now)
            if ts1 is not None:
                self.link.send(mav.MAVLink_timesync_message(0, ts1))
        for sc in clock.sync_changes(now):
            v = self.registry.by_sysid.get(sc.sysid)
            why = sc.why
            if not sc.synced:
                why = (
                    f"no consistent clock estimate after {clock.sync_timeout_s:.0f} s "
                    f"(status {clock.status(now).get(sc.sysid)})"
                )
            if v is not None:  # the clock_unsynced problem, said once (gcs.daemon.problems)
                self.clock_sync(v, sc.synced, why)
            elif not sc.synced:
                log.warning("system %d cannot be synchronised: %s", sc.sysid, why)
        if now >= self._next_hb:
            self.link.send(gcs_heartbeat())
            self._next_hb = now + self.cfg.heartbeat_s
        if self.cfg.engage:
            for o in self.engager.orders(list(self.registry.by_sysid.values()), now):
                self.info(
                    f"engaging {o.name} (system {o.sysid}, {o.autopilot}): DO_SET_MODE {o.mode}",
                    sysid=o.sysid,
                    uav=o.name,
                )
                self.link.send(cmd_engage(o.autopilot, o.sysid, 1))

    def _ready_buckets(self, now: float) -> list[Bucket]:
        """The buckets to step this turn, oldest first: every one the gatherer lets out now,
        less the **stale backlog**, the ones more than ``backlog_steps`` steps (dt each) older
        than the newest of them. Those pile up only when the daemon read many steps' reports in
        one turn (a restart that found the socket full, a stalled loop): stepping them would
        send setpoints the next step of the same turn replaces at once, on stale data. They are
        counted (``events["stale_steps_skipped"]``) and said at WARNING with how many; the
        newest steps go on at once. In steady flight a turn lets out one bucket, or an
        incomplete one and the next (a lost datagram): both are stepped, nothing is lost."""
        got: list[Bucket] = []
        while (b := self.gatherer.ready(now)) is not None:
            got.append(b)
        n_max = self.cfg.backlog_steps
        if n_max is None or len(got) <= n_max + 1:
            return got
        keep_from = got[-1].time_s - n_max * self.mission.params.dt_s - self.gatherer.tol_s
        stale = [b for b in got if b.time_s < keep_from]
        if not stale:
            return got
        epoch = stale[0].time_s if self.epoch_f is None else self.epoch_f
        self.events["stale_steps_skipped"] += len(stale)
        if self.resume is not None and self.resume.pending:
            self.resume.skipped(len(stale))
        log.warning(
            "skipped %d stale steps (t=%.1f..%.1f s) of a backlog read in one turn: stepping "
            "the newest (t=%.1f s)",
            len(stale),
            stale[0].time_s - epoch,
            stale[-1].time_s - epoch,
            got[-1].time_s - epoch,
            extra={"t_s": float(got[-1].time_s - epoch), "skipped": len(stale)},
        )
        return got[len(stale) :]

    def rejections(self) -> dict[str, int]:
        """Every refused input by reason: the link's frame checks and the daemon's own."""
        out = {k: int(self.link.counters.get(k, 0)) for k in LINK_REJECTS}
        for k, v in self.registry.rejected.items():
            out[k] = out.get(k, 0) + int(v)
        return out

    def clock_sync(self, v: VehicleState, synced: bool, why: str = "") -> None:
        """Vehicle ``v``'s clock mapping onto the mission clock was lost (``synced=False``,
        ``why`` says how) or found again (``synced=True``): the ``clock_unsynced`` problem
        (:meth:`gcs.daemon.health.Health.clock_sync`), said once when it starts and once when it
        ends."""
        self.health.clock_sync(v, synced, why, self.mission_time_s())

    # ---- one step ------------------------------------------------------------------------------
    def step(self, bucket: Bucket, now: float | None = None) -> StepOutput:
        """Run the pipeline on ``bucket`` at ground time ``now`` (default: the clock's turn),
        send its setpoints, log, checkpoint."""
        now = self.clock.now() if now is None else now
        ph = self.phases
        ph.step_begin(self.clock.read())  # end of "ready"
        if self.epoch_f is None:
            self.epoch_f = bucket.time_s
        plan = self.inputs.build(bucket, now, self.epoch_f)
        if plan.scans_without_position:
            self.gatherer.counters["scan_without_position"] += plan.scans_without_position
        inp = plan.input
        t0 = self.clock.read()
        ph.step_mark(t0)  # end of "build"
        out = self.pipeline.step(inp)
        t1 = self.clock.read()
        ph.step_mark(t1)
        for sysid, sp in self.inputs.setpoints(plan, out):
            self.setpoints.send(sysid, sp, now)
        sent = self.clock.read()
        ph.step_mark(sent)
        self._steps_in_turn += 1
        wall_ms, cpu_ms = ph.row(bucket.last_rx)
        timing = StepTiming(
            t0,
            t1,
            sent,
            self.wall_start,
            wall_ms,
            cpu_ms,
            ph.turn_msgs,
            ph.queue_ms(bucket.last_rx),
        )
        latency = self.recorder.record(self.log, bucket, plan, out, timing)
        self.last_output = out
        self._step_problems(inp.time_s, bucket.complete, latency, out)
        for listener in self.step_listeners:
            try:
                listener(inp, out)
            except Exception as exc:  # a listener never stops the flight
                self.gatherer.counters["listener_errors"] += 1
                self.info(f"step listener failed: {exc!r}", logging.ERROR, exc=True, t_s=inp.time_s)
        if self.resume is not None and self.resume.pending:
            self.resume.first_step(inp.time_s)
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
        """The problems one step shows (:meth:`gcs.daemon.health.Health.step`)."""
        self._t_last = float(t_s)
        self.health.step(t_s, complete, latency_s, out)

    # ---- output --------------------------------------------------------------------------------
    def coverage(self) -> tuple[list[str], list[str]]:
        """(lost vehicle names, names of the targets the last step left without K followers)."""
        return self.health.coverage(self.clock.read(), self.last_output)

    def counters(self) -> dict[str, Any]:
        now = self.clock.read()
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
            "wall_s": now - self.wall_start,
            "lost": lost,
            "degraded": bool(uncovered),
            "uncovered_targets": uncovered,
            "restarts": [] if self.resume is None else self.resume.all_restarts(),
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
            "gc": {"policy": self.cfg.gc_policy, **self.collector.counters},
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

    # ---- checkpoint / restart (gcs.daemon.resume) ---------------------------------------------
    def write_checkpoint(self) -> None:
        assert self.resume is not None
        last, epoch = self.gatherer.last_step_s, self.epoch_f
        if last is None or epoch is None:
            return
        ok = self.resume.save(
            CheckpointData(
                steps=len(self.log),
                last_step_s=last - epoch,  # mission time
                epoch_f=epoch,
                deltas={k: c.delta for k, c in self.registry.clock.clocks.items()},
                modes={v.sysid: v.custom_mode for v in self.registry.by_sysid.values()},
                prev_pred=self.recorder.prev_pred,
                state=self.pipeline.state,
                log_rows=self.log.pending_arrays(),
            )
        )
        if not ok:
            self.events["checkpoint_error"] += 1

    def _resume(self) -> None:
        """Pick the mission up from DIR/checkpoint.npz (and the daemon log) if they fit."""
        assert self.resume is not None
        r = self.resume.load(self.pipeline.state)
        if r is None:
            return
        self.pipeline.state = r.state
        self.epoch_f = r.epoch_f
        self.gatherer.last_step_s = r.last_step_f
        self.registry.clock.seed = dict(r.deltas)
        self.recorder.prev_pred = r.prev_pred
        for sysid, mode in r.modes.items():
            idx = self.registry.expected.get(sysid)
            if idx is None:
                continue
            v = VehicleState(sysid, idx, self.mission.uavs[idx].name, custom_mode=mode)
            self.registry.by_sysid[sysid] = v
        try:
            self.log.restore(r.t_s, r.log_rows)
        except Exception as exc:  # an unreadable log is not a reason to stay on the ground
            self.info(f"previous gcs log not restored: {exc!r}")
            self.log.start_fresh()
        self.events["resumed"] += 1

    def _check_resume(self, now: float) -> None:
        """Drop the checkpoint if the vehicles' clock is older than it (the fleet restarted)."""
        assert self.resume is not None
        if self.resume.restart is None:
            return
        f = self.registry.fleet_clock_s(now)
        if f is None or self.epoch_f is None:
            return
        heard = self.registry.clock.first_heard({v.sysid for v in self.registry.online(now)})
        if not self.resume.check(f - self.epoch_f, None if heard is None else heard - self.epoch_f):
            return
        self.events["checkpoint_dropped"] += 1
        self.pipeline = Pipeline(self.mission)
        self.gatherer.last_step_s = None
        self.gatherer.buckets.clear()
        self.epoch_f = None
        self.registry.clock.restart_fresh(now)
        self.recorder.reset()
        self.log.drain()
        self.log = GcsLog(self.mission, self.out_dir, chunk_rows=self.cfg.log_every_steps)
        self.log.start_fresh()

    def close(self) -> None:
        try:
            if self.out_dir is None:
                self.log.drain()
            self.save()
            if self.finished and self.resume is not None:
                self.resume.finished()  # the mission is flown: nothing to resume
        finally:
            self.link.close()
            for hook in self.close_hooks:
                try:
                    hook()
                except Exception as exc:
                    self.info(f"close hook failed: {exc!r}", logging.ERROR, exc=True)


def _mode_name(mode: int | None, autopilot: str | None = None) -> str:
    """Name of ``mode`` on ``autopilot`` (pymavlink's mode mappings, see gcs.link.autopilots)."""
    return mode_name(autopilot, mode)
