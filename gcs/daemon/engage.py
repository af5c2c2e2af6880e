"""Engaging the fleet (``run --engage``): put every discovered vehicle into its guided mode once.

Each vehicle goes through a small state machine (:class:`EngageState`):

* ``NEW`` -> ``ENGAGED`` when it is found in its guided mode already (nothing is sent);
* ``NEW`` -> ``TRYING`` when it is not: a DO_SET_MODE to its autopilot's guided mode
  (ArduPilot GUIDED, PX4 Guided Course: :func:`gcs.link.autopilots.cmd_engage`) goes out, again
  every :data:`RETRY_S` wall seconds, at most :data:`MAX_TRIES` times (then ``GAVE_UP``);
* ``TRYING`` / ``GAVE_UP`` -> ``ENGAGED`` once it reports its guided mode.

``ENGAGED`` is final: a vehicle the operator takes out of GUIDED afterwards is left alone (the
operator decides).

:meth:`Engager.orders` returns the :class:`EngageOrder` values to send; the daemon sends them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from gcs.daemon.vehicles import VehicleState
from gcs.link.autopilots import ARDUPILOT

MAX_TRIES = 10  # DO_SET_MODE tries per vehicle before giving up
RETRY_S = 1.0  # wall s between tries


class EngageState(Enum):
    NEW = "new"
    TRYING = "trying"
    ENGAGED = "engaged"
    GAVE_UP = "gave_up"


@dataclass
class Engagement:
    """One vehicle's engagement: its state, tries so far and when the last went out."""

    state: EngageState = EngageState.NEW
    tries: int = 0
    last_try: float = -math.inf


@dataclass(frozen=True)
class EngageOrder:
    """Send DO_SET_MODE (guided) to ``sysid`` (``autopilot``: its kind), try number ``attempt``."""

    sysid: int
    name: str
    autopilot: str
    attempt: int

    @property
    def mode(self) -> str:
        return "GUIDED" if self.autopilot == ARDUPILOT else "GUIDED_COURSE"


class Engager:
    """The engage state machine of every discovered vehicle (see module docs)."""

    def __init__(self, max_tries: int = MAX_TRIES, retry_s: float = RETRY_S) -> None:
        self.max_tries = int(max_tries)
        self.retry_s = float(retry_s)
        self.vehicles: dict[int, Engagement] = {}

    def state(self, sysid: int) -> EngageState:
        e = self.vehicles.get(sysid)
        return EngageState.NEW if e is None else e.state

    def orders(self, vehicles: list[VehicleState], now: float) -> list[EngageOrder]:
        """Advance every vehicle's state at wall time ``now``; the tries due now."""
        out: list[EngageOrder] = []
        for v in vehicles:
            e = self.vehicles.setdefault(v.sysid, Engagement())
            if e.state is EngageState.ENGAGED:
                continue
            if v.guided:
                e.state = EngageState.ENGAGED  # found guided, or engaged: the operator decides
                continue
            if e.state is EngageState.GAVE_UP or now - e.last_try < self.retry_s:
                continue
            e.tries += 1
            e.last_try = now
            e.state = EngageState.TRYING if e.tries < self.max_tries else EngageState.GAVE_UP
            out.append(EngageOrder(v.sysid, v.name, v.autopilot or ARDUPILOT, e.tries))
        return out


__all__ = ["EngageOrder", "EngageState", "Engagement", "Engager", "MAX_TRIES", "RETRY_S"]
