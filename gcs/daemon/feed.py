"""Wiring the operator status feed (:mod:`gcs.feed`) to the daemon: one listener per step.

The feed is only told about a step after its setpoints left (``Daemon.step_listeners``), and
:meth:`gcs.feed.publisher.StatusFeed.publish_step` only queues it, so the feed adds nothing to the
daemon's latency.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from gcs.daemon.runner import Daemon, _mode_name
from gcs.types import StepInput, StepOutput


def vehicle_infos(daemon: Daemon, now_wall: float) -> tuple[Any, ...]:
    """One :class:`gcs.feed.schema.VehicleInfo` per mission UAV."""
    from gcs.feed.schema import VehicleInfo

    reg = daemon.registry
    out = []
    for u in daemon.mission.uavs:
        v = reg.by_sysid.get(int(u.sysid))
        if v is None:
            out.append(VehicleInfo(int(u.sysid), u.name))
            continue
        lat = lon = alt = None
        if v.samples:
            p = v.samples[-1].position_m
            lat, lon, alt = (float(x) for x in daemon.frame.to_geodetic(*map(float, p)))
        out.append(
            VehicleInfo(
                int(u.sysid),
                u.name,
                link="ok" if v.online(now_wall, reg.lost_after_s) else "lost",
                mode=_mode_name(v.custom_mode, v.autopilot),
                last_seen_s=max(0.0, now_wall - v.last_heard_wall),
                lat_deg=lat,
                lon_deg=lon,
                alt_m=alt,
            )
        )
    return tuple(out)


def daemon_health(daemon: Daemon) -> dict[str, Any]:
    """The feed's health dict: :func:`gcs.feed.schema.health_from_counters` of the daemon's
    counters, with ``rejected`` replaced by every refusal by reason (:meth:`Daemon.rejections`:
    the link's frame checks, unsigned included, and the daemon's own), plus ``degraded``,
    ``uncovered_targets`` (targets the last step left with fewer than K followers) and
    ``events`` (lost, rejoined, resumed, ...) and ``problems`` (:attr:`Daemon.problems`, open
    now)."""
    from gcs.feed.schema import health_from_counters

    c = daemon.counters()
    health = health_from_counters(c)
    health["rejected"] = daemon.rejections()
    health["degraded"] = bool(c["degraded"])
    health["uncovered_targets"] = list(c["uncovered_targets"])
    health["events"] = dict(c["events"])
    health["problems"] = daemon.problems.active()
    return health


def attach_feed(daemon: Daemon, zenoh_config: str | None, connect: Sequence[str] = ()) -> Any:
    """Open a :class:`StatusFeed` for the daemon's mission and publish every step to it."""
    from gcs.feed.publisher import StatusFeed, feed_config

    feed = StatusFeed(daemon.mission, feed_config(zenoh_config, connect=list(connect)))

    def publish(inp: StepInput, out: StepOutput) -> None:
        now = time.perf_counter()
        health = daemon_health(daemon)
        feed.publish_step(inp.time_s, out, inp.fleet, vehicle_infos(daemon, now), health)

    daemon.step_listeners.append(publish)
    daemon.close_hooks.append(feed.close)
    return feed
