"""Vehicle events: discovery and mode changes, acted on at a bounded rate.

:meth:`ModeWatcher.on_event` takes a registry :class:`~gcs.daemon.vehicles.Event` and returns
the :class:`ModeAction` values the daemon carries out (a GCS heartbeat to a new vehicle, its
setpoints cancelled when it is out of GUIDED, its last setpoint resent when it is back), and
says the ``not_guided`` problem (:mod:`gcs.daemon.problems`) once when it starts and once when it
ends. A vehicle's mode changes are acted on in a burst of :data:`MODE_EVENT_BURST`, then at most
once per ``min_s`` wall seconds (a token bucket); the changes beyond are returned as
``suppressed`` (the daemon counts them) and the newest state acted on a period later
(:meth:`ModeWatcher.catch_up`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Literal

from gcs.daemon.problems import Problems
from gcs.daemon.vehicles import Event, VehicleRegistry
from gcs.link.autopilots import is_guided, mode_name

log = logging.getLogger(__name__)

MODE_EVENT_BURST = 3  # mode changes of one vehicle acted on at once before the rate limit


@dataclass(frozen=True)
class ModeAction:
    """What to do about one vehicle: ``heartbeat`` (let it know a GCS is there), ``cancel`` its
    outstanding setpoints, ``resend`` its last setpoint; ``suppressed``: a change beyond the rate
    limit, to be counted (acted on later by :meth:`ModeWatcher.catch_up`)."""

    kind: Literal["heartbeat", "cancel", "resend", "suppressed"]
    sysid: int


class ModeWatcher:
    """Discovery and mode-change handling of one daemon (see module docs)."""

    def __init__(self, registry: VehicleRegistry, problems: Problems, min_s: float = 1.0) -> None:
        self.registry = registry
        self.problems = problems
        self.min_s = float(min_s)
        self._acted: dict[int, tuple[float, float]] = {}  # sysid -> (tokens, when)
        self._due: dict[int, float] = {}  # sysid -> when a suppressed change is acted on

    def on_event(self, ev: Event, now: float, t_s: float) -> list[ModeAction]:
        """Act on ``ev`` at wall time ``now`` (``t_s``: mission time, for the problems)."""
        v = ev.vehicle
        mode = mode_name(v.autopilot, v.custom_mode)
        ids: dict[str, Any] = {"sysid": v.sysid, "uav": v.name}
        if ev.kind == "discovered":
            ap = v.autopilot or "unknown autopilot"
            log.info(
                "discovered system %d as %s (%s, mode %s)",
                v.sysid,
                v.name,
                ap,
                mode,
                extra={"t_s": t_s, **ids},
            )
            if not v.guided:
                self.problems.raise_(
                    "not_guided",
                    v.name,
                    f"{v.name} (system {v.sysid}) is in {mode}, not GUIDED: not commanded",
                    t_s,
                    **ids,
                )
            return [ModeAction("heartbeat", v.sysid)]
        out: list[ModeAction] = []
        if not v.guided:
            out.append(ModeAction("cancel", v.sysid))  # never command a vehicle out of GUIDED
        if not self._token(v.sysid, now):
            # a vehicle toggling modes (or someone forging its heartbeats): act once per period
            self._due.setdefault(v.sysid, now + self.min_s)
            return [*out, ModeAction("suppressed", v.sysid)]
        old = mode_name(v.autopilot, ev.old_mode)
        if v.guided:
            log.info(
                "%s (system %d) back in GUIDED from %s: resending",
                v.name,
                v.sysid,
                old,
                extra={"t_s": t_s, **ids},
            )
            self.problems.clear("not_guided", v.name, t_s, "back in GUIDED", **ids)
            out.append(ModeAction("resend", v.sysid))
        elif is_guided(v.autopilot, ev.old_mode):
            self.problems.raise_(
                "not_guided",
                v.name,
                f"{v.name} (system {v.sysid}) left GUIDED for {mode}: not commanded",
                t_s,
                **ids,
            )
        else:
            ids["t_s"] = t_s
            log.info("%s (system %d) mode %s -> %s", v.name, v.sysid, old, mode, extra=ids)
        return out

    def _token(self, sysid: int, now: float) -> bool:
        """Token bucket per vehicle: a burst of MODE_EVENT_BURST mode changes is acted on at
        once (an operator switching out and back), then one per ``min_s``."""
        period = max(self.min_s, 1e-9)
        tokens, last = self._acted.get(sysid, (float(MODE_EVENT_BURST), now))
        tokens = min(float(MODE_EVENT_BURST), tokens + (now - last) / period)
        if tokens < 1.0:
            self._acted[sysid] = (tokens, now)
            return False
        self._acted[sysid] = (tokens - 1.0, now)
        return True

    def pending(self) -> bool:
        return bool(self._due)

    def catch_up(self, now: float) -> list[ModeAction]:
        """Act on the newest mode of vehicles whose changes were suppressed, once due."""
        out: list[ModeAction] = []
        for sysid, due in list(self._due.items()):
            if now < due:
                continue
            del self._due[sysid]
            v = self.registry.by_sysid.get(sysid)
            if v is None:
                continue
            if v.guided:
                log.info("%s (system %d) in GUIDED after mode changes: resending", v.name, sysid)
                out.append(ModeAction("resend", sysid))
            else:
                mode = mode_name(v.autopilot, v.custom_mode)
                log.info("%s (system %d) in %s: not commanded", v.name, sysid, mode)
        return out


__all__ = ["MODE_EVENT_BURST", "ModeAction", "ModeWatcher"]
