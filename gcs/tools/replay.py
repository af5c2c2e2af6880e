"""``standoff-gcs replay flight.tlog --mission M``: re-run the pipeline on a recorded flight.

    standoff-gcs replay run1/flight.tlog --mission missions/paper-4uav.yaml

The tlog (written by ``standoff-gcs run``: every frame in and out, each stamped with the ground
time of the daemon's loop turn that heard or sent it, :mod:`gcs.link.ground_clock`) is read in
order and grouped by stamp: one group is one turn of the recorded daemon. A fresh
:class:`~gcs.daemon.runner.Daemon` runs on a :class:`~gcs.link.ground_clock.ReplayClock` set to
each group's ground time: the group's frames from the vehicles go through
:meth:`Daemon.dispatch`, then :meth:`Daemon.advance` runs, exactly as the turn ran live, on a link
that sends nothing (:class:`RecordingLink` keeps what the replayed daemon would have sent). The
offset between the tlog's stamps (UNIX time) and the ground time is read from the recorded
daemon's own TIMESYNC requests, which carry the ground time in ``ts1``
(:func:`gcs.link.ground_clock.offset_from_request`); the fleet clock, the scan timeouts and the
lost links then fall where they fell. The frames the recorded daemon sent (system
``--gcs-sysid``, default 255) are its setpoints: each guided command
(MAV_CMD_GUIDED_CHANGE_HEADING / _SPEED / _ALTITUDE) is paired with the replayed daemon's command
of the same step, vehicle and kind (the step being the latest the replay had run after the turn;
resends are not counted twice).

Printed: steps replayed and recorded, setpoints compared, and the heading (deg, wrapped), speed
(m/s) and altitude (m) differences: max and mean absolute, and how many differ by more than
``--tol`` (1e-3 of the unit). The same pipeline code as the daemon runs, so a recorded flight is
reproduced exactly; a difference points at a version change or at state the tlog does not hold:
a run that resumed from a checkpoint, a turn of the recorded daemon that heard and said nothing
(e.g. a scan timeout that let a step run with no vehicle to command), or a tlog written before
the ground clock (``ground_time`` in the summary is then ``approximate``: its stamps were wall
times of each frame). ``--json`` prints the summary as JSON. Exit 0 (also when the setpoints
differ: the summary says how), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import logging
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import groupby
from pathlib import Path
from typing import Any

import numpy as np

from gcs.dialect import mavlink as mav
from gcs.link.ground_clock import ReplayClock, offset_from_request
from gcs.mission import Mission

log = logging.getLogger(__name__)

GUIDED_KINDS = {
    int(mav.MAV_CMD_GUIDED_CHANGE_HEADING): "heading_deg",
    int(mav.MAV_CMD_GUIDED_CHANGE_SPEED): "speed_mps",
    int(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE): "altitude_m",
}


def command_value(msg: Any) -> tuple[int, str, float] | None:
    """(target system, kind, value) of a guided COMMAND_INT/COMMAND_LONG, else None.

    Heading: param2 (compass deg); speed: param2 (m/s); altitude: COMMAND_INT z (m) or
    COMMAND_LONG param7. See :mod:`gcs.link.codec`."""
    t = msg.get_type()
    if t not in ("COMMAND_INT", "COMMAND_LONG"):
        return None
    kind = GUIDED_KINDS.get(int(msg.command))
    if kind is None:
        return None
    if kind == "altitude_m":
        v = float(msg.z) if t == "COMMAND_INT" else float(msg.param7)
    else:
        v = float(msg.param2)
    return int(msg.target_system), kind, v


class RecordingLink:
    """A stand-in for :class:`gcs.link.Link` that sends nothing and keeps what was sent."""

    is_udp_server = False

    def __init__(self) -> None:
        self.sent: list[Any] = []
        self.counters: Counter[str] = Counter()

    def send(self, msg: Any) -> bool:
        self.sent.append(msg)
        self.counters["tx_frames"] += 1
        return True

    def send_to(self, msg: Any, target_system: int) -> bool:
        return self.send(msg)

    def recv(self, timeout_s: float = 0.0) -> list[Any]:
        return []

    def feed(self, data: bytes, addr: Any = None) -> list[Any]:
        return []

    def write_tlog(self, path: Any) -> None:
        pass

    def close(self) -> None:
        pass


def tlog_messages(path: str | Path) -> Iterator[tuple[float, Any]]:
    """(wall time s, message) of every frame of a tlog, in order."""
    for stamp_us, msg in tlog_records(path):
        yield stamp_us * 1e-6, msg


def tlog_records(path: str | Path) -> Iterator[tuple[int, Any]]:
    """(tlog stamp in UNIX microseconds, message) of every frame of a tlog, in order."""
    from gcs.link import open_tlog

    conn = open_tlog(path)
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            # pymavlink gives stamp * 1e-6; the stamp is an integer of microseconds
            yield int(round(float(getattr(msg, "_timestamp", 0.0)) * 1e6)), msg
    finally:
        conn.close()


def ground_offset(records: list[tuple[int, Any]], gcs_sysid: int = 255) -> tuple[int, bool]:
    """(tlog stamp minus ground time in us, exact) from the recorded daemon's TIMESYNC requests
    (``tc1 = 0``, ``ts1`` = its ground time in ns). Exact when they all agree (a tlog written
    with the ground clock); else the most common one, or 0 when none was sent."""
    offsets = Counter(
        offset_from_request(stamp, int(m.ts1))
        for stamp, m in records
        if int(m.get_srcSystem()) == gcs_sysid and m.get_type() == "TIMESYNC" and int(m.tc1) == 0
    )
    if not offsets:
        return 0, False
    best, n = offsets.most_common(1)[0]
    return best, n == sum(offsets.values())


@dataclass
class ReplayResult:
    steps_replayed: int = 0
    steps_recorded: int = 0  # steps with at least one recorded setpoint
    compared: int = 0
    recorded_only: int = 0  # recorded setpoints with no replayed one (same step, vehicle, kind)
    replayed_only: int = 0
    diffs: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    exact_times: bool = True  # the recorded ground times were all known (see module docs)

    def summary(self, tol: float) -> dict[str, Any]:
        out: dict[str, Any] = {
            "ground_time": "exact" if self.exact_times else "approximate",
            "steps_replayed": self.steps_replayed,
            "steps_recorded": self.steps_recorded,
            "setpoints_compared": self.compared,
            "recorded_only": self.recorded_only,
            "replayed_only": self.replayed_only,
        }
        for kind in GUIDED_KINDS.values():
            d = np.abs(np.asarray(self.diffs.get(kind, []), float))
            out[kind] = {
                "n": int(d.size),
                "max_abs": float(d.max()) if d.size else None,
                "mean_abs": float(d.mean()) if d.size else None,
                "over_tol": int(np.sum(d > tol)),
            }
        return out


def _diff(kind: str, a: float, b: float) -> float:
    if kind == "heading_deg":
        return (a - b + 180.0) % 360.0 - 180.0
    return a - b


def replay(
    tlog: str | Path, mission: Mission, gcs_sysid: int = 255, scan_timeout_s: float = 0.5
) -> ReplayResult:
    """Re-run the daemon on ``tlog`` and pair its setpoints with the recorded ones."""
    from gcs.daemon.runner import Daemon, DaemonConfig

    records = list(tlog_records(tlog))
    offset, exact = ground_offset(records, gcs_sysid)
    if not exact:
        log.warning(
            "%s: the recorded ground times are not all known (a tlog written before the ground "
            "clock): the replay is approximate",
            tlog,
        )
    clock = ReplayClock(offset)
    link = RecordingLink()
    cfg = DaemonConfig(mavlink_url="replay", scan_timeout_s=scan_timeout_s, checkpoint=False)
    daemon = Daemon(mission, cfg, link=link, clock=clock)  # type: ignore[arg-type]
    res = ReplayResult(exact_times=exact)
    # (step, sysid, kind) -> value, the first command of each in the step
    replayed: dict[tuple[int, int, str], float] = {}
    recorded: dict[tuple[int, int, str], float] = {}
    rec_steps: set[int] = set()
    n_sent = 0
    for stamp, group in groupby(records, key=lambda r: r[0]):
        turn = [m for _, m in group]
        now = clock.set_stamp(stamp)
        for msg in turn:
            if int(msg.get_srcSystem()) != gcs_sysid:
                daemon.dispatch(msg, now, in_turn=True)  # as the loop turn did
        daemon.advance(now)
        daemon.dispatch_deferred()
        step = len(daemon.log) - 1
        if step < 0:
            n_sent = len(link.sent)
            continue
        for msg in turn:
            cv = command_value(msg) if int(msg.get_srcSystem()) == gcs_sysid else None
            if cv is not None:
                recorded.setdefault((step, cv[0], cv[1]), cv[2])
                rec_steps.add(step)
        for m in link.sent[n_sent:]:
            cv = command_value(m)
            if cv is not None:
                # as it would have gone on the wire (MAVLink floats are float32)
                replayed.setdefault((step, cv[0], cv[1]), float(np.float32(cv[2])))
        n_sent = len(link.sent)
    res.steps_replayed = len(daemon.log)
    res.steps_recorded = len(rec_steps)
    for key, v in recorded.items():
        r = replayed.get(key)
        if r is None:
            res.recorded_only += 1
            continue
        res.compared += 1
        res.diffs[key[2]].append(_diff(key[2], r, v))
    res.replayed_only = sum(1 for k in replayed if k not in recorded)
    return res


# ---- command line --------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="re-run the pipeline on a recorded flight.tlog and compare its setpoints",
        description="Feed a recorded flight.tlog through a fresh daemon (no network) and "
        "compare the setpoints it would send with the recorded ones.",
    )
    p.add_argument("tlog", metavar="FLIGHT.TLOG", help="the tlog `standoff-gcs run` wrote")
    p.add_argument("--mission", required=True, help="the mission YAML that was flown")
    p.add_argument("--gcs-sysid", type=int, default=255, help="the recorded daemon's system id")
    p.add_argument("--scan-timeout", type=float, default=0.5, help="as `run --scan-timeout`")
    p.add_argument("--tol", type=float, default=1e-3, help="difference counted as a mismatch")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gcs.mission_file import MissionError, load_mission

    if not Path(args.tlog).is_file():
        log.error("standoff-gcs replay: %s: no such file", args.tlog)
        return 2
    try:
        mission = load_mission(args.mission, include_truth=False)
    except MissionError as exc:
        log.error("%s", exc)
        return 2
    res = replay(args.tlog, mission, args.gcs_sysid, args.scan_timeout)
    s = res.summary(args.tol)
    if args.json:
        print(json.dumps(s, separators=(",", ":")))
        return 0
    print(
        f"replayed {s['steps_replayed']} steps ({s['steps_recorded']} with recorded setpoints); "
        f"{s['setpoints_compared']} setpoints compared, {s['recorded_only']} recorded only, "
        f"{s['replayed_only']} replayed only (ground time {s['ground_time']})"
    )
    units = {"heading_deg": "deg", "speed_mps": "m/s", "altitude_m": "m"}
    for kind, unit in units.items():
        k = s[kind]
        mx = "-" if k["max_abs"] is None else f"{k['max_abs']:.4g}"
        mean = "-" if k["mean_abs"] is None else f"{k['mean_abs']:.4g}"
        name = kind.rsplit("_", 1)[0]
        print(
            f"  {name:<8} difference: max {mx} {unit}, mean {mean} {unit}, "
            f"{k['over_tol']} of {k['n']} over {args.tol:g}"
        )
    return 0


__all__ = [
    "RecordingLink",
    "ReplayResult",
    "command_value",
    "ground_offset",
    "register",
    "replay",
    "run",
    "tlog_records",
]
