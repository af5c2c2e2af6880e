"""The Zenoh edge of the operator status feed: :class:`StatusFeed`.

One Zenoh session per daemon process, opened by the constructor and closed by :meth:`close` (or
the ``with`` block). It declares

* a publisher per key of :class:`gcs.feed.schema.Topics` (each UAV's state, each target's
  estimate, the allocation, the health), JSON payloads, congestion control DROP: a slow or
  stalled subscriber loses samples, it never back-pressures the daemon;
* the liveliness token ``standoff/<mission>/alive/gcs``;
* the queryable ``standoff/<mission>/snapshot``, answering the whole current picture (mission,
  threats, latest payloads) from bytes prepared by the worker, so its callback never waits.

The daemon hands each step over with :meth:`StatusFeed.publish_step` (or :meth:`publish`). That
call only appends a :class:`~gcs.feed.schema.StepSnapshot` (references, no copying, no JSON) to a
bounded queue and returns: when the queue is full the *oldest* pending step is dropped and
counted (``stats()["dropped"]``). A background thread builds the payloads, serialises them and
does the puts. So publishing never slows the pipeline, whatever the network or the subscribers do.

Zenoh pitfalls designed around:

* a session does not survive ``fork``: the feed records the pid that opened it and refuses to
  publish from another one; create the feed *after* spawning children (never before a fork);
* a slow callback stalls the session: the only callback here (the snapshot queryable) replies
  with prepared bytes; subscribers elsewhere in this package use ring channels;
* a session left open keeps the process alive: :meth:`close` undeclares everything, stops the
  worker and closes the session; it is idempotent, and registered with :mod:`atexit` as a net.

Configuration (:func:`feed_config`): a standard Zenoh JSON5 file (``--zenoh-config FILE``), or
by default a peer listening on ``tcp/127.0.0.1:7447`` with multicast scouting off (no router
needed on one machine); ``connect`` endpoints are added to either.
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import re
import threading
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from gcs.feed.schema import (
    StepSnapshot,
    Topics,
    VehicleInfo,
    mission_payload,
    snapshot_payload,
    step_payloads,
    threats_payload,
)
from gcs.frames import LocalFrame
from gcs.mission import Mission
from gcs.types import FleetState, StepOutput

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
# overrides DEFAULT_LISTEN, e.g. "tcp/127.0.0.1:0" for an OS-chosen port (the test suite sets it,
# so no test ever publishes on the operator's 7447)
LISTEN_ENV = "STANDOFF_FEED_LISTEN"
DEFAULT_QUEUE_STEPS = 8
_JSON = zenoh.Encoding.APPLICATION_JSON


class FeedError(RuntimeError):
    """The feed cannot be configured or opened (bad config file, endpoint in use, ...)."""


_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")
_JSON5_MESSAGE = re.compile(r'msg:\s*"((?:[^"\\]|\\.)*)"')


def zenoh_error_text(exc: BaseException) -> str:
    """What a Zenoh error says, for an operator: the message itself, without the Rust source
    locations and debug wrappers (``Json5Err(Message { msg: ... })``) zenoh-python passes on."""
    text = str(exc)
    m = _JSON5_MESSAGE.search(text)
    if m:
        text = m.group(1).encode().decode("unicode_escape")
    return _RUST_LOCATION.sub("", text).strip().rstrip(".")


def feed_config(
    zenoh_config: str | os.PathLike[str] | None = None,
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] | None = None,
) -> zenoh.Config:
    """The daemon's Zenoh config.

    ``zenoh_config``: a Zenoh JSON5 file, used as is. Without it: peer mode, multicast scouting
    off, listening on ``listen`` (default :func:`default_listen`, or nothing when ``connect`` is
    given: the daemon then joins e.g. a router). ``connect`` endpoints are set on either; an
    explicit ``listen`` overrides the file's.
    """
    try:
        if zenoh_config is not None:
            cfg = zenoh.Config.from_file(str(zenoh_config))
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", json.dumps("peer"))
            cfg.insert_json5("scouting/multicast/enabled", "false")
            if listen is None:
                listen = [] if connect else [default_listen()]
        if listen is not None:
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except (zenoh.ZError, OSError, ValueError) as exc:
        where = f" {zenoh_config}" if zenoh_config else ""
        raise FeedError(f"bad Zenoh config{where}: {zenoh_error_text(exc)}") from exc
    return cfg


def default_listen() -> str:
    """The feed's listen endpoint without a config file: ``$STANDOFF_FEED_LISTEN`` if set, else
    :data:`DEFAULT_LISTEN` (the Zenoh convention, port 7447)."""
    return os.environ.get(LISTEN_ENV) or DEFAULT_LISTEN


def add_feed_arguments(parser: Any) -> None:
    """``--zenoh-config FILE``, ``--zenoh-connect ENDPOINT`` and ``--no-feed`` for ``run`` and
    ``demo`` (see :func:`open_feed`)."""
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        default=None,
        help="Zenoh JSON5 config of the operator status feed (default: a peer listening on "
        f"{DEFAULT_LISTEN} or ${LISTEN_ENV}, multicast scouting off)",
    )
    parser.add_argument(
        "--zenoh-connect",
        metavar="ENDPOINT",
        action="append",
        default=None,
        help="also connect the feed to this Zenoh endpoint (e.g. a router); repeatable",
    )
    parser.add_argument(
        "--no-feed", action="store_true", help="do not publish the operator status feed"
    )


def open_feed(mission: Mission, args: Any) -> StatusFeed | None:
    """The feed asked for by :func:`add_feed_arguments`' options (None with ``--no-feed``).

    Call it in the process that publishes, after any fork/spawn. Raises :class:`FeedError`
    when the config is bad or the endpoint cannot be opened (e.g. port 7447 in use).
    """
    if getattr(args, "no_feed", False):
        return None
    cfg = feed_config(
        getattr(args, "zenoh_config", None), connect=getattr(args, "zenoh_connect", None) or ()
    )
    return StatusFeed(mission, cfg)


class StatusFeed:
    """The operator status feed of one mission (see the module docstring).

    Usage from the daemon (after any fork/spawn)::

        with StatusFeed(mission, feed_config(args.zenoh_config)) as feed:
            for each step:
                out = pipeline.step(inp)
                feed.publish_step(inp.time_s, out, inp.fleet, vehicles, health)

    ``queue_steps`` bounds the steps waiting for the worker (drop-oldest beyond it).
    """

    def __init__(
        self,
        mission: Mission,
        config: zenoh.Config | None = None,
        *,
        queue_steps: int = DEFAULT_QUEUE_STEPS,
    ) -> None:
        if queue_steps < 1:
            raise ValueError("queue_steps must be >= 1")
        self.mission = mission
        self.topics = Topics.for_mission(mission.name)
        self.frame = LocalFrame(mission.origin)
        self._static = {
            "mission": mission_payload(mission),
            "threats": threats_payload(mission, self.frame),
        }
        self._queue: deque[StepSnapshot] = deque(maxlen=queue_steps)
        self._cond = threading.Condition()
        self._busy = False
        self._stopping = False
        self._closed = False
        self._counters = {"queued": 0, "published": 0, "dropped": 0, "puts": 0, "put_errors": 0}
        self._latest: dict[str, dict[str, Any]] = {}
        self._snapshot = json.dumps(
            snapshot_payload(mission, self.frame, static=self._static)
        ).encode()
        self._snapshot_lock = threading.Lock()
        self._pid = os.getpid()
        try:
            self.session = zenoh.open(config if config is not None else feed_config())
        except zenoh.ZError as exc:
            raise FeedError(f"cannot open the Zenoh session: {zenoh_error_text(exc)}") from exc
        try:
            keys = [self.topics.uav_state(u.name) for u in mission.uavs]
            keys += [self.topics.target_estimate(t.name) for t in mission.targets]
            keys += [self.topics.allocation, self.topics.health]
            self._publishers = {
                k: self.session.declare_publisher(
                    k, encoding=_JSON, congestion_control=zenoh.CongestionControl.DROP
                )
                for k in keys
            }
            self._queryable = self.session.declare_queryable(
                self.topics.snapshot, self._on_query, complete=True
            )
            self._token = self.session.liveliness().declare_token(self.topics.alive)
        except BaseException:
            self.session.close()
            raise
        self._worker = threading.Thread(target=self._run, name="standoff-feed", daemon=True)
        self._worker.start()
        atexit.register(self.close)

    # ---- the daemon's side (never blocks on the network) --------------------------------------
    def publish_step(
        self,
        mission_time_s: float,
        output: StepOutput,
        fleet: FleetState,
        vehicles: Sequence[VehicleInfo] = (),
        health: Mapping[str, Any] | None = None,
    ) -> bool:
        """Queue one step for publishing; returns False when an older pending step was dropped.

        ``fleet`` is the step's ``StepInput.fleet``; ``vehicles`` one :class:`VehicleInfo` per
        mission UAV (link, mode, age of its last frame); ``health`` the daemon's counters (see
        :func:`gcs.feed.schema.health_from_counters`, plus optionally ``step_ms``). The objects
        are referenced, not copied: do not mutate them afterwards.
        """
        return self.publish(
            StepSnapshot(float(mission_time_s), output, fleet, tuple(vehicles), dict(health or {}))
        )

    def publish(self, snap: StepSnapshot) -> bool:
        """Queue ``snap`` (drop-oldest when full); O(1), no I/O. False when it dropped one."""
        if os.getpid() != self._pid:
            raise RuntimeError(
                "StatusFeed used in a forked child: a Zenoh session does not survive fork; "
                "open the feed after spawning"
            )
        with self._cond:
            if self._stopping:
                return False
            dropped = len(self._queue) == self._queue.maxlen
            if dropped:
                self._counters["dropped"] += 1
            self._queue.append(snap)
            self._counters["queued"] += 1
            self._cond.notify()
        return not dropped

    def stats(self) -> dict[str, int]:
        """Counters: queued, published (steps put), dropped (steps never put), puts, put_errors,
        pending (steps waiting now)."""
        with self._cond:
            return {**self._counters, "pending": len(self._queue)}

    def wait_idle(self, timeout_s: float | None = None) -> bool:
        """Block until every queued step is published (True) or ``timeout_s`` passes (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue and not self._busy, timeout_s)

    # ---- the worker ----------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: bool(self._queue) or self._stopping)
                if not self._queue:
                    return  # stopping, nothing left
                snap = self._queue.popleft()
                self._busy = True
                feed = {
                    "published": self._counters["published"],
                    "dropped": self._counters["dropped"],
                }
            try:
                self._send(snap, feed)
            except Exception:  # never let one bad step kill the feed
                log.exception("status feed: step at t=%s not published", snap.time_s)
                with self._cond:
                    self._counters["put_errors"] += 1
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _send(self, snap: StepSnapshot, feed: Mapping[str, int]) -> None:
        """Build, serialise and put one step's payloads (worker thread), then the snapshot."""
        payloads = step_payloads(self.mission, self.frame, snap, self.topics, feed)
        puts = errors = 0
        for key, payload in payloads:
            data = json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
            try:
                self._publishers[key].put(data)
                puts += 1
            except zenoh.ZError:
                errors += 1
            self._latest[key] = payload
        snapshot = snapshot_payload(self.mission, self.frame, self._latest, static=self._static)
        blob = json.dumps(snapshot, separators=(",", ":"), allow_nan=False).encode()
        with self._snapshot_lock:
            self._snapshot = blob
        with self._cond:
            self._counters["published"] += 1
            self._counters["puts"] += puts
            self._counters["put_errors"] += errors

    def _on_query(self, query: zenoh.Query) -> None:
        """Snapshot queryable callback (a Zenoh thread): reply with prepared bytes only."""
        with self._snapshot_lock:
            blob = self._snapshot
        try:
            with query:
                query.reply(self.topics.snapshot, blob, encoding=_JSON)
        except zenoh.ZError:
            pass  # the querier went away

    def snapshot(self) -> dict[str, Any]:
        """The current snapshot payload (what the queryable answers)."""
        with self._snapshot_lock:
            return dict(json.loads(self._snapshot))

    # ---- lifetime ------------------------------------------------------------------------------
    def close(self, timeout_s: float = 2.0) -> None:
        """Publish what is queued (up to ``timeout_s``), then undeclare and close the session."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._stopping = True
            self._cond.notify_all()
        if os.getpid() != self._pid:
            return  # a forked child owns no session
        self._worker.join(timeout_s)
        with self._cond:
            self._queue.clear()  # the worker did not drain in time: drop the rest
        entities: list[Any] = [self._token, self._queryable, *self._publishers.values()]
        for obj in entities:
            try:
                obj.undeclare()
            except zenoh.ZError:
                pass
        try:
            self.session.close()
        except zenoh.ZError:
            pass
        atexit.unregister(self.close)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> StatusFeed:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "DEFAULT_LISTEN",
    "FeedError",
    "StatusFeed",
    "add_feed_arguments",
    "feed_config",
    "open_feed",
]
