"""``standoff-gcs watch``: the operators' live terminal view of the status feed.

    standoff-gcs watch                                  # the GCS on tcp/127.0.0.1:7447
    standoff-gcs watch --connect tcp/10.0.0.5:7447 --mission paper-4uav
    standoff-gcs watch --zenoh-config config/zenoh/operator.json5
    standoff-gcs watch --once --json                    # print the snapshot and exit

Live mode shows UAVs, targets, allocation, health and the daemon's open problems (rich; fitted
to the terminal, 12 UAVs and 5 targets in 80x24), redrawn whenever a step's samples arrived and
every second (so that silence shows: a feed silent for ``--stale-after`` seconds is shown as
stale, every UAV link as ``stale`` and the online count as ``?``; a GCS whose liveliness token
went away as ``GCS LOST``); it starts from the snapshot (``standoff/<mission>/snapshot``) and
follows the GCS's liveliness token. Samples are received through Zenoh ring channels and drained
by the display loop (no work in Zenoh callbacks); Ctrl-C or SIGTERM exits 0 after closing the
session.

``--once`` queries the snapshot, prints it (``--json``: the JSON payload, one line; otherwise
the tables once) and exits: 0 with a snapshot, 1 when no GCS answered within ``--timeout``.
Without ``--mission`` every mission on the network is watched (``standoff/*``); ``--once`` then
prints the first snapshot that answers.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
import time
from collections.abc import Mapping
from typing import Any

from gcs.feed.schema import KEY_PREFIX, SCHEMA_VERSION, key_chunk

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"

log = logging.getLogger(__name__)


def add_feed_source_arguments(p: Any) -> None:
    """``--zenoh-config FILE`` or ``--connect ENDPOINT`` (repeatable): where a feed reader
    (``watch``, ``web``) joins the status feed; :func:`watch_config` turns them into a config."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 config file")
    src.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help=f"endpoint of the GCS or a router (default {DEFAULT_CONNECT}); repeatable",
    )


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "watch",
        help="live terminal view of the operator status feed (Zenoh)",
        description="Watch the ground station's status feed over Zenoh: UAVs, targets, "
        "allocation and health, refreshed each step.",
    )
    add_feed_source_arguments(p)
    p.add_argument("--mission", metavar="NAME", help="mission name (default: any mission)")
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--json", action="store_true", help="with --once: print the snapshot JSON")
    p.add_argument(
        "--timeout", type=float, default=5.0, help="with --once: seconds to wait for a snapshot"
    )
    p.add_argument(
        "--stale-after",
        type=float,
        default=STALE_AFTER_S,
        metavar="S",
        help=f"show the feed as stale after S wall seconds without a sample (default "
        f"{STALE_AFTER_S:g})",
    )
    p.set_defaults(func=run)


# ---- the model and its rendering (pure; no Zenoh) ------------------------------------------------
STALE_AFTER_S = 5.0  # wall s without any sample before the whole feed is shown as stale
WIDTH_MIN = 80


class FeedView:
    """The latest payload of every topic of one or more missions, and its rich rendering.

    Staleness (shown as such, never as the last good word): the whole feed is *stale* when no
    sample arrived for ``stale_after_s`` wall seconds (every UAV's link then reads ``stale``
    and the online count ``?``); the GCS is *LOST* when its liveliness token went away; a UAV
    is *stale* when its state is two steps or more behind the newest step. ``seen s`` is the age
    of the vehicle's last frame as the daemon last said, plus the time since that was said.
    """

    def __init__(self, stale_after_s: float = STALE_AFTER_S) -> None:
        self.mission: dict[str, Any] | None = None
        self.uavs: dict[str, dict[str, Any]] = {}
        self.targets: dict[str, dict[str, Any]] = {}
        self.allocation: dict[str, Any] | None = None
        self.health: dict[str, Any] | None = None
        self.gcs_alive: bool | None = None
        self.last_update_wall: float | None = None
        self.uav_wall: dict[str, float] = {}  # wall time each UAV's state arrived
        self.stale_after_s = float(stale_after_s)
        self.samples = 0
        self.bad_samples = 0

    def apply_snapshot(self, snap: Mapping[str, Any], now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self.mission = dict(snap.get("mission") or {}) or self.mission
        for name, p in (snap.get("uavs") or {}).items():
            if p:
                self.uavs[str(name)] = dict(p)
                self.uav_wall[str(name)] = now
        for name, p in (snap.get("targets") or {}).items():
            if p:
                self.targets[str(name)] = dict(p)
        if snap.get("allocation"):
            self.allocation = dict(snap["allocation"])
        if snap.get("health"):
            self.health = dict(snap["health"])
        self.last_update_wall = now

    def apply(self, payload: Mapping[str, Any], now: float | None = None) -> bool:
        """One sample's payload; True when it ends a step (the health, published last)."""
        now = time.monotonic() if now is None else now
        self.samples += 1
        if payload.get("schema") != SCHEMA_VERSION:
            self.bad_samples += 1
            return False
        kind = payload.get("kind")
        if kind == "uav_state":
            name = str(payload.get("uav"))
            self.uavs[name] = dict(payload)
            self.uav_wall[name] = now
        elif kind == "target_estimate":
            self.targets[str(payload.get("target"))] = dict(payload)
        elif kind == "allocation":
            self.allocation = dict(payload)
        elif kind == "health":
            self.health = dict(payload)
        elif kind == "snapshot":
            self.apply_snapshot(payload, now)
        else:
            self.bad_samples += 1
            return False
        self.last_update_wall = now
        return kind in ("health", "snapshot")

    # ---- state ---------------------------------------------------------------------------------
    def _uav_order(self) -> list[str]:
        names = [u["name"] for u in (self.mission or {}).get("uavs", [])]
        return names + sorted(n for n in self.uavs if n not in names)

    def _target_order(self) -> list[str]:
        names = [t["name"] for t in (self.mission or {}).get("targets", [])]
        return names + sorted(n for n in self.targets if n not in names)

    def silent_s(self, now: float) -> float | None:
        """Wall seconds since the last sample (None: never one)."""
        return None if self.last_update_wall is None else max(0.0, now - self.last_update_wall)

    def feed_stale(self, now: float) -> bool:
        s = self.silent_s(now)
        return s is not None and s > self.stale_after_s

    def mission_time_s(self) -> float | None:
        if self.health and self.health.get("time_s") is not None:
            return float(self.health["time_s"])
        times = [float(p["time_s"]) for p in self.uavs.values() if p.get("time_s") is not None]
        return max(times) if times else None

    def uav_stale(self, name: str) -> bool:
        """The UAV's state is two steps or more behind the newest step."""
        p = self.uavs.get(name)
        t_new = self.mission_time_s()
        if p is None or t_new is None or p.get("time_s") is None:
            return False
        dt = float((self.mission or {}).get("dt_s") or 1.0)
        return float(p["time_s"]) < t_new - 1.5 * dt

    def link_of(self, name: str, now: float) -> str:
        """ok / lost / unseen as the daemon said, or stale (feed or this UAV silent)."""
        p = self.uavs.get(name)
        if p is None:
            return "?"
        if self.feed_stale(now) or self.uav_stale(name):
            return "stale"
        return str(p.get("link", "?"))

    def seen_s(self, name: str, now: float) -> float | None:
        p = self.uavs.get(name) or {}
        seen = p.get("last_seen_s")
        if seen is None:
            return None
        return float(seen) + max(0.0, now - self.uav_wall.get(name, now))

    # ---- text ----------------------------------------------------------------------------------
    def health_line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        h = self.health
        if not h:
            return "health: waiting for the first step"
        rej = h.get("rejected") or {}
        rej_txt = " ".join(f"{k}={v}" for k, v in rej.items() if v) or "none"
        feed = h.get("feed") or {}
        online = "?" if self.feed_stale(now) else h.get("vehicles_online")
        return (
            f"health: step {_f(h.get('step_ms'), 1)} ms | vehicles online "
            f"{online}/{h.get('vehicles_expected')} | targets estimated "
            f"{h.get('targets_estimated')}/{h.get('targets_expected')} | frames in "
            f"{h.get('frames_in')} out {h.get('frames_out')} | rejected {rej_txt} | feed dropped "
            f"{feed.get('dropped', 0)}"
        )

    def wind_text(self) -> str:
        """The estimated wind of the health feed (fleet mean), '' when none was sent."""
        wind = (self.health or {}).get("wind") or {}
        if wind.get("speed_mps") is None:
            return ""
        return f"wind {_f(wind.get('speed_mps'), 1)} m/s from {_f(wind.get('from_deg'), 0)}°"

    def problem_lines(self) -> list[tuple[str, str]]:
        """(severity, text) per problem code (same-code problems on one line, errors first)."""
        probs = list((self.health or {}).get("problems") or [])
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for p in probs:
            groups.setdefault(str(p.get("code")), []).append(p)
        out: list[tuple[str, str]] = []
        for code, ps in groups.items():
            sev = "error" if any(p.get("severity") == "error" for p in ps) else "warning"
            since = min(float(p.get("since_s") or 0.0) for p in ps)
            if len(ps) == 1:
                p = ps[0]
                text = f"t={since:.0f} s {code}: {p.get('message')}"
            else:
                subjects = ", ".join(str(p.get("subject")) for p in ps)
                text = f"t={since:.0f} s {code} x{len(ps)}: {subjects}"
            out.append((sev, text))
        out.sort(key=lambda st: st[0] != "error")
        return out

    def render(self, now: float | None = None, height: int | None = None) -> Any:
        """The view (a rich renderable) at wall time ``now``, fitted to ``height`` lines
        (None: everything). Designed for 80 columns: 12 UAVs, 5 targets, health and problems fit
        80x24."""
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        now = time.monotonic() if now is None else now
        name = (self.mission or {}).get("name") or (self.health or {}).get("mission") or "?"
        t = self.mission_time_s()
        alive = {True: "[green]GCS alive[/]", False: "[bold red]GCS LOST[/]", None: "GCS ?"}
        silent = self.silent_s(now)
        if silent is None:
            age = "[yellow]no update yet[/]"
        elif self.feed_stale(now):
            age = f"[bold red]FEED STALE {silent:.0f} s[/]"
        else:
            age = f"updated {silent:.1f} s ago"
        header = Text.from_markup(
            f"[bold]{name}[/] t = {_f(t, 1)} s  {alive[self.gcs_alive]}  {age}  {self.wind_text()}",
            overflow="fold",
        )

        def table() -> Table:
            tb = Table(box=None, padding=(0, 1, 0, 0), pad_edge=False, header_style="bold")
            return tb

        uav_names = self._uav_order()
        tgt_names = self._target_order()
        probs = self.problem_lines()
        # lines: header 1, UAV head 1 + rows, target head 1 + rows, health 2, problems >= 1
        fixed = 1 + 1 + 1 + len(tgt_names) + 2
        room = None if height is None else max(3, height - fixed - max(1, min(len(probs), 3)))
        shown_uavs = uav_names
        if room is not None and len(uav_names) > room:
            shown_uavs = uav_names[: room - 1]
        uavs = table()
        for col, just in (
            ("uav", "left"),
            ("link", "left"),
            ("mode", "left"),
            ("E km", "right"),
            ("N km", "right"),
            ("alt m", "right"),
            ("hdg°", "right"),
            ("m/s", "right"),
            ("target", "left"),
            ("case", "right"),
            ("cmd°", "right"),
            ("m/s", "right"),
            ("seen s", "right"),
        ):
            uavs.add_column(col, justify=just, no_wrap=True, overflow="ellipsis")  # type: ignore[arg-type]
        for n in shown_uavs:
            p = self.uavs.get(n) or {}
            link = self.link_of(n, now)
            color = {"ok": "green", "stale": "yellow"}.get(link, "red")
            seen = self.seen_s(n, now)
            seen_txt = _f(seen, 1)
            if seen is not None and seen > self.stale_after_s:
                seen_txt = f"[yellow]{seen_txt}[/]"
            uavs.add_row(
                n,
                f"[{color}]{link}[/]",
                str(p.get("mode", "")),
                _km(p.get("x_m")),
                _km(p.get("y_m")),
                _f(p.get("alt_m"), 0),
                _f(p.get("heading_deg"), 0),
                _f(p.get("speed_mps"), 1),
                str(p.get("target") or "-"),
                str(p.get("case", "")),
                _f(p.get("cmd_heading_deg"), 0),
                _f(p.get("cmd_speed_mps"), 1),
                seen_txt,
            )
        if len(shown_uavs) < len(uav_names):
            uavs.add_row(f"+{len(uav_names) - len(shown_uavs)} more", *[""] * 12)
        tg = table()
        for col, just in (
            ("target", "left"),
            ("E km", "right"),
            ("N km", "right"),
            ("vn m/s", "right"),
            ("ve m/s", "right"),
            ("sensors", "right"),
            ("1σ m", "right"),
            ("UAVs (K)", "left"),
        ):
            tg.add_column(col, justify=just, no_wrap=True, overflow="ellipsis")  # type: ignore[arg-type]
        coverage = (self.allocation or {}).get("coverage") or {}
        k = (self.allocation or {}).get("coverage_k")
        for n in tgt_names:
            p = self.targets.get(n) or {}
            foll = coverage.get(n, [])
            foll_txt = ",".join(foll) or "-"
            if k is not None and len(foll) < int(k):
                foll_txt = f"[red]{foll_txt} ({len(foll)}/{k})[/]"
            tg.add_row(
                n,
                _km(p.get("x_m")),
                _km(p.get("y_m")),
                _f(p.get("vn_mps"), 1),
                _f(p.get("ve_mps"), 1),
                str(p.get("n_sensors", "")),
                _f(p.get("uncertainty_m"), 0),
                foll_txt,
            )
        health = Text(self.health_line(now), overflow="fold")
        if self.feed_stale(now) or self.gcs_alive is False:
            health.stylize("dim")  # the daemon's last word, not the present
        lines: list[Any] = [header, uavs, tg, health]
        stale = self.feed_stale(now) or self.gcs_alive is False
        if not probs:
            lines.append(
                Text("problems: none as last said (the feed is silent)", style="dim")
                if stale
                else Text.from_markup("[green]problems: none[/]")
            )
        else:
            more = 1 if len(shown_uavs) < len(uav_names) else 0
            left = None if height is None else max(1, height - fixed - len(shown_uavs) - more)
            shown = probs if left is None or len(probs) <= left else probs[: max(0, left - 1)]
            for sev, text in shown:
                color = "red" if sev == "error" else "yellow"
                tag = "ERR " if sev == "error" else "WARN"
                lines.append(
                    Text.from_markup(f"[{color}]{tag}[/] ", overflow="ellipsis")
                    + Text(text, overflow="ellipsis", no_wrap=True)
                )
            if len(shown) < len(probs):
                lines.append(Text(f"... {len(probs) - len(shown)} more problems"))
        return Group(*lines)


def _f(x: Any, nd: int) -> str:
    if x is None:
        return "-"
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return str(x)


def _km(x_m: Any) -> str:
    """Metres shown as km with one decimal ("-" when none)."""
    if x_m is None:
        return "-"
    try:
        return f"{float(x_m) / 1000.0:.1f}"
    except (TypeError, ValueError):
        return str(x_m)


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

        log.error("standoff-gcs watch: cannot open the Zenoh session: %s", zenoh_error_text(exc))
        return 2
    with session:
        if args.once:
            snap = query_snapshot(session, mission_key, args.timeout)
            if snap is None:
                log.error(
                    "standoff-gcs watch: no snapshot from standoff/%s within %g s",
                    mission_key,
                    args.timeout,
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
        return _live(session, mission_key, float(args.stale_after))


def _live(session: Any, mission_key: str, stale_after_s: float = STALE_AFTER_S) -> int:
    import zenoh
    from rich.console import Console
    from rich.live import Live

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    root = f"{KEY_PREFIX}/{mission_key}"
    view = FeedView(stale_after_s)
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

        def draw() -> Any:
            return view.render(height=console.size.height - 1)

        with Live(draw(), console=console, auto_refresh=False, transient=False) as live:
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
                    live.update(draw(), refresh=True)
                    last_draw = now
                stop.wait(0.05)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sub.undeclare()
        alive.undeclare()
    return 0


__all__ = [
    "DEFAULT_CONNECT",
    "FeedView",
    "add_feed_source_arguments",
    "query_snapshot",
    "register",
    "run",
    "watch_config",
]
