"""Dispatch: every decoded message taken or refused, with the reason returned, never stored.

:meth:`Dispatcher.dispatch` routes one message (BEARING_REPORT to the
:class:`~gcs.daemon.scans.ScanGatherer`, COMMAND_ACK to the
:class:`~gcs.daemon.setpoints.SetpointSender`, the rest to the
:class:`~gcs.daemon.vehicles.VehicleRegistry`) and returns a :class:`Dispatched`: the reason it
was refused (None: taken), the discovery or mode change it caused and the TIMESYNC request
(``ts1``) to answer. Every message counts exactly once: in ``received[type]``, in the registry's
``rejected[reason]``, or (a mission vehicle heard before its HEARTBEAT: ``undiscovered``) in
its ``ignored[reason]``. A handler that raises never stops the daemon: the message is refused as
``handler_error``, said at warning level once per message type and at debug level after.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from typing import Any

from gcs.daemon.scans import ScanGatherer
from gcs.daemon.setpoints import SetpointSender
from gcs.daemon.vehicles import TAKEN, Event, Taken, VehicleRegistry
from gcs.dialect import mavlink as mav

log = logging.getLogger(__name__)

MAVLinkMessage = Any


@dataclass(frozen=True)
class Dispatched:
    """What one message did (see module docs)."""

    reason: str | None = None  # why it was refused (None: taken)
    event: Event | None = None
    time_request: int | None = None  # ts1 (ns) of the vehicle's own TIMESYNC request
    ack: tuple[int, int] | None = None  # (command, result) of a COMMAND_ACK


_TAKEN = Dispatched()  # taken, nothing to act on: one shared verdict (frozen), not one a message
_REFUSED: dict[str, Dispatched] = {}  # reason -> its shared verdict


def _refused(reason: str | None) -> Dispatched:
    if reason is None:
        return _TAKEN
    d = _REFUSED.get(reason)
    if d is None:
        d = _REFUSED[reason] = Dispatched(reason)
    return d


# telemetry the daemon only counts as "heard" (gcs.daemon.vehicles: no state a step reads)
STATUS_ONLY = frozenset({"ATTITUDE", "SYS_STATUS", "EXTENDED_SYS_STATE"})
_SENSOR_HEARTBEAT_COMPONENTS = frozenset(range(2, 256))  # not the autopilot (component 1)


def after_step(msg: MAVLinkMessage) -> bool:
    """Whether ``msg`` may wait until the steps of its loop turn have run: nothing a step reads
    changes with it. A TIMESYNC reply (``tc1`` != 0: the clock fit, ~250 us, moves the clock map
    by microseconds; this turn's step keeps the map it had), the status-only telemetry
    (:data:`STATUS_ONLY`) and a HEARTBEAT of a component that is not the autopilot (the bearing
    sensor's). Not: the vehicles' own TIMESYNC requests (answered at once, their round trip
    counts), the autopilot's HEARTBEAT (its mode decides who is commanded), COMMAND_ACKs,
    telemetry, scans."""
    t = msg.get_type()
    if t == "TIMESYNC":
        return int(msg.tc1) != 0
    if t == "HEARTBEAT":
        return (
            int(msg.get_srcComponent()) in _SENSOR_HEARTBEAT_COMPONENTS
            and int(msg.type) != mav.MAV_TYPE_GCS
        )
    return t in STATUS_ONLY


def src_system(msg: MAVLinkMessage) -> int | None:
    try:
        return int(msg.get_srcSystem())
    except Exception:
        return None


class Dispatcher:
    """Routes messages to the registry, the scan gatherer and the setpoint sender."""

    def __init__(
        self, registry: VehicleRegistry, gatherer: ScanGatherer, setpoints: SetpointSender
    ) -> None:
        self.registry = registry
        self.gatherer = gatherer
        self.setpoints = setpoints
        self.received: Counter[str] = Counter()  # accepted messages by type
        self._handler_errors: set[str] = set()  # message types whose handler failed

    def dispatch(self, msg: MAVLinkMessage, now: float) -> Dispatched:
        """Take or refuse ``msg`` received at ground time ``now``."""
        try:
            d = self._route(msg, now)
        except Exception as exc:  # a message must never stop the daemon
            kind = str(msg.get_type())
            first = kind not in self._handler_errors  # said once per type, then at debug
            self._handler_errors.add(kind)
            log.log(
                logging.WARNING if first else logging.DEBUG,
                "message %s refused: %r%s",
                kind,
                exc,
                " (further ones at debug level, counted as handler_error)" if first else "",
                extra={"sysid": src_system(msg)},
                exc_info=log.isEnabledFor(logging.DEBUG),
            )
            self.registry.reject("handler_error")
            return _refused("handler_error")
        if d.reason is None:
            t = msg.get_type()
            self.received[t if type(t) is str else str(t)] += 1
        return d

    def _route(self, msg: MAVLinkMessage, now: float) -> Dispatched:
        t = msg.get_type()
        sysid = int(msg.get_srcSystem())
        reg = self.registry
        if t == "BEARING_REPORT" or t == "COMMAND_ACK":
            if sysid not in reg.by_sysid:
                if sysid not in reg.expected:
                    return _refused(reg.reject("unknown_system").refused)
                return _refused(reg.ignore("undiscovered").refused)
            if t == "COMMAND_ACK":
                self.setpoints.on_ack(msg)
                return Dispatched(ack=(int(msg.command), int(msg.result)))
            reason = self.gatherer.add(msg, now)
            if reason is not None:
                return _refused(reg.reject(reason).refused)
            reg.by_sysid[sysid].last_heard_wall = now
            return _TAKEN
        taken: Taken = reg.handle(msg, now, True)
        if taken is TAKEN:
            return _TAKEN
        if taken.event is None and taken.time_request is None:
            return _refused(taken.refused)
        return Dispatched(taken.refused, taken.event, taken.time_request)


__all__ = ["STATUS_ONLY", "Dispatched", "Dispatcher", "after_step", "src_system"]
