"""``standoff-gcs watch``: the operators' live terminal view of the status feed.

    standoff-gcs watch                                  # the GCS on tcp/127.0.0.1:7447
    standoff-gcs watch --connect tcp/10.0.0.5:7447 --mission paper-4uav
    standoff-gcs watch --zenoh-config config/zenoh/operator.json5
    standoff-gcs watch --once --json                    # print the snapshot and exit

Live mode shows UAVs, targets, allocation and health (rich), redrawn whenever a step's samples
arrived; it starts from the snapshot (``standoff/<mission>/snapshot``) and follows the GCS's
liveliness token. Samples are received through Zenoh ring channels and drained by the display
loop (no work in Zenoh callbacks); Ctrl-C or SIGTERM exits 0 after closing the session.

``--once`` queries the snapshot, prints it (``--json``: the JSON payload, one line; otherwise
the tables once) and exits: 0 with a snapshot, 1 when no GCS answered within ``--timeout``.
Without ``--mission`` every mission on the network is watched (``standoff/*``); ``--once`` then
prints the first snapshot that answers.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

from gcs.feed.schema import KEY_PREFIX, SCHEMA_VERSION, key_chunk

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "watch",
        help="live terminal view of the operator status feed (Zenoh)",
        description="Watch the ground station's status feed over Zenoh: UAVs, targets, "
        "allocation and health, refreshed each step.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 config file")
    src.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help=f"endpoint of the GCS or a router (default {DEFAULT_CONNECT}); repeatable",
    )
    p.add_argument("--mission", metavar="NAME", help="mission name (default: any mission)")
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--json", action="store_true", help="with --once: print the snapshot JSON")
    p.add_argument(
        "--timeout", type=float, default=5.0, help="with --once: seconds to wait for a snapshot"
    )
    p.set_defaults(func=run)


# ---- the model and its rendering (pure; no Zenoh) ------------------------------------------------
class FeedView:
    """The latest payload of every topic of one or more missions, and its rich rendering."""

    def __init__(self) -> None:
        self.mission: dict[str, Any] | None = None
        self.uavs: dict[str, dict[str, Any]] = {}
        self.targets: dict[str, dict[str, Any]] = {}
        self.allocation: dict[str, Any] | None = None
        self.health: dict[str, Any] | None = None
        self.gcs_alive: bool | None = None
        self.last_update_wall: float | None = None
        self.samples = 0
        self.bad_samples = 0

    def apply_snapshot(self, snap: Mapping[str, Any]) -> None:
        self.mission = dict(snap.get("mission") or {}) or self.mission
        for name, p in (snap.get("uavs") or {}).items():
            if p:
                self.uavs[str(name)] = dict(p)
        for name, p in (snap.get("targets") or {}).items():
            if p:
                self.targets[str(name)] = dict(p)
        if snap.get("allocation"):
            self.allocation = dict(snap["allocation"])
        if snap.get("health"):
            self.health = dict(snap["health"])
        self.last_update_wall = time.monotonic()

    def apply(self, payload: Mapping[str, Any]) -> bool:
        """One sample's payload; True when it ends a step (the health, published last)."""
        self.samples += 1
        if payload.get("schema") != SCHEMA_VERSION:
            self.bad_samples += 1
            return False
        kind = payload.get("kind")
        if kind == "uav_state":
            self.uavs[str(payload.get("uav"))] = dict(payload)
        elif kind == "target_estimate":
            self.targets[str(payload.get("target"))] = dict(payload)
        elif kind == "allocation":
            self.allocation = dict(payload)
        elif kind == "health":
            self.health = dict(payload)
        elif kind == "snapshot":
            self.apply_snapshot(payload)
        else:
            self.bad_samples += 1
            return False
        self.last_update_wall = time.monotonic()
        return kind in ("health", "snapshot")

    def _uav_order(self) -> list[str]:
        names = [u["name"] for u in (self.mission or {}).get("uavs", [])]
        return names + sorted(n for n in self.uavs if n not in names)

    def _target_order(self) -> list[str]:
        names = [t["name"] for t in (self.mission or {}).get("targets", [])]
        return names + sorted(n for n in self.targets if n not in names)

    def health_line(self) -> str:
        h = self.health
        if not h:
            return "health: waiting for the first step"
        rej = h.get("rejected") or {}
        rej_txt = " ".join(f"{k}={v}" for k, v in rej.items() if v) or "none"
        feed = h.get("feed") or {}
        return (
            f"health: step {_f(h.get('step_ms'), 1)} ms | vehicles online "
            f"{h.get('vehicles_online')}/{h.get('vehicles_expected')} | targets estimated "
            f"{h.get('targets_estimated')}/{h.get('targets_expected')} | frames in "
            f"{h.get('frames_in')} out {h.get('frames_out')} | rejected {rej_txt} | feed dropped "
            f"{feed.get('dropped', 0)}"
        )

    def render(self) -> Any:
        from rich import box
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        name = (self.mission or {}).get("name") or "?"
        t = None
        if self.health:
            t = self.health.get("time_s")
        elif self.uavs:
            t = max((p.get("time_s") or 0.0) for p in self.uavs.values())
        alive = {True: "[green]GCS alive[/]", False: "[red]GCS LOST[/]", None: "GCS ?"}
        age = (
            f"{time.monotonic() - self.last_update_wall:.1f} s ago"
            if self.last_update_wall is not None
            else "never"
        )
        header = Text.from_markup(
            f"[bold]standoff[/] mission [bold]{name}[/]  t = {_f(t, 1)} s  "
            f"{alive[self.gcs_alive]}  last update {age}"
        )
        uavs = Table(
            title="UAVs",
            box=box.SIMPLE_HEAD,
            padding=(0, 1),
            collapse_padding=True,
            show_edge=False,
        )
        for col in ("uav", "sys", "link", "mode", "lat, lon", "alt", "hdg/spd", "tgt", "c", "cmd"):
            uavs.add_column(col, no_wrap=True)
        for n in self._uav_order():
            p = self.uavs.get(n) or {}
            link = p.get("link", "?")
            link_txt = f"[green]{link}[/]" if link == "ok" else f"[red]{link}[/]"
            uavs.add_row(
                n,
                str(p.get("sysid", "")),
                link_txt,
                str(p.get("mode", "")),
                f"{_f(p.get('lat'), 4)}, {_f(p.get('lon'), 4)}",
                _f(p.get("alt_m"), 0),
                f"{_f(p.get('heading_deg'), 0)}/{_f(p.get('speed_mps'), 1)}",
                str(p.get("target") or "-"),
                str(p.get("case", "")),
                f"{_f(p.get('cmd_heading_deg'), 0)}/{_f(p.get('cmd_speed_mps'), 1)}",
            )
        tg = Table(
            title="Targets",
            box=box.SIMPLE_HEAD,
            padding=(0, 1),
            collapse_padding=True,
            show_edge=False,
        )
        for col in ("target", "lat, lon", "vn/ve m/s", "sensors", "1-sigma m", "UAVs"):
            tg.add_column(col, no_wrap=True)
        coverage = (self.allocation or {}).get("coverage") or {}
        for n in self._target_order():
            p = self.targets.get(n) or {}
            tg.add_row(
                n,
                f"{_f(p.get('lat'), 5)}, {_f(p.get('lon'), 5)}",
                f"{_f(p.get('vn_mps'), 1)}/{_f(p.get('ve_mps'), 1)}",
                str(p.get("n_sensors", "")),
                _f(p.get("uncertainty_m"), 0),
                ",".join(coverage.get(n, [])) or "-",
            )
        return Group(header, uavs, tg, Text(self.health_line()))


def _f(x: Any, nd: int) -> str:
    if x is None:
        return "-"
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return str(x)


# ---- Zenoh ---------------------------------------------------------------------------------------
def watch_config(zenoh_config: str | None, connect: list[str] | None) -> Any:
    """The watcher's Zenoh config: the file as is, else a peer that connects to ``connect``
    (default :data:`DEFAULT_CONNECT`), listens nowhere and does no multicast scouting (a peer
    keeps retrying, so ``watch`` may start before the GCS)."""
    import zenoh

    if zenoh_config is not None:
        return zenoh.Config.from_file(zenoh_config)
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect or [DEFAULT_CONNECT])))
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def query_snapshot(session: Any, mission_key: str, timeout_s: float) -> dict[str, Any] | None:
    """The first snapshot answering ``standoff/<mission_key>/snapshot`` within ``timeout_s``
    (asked again until then: declarations may take a moment to reach a fresh session)."""
    deadline = time.monotonic() + timeout_s
    selector = f"{KEY_PREFIX}/{mission_key}/snapshot"
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        for reply in session.get(selector, timeout=max(0.1, min(left, 1.0))):
            ok = reply.ok
            if ok is None:
                continue
            try:
                snap = json.loads(ok.payload.to_bytes())
            except ValueError:
                continue
            if isinstance(snap, dict) and snap.get("kind") == "snapshot":
                return snap
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))


def run(args: argparse.Namespace) -> int:
    import zenoh

    mission_key = key_chunk(args.mission) if args.mission else "*"
    try:
        cfg = watch_config(args.zenoh_config, args.connect)
        session = zenoh.open(cfg)
    except (zenoh.ZError, OSError, ValueError) as exc:
        from gcs.feed.publisher import zenoh_error_text

        why = zenoh_error_text(exc)
        print(f"standoff-gcs watch: cannot open the Zenoh session: {why}", file=sys.stderr)
        return 2
    with session:
        if args.once:
            snap = query_snapshot(session, mission_key, args.timeout)
            if snap is None:
                print(
                    f"standoff-gcs watch: no snapshot from standoff/{mission_key} within "
                    f"{args.timeout:g} s",
                    file=sys.stderr,
                )
                return 1
            if args.json:
                print(json.dumps(snap, separators=(",", ":")), flush=True)
            else:
                from rich.console import Console

                view = FeedView()
                view.apply_snapshot(snap)
                view.gcs_alive = True  # it answered
                Console().print(view.render())
            return 0
        return _live(session, mission_key)


def _live(session: Any, mission_key: str) -> int:
    import zenoh
    from rich.console import Console
    from rich.live import Live

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    root = f"{KEY_PREFIX}/{mission_key}"
    view = FeedView()
    console = Console()
    sub = session.declare_subscriber(f"{root}/**", zenoh.handlers.RingChannel(512))
    alive = session.liveliness().declare_subscriber(
        f"{root}/alive/gcs", zenoh.handlers.RingChannel(16), history=True
    )
    try:
        snap = query_snapshot(session, mission_key, 1.0)
        if snap is not None:
            view.apply_snapshot(snap)
            view.gcs_alive = True
        with Live(view.render(), console=console, auto_refresh=False, transient=False) as live:
            live.refresh()
            last_draw = time.monotonic()
            while not stop.is_set():
                changed = False
                while (s := sub.try_recv()) is not None:
                    try:
                        payload = json.loads(s.payload.to_bytes())
                    except ValueError:
                        view.bad_samples += 1
                        continue
                    if isinstance(payload, dict):
                        changed = view.apply(payload) or changed
                while (tok := alive.try_recv()) is not None:
                    view.gcs_alive = tok.kind == zenoh.SampleKind.PUT
                    changed = True
                now = time.monotonic()
                if changed or now - last_draw >= 1.0:  # at each step, and the "ago" clock
                    live.update(view.render(), refresh=True)
                    last_draw = now
                stop.wait(0.05)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sub.undeclare()
        alive.undeclare()
    return 0


__all__ = ["DEFAULT_CONNECT", "FeedView", "query_snapshot", "register", "run", "watch_config"]
