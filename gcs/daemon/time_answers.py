"""Answers to a vehicle's own TIMESYNC requests, by the MAVLink convention.

A vehicle that synchronises its clock to the ground station's (PX4 and ArduPilot can) sends
TIMESYNC with ``tc1 = 0`` and ``ts1`` = its own clock (ns). :meth:`TimeAnswers.answer` returns
the answer, ``tc1`` = the ground station's clock (ns, the ground clock of
:mod:`gcs.link.ground_clock`) and ``ts1`` echoed, for the daemon to send to that vehicle only; a
burst from one vehicle is answered at most every :data:`TIME_ANSWER_MIN_S` (the others are
counted by the daemon as ``timesync_requests_unanswered``).
"""

from __future__ import annotations

import math
from typing import Any

from gcs.dialect import mavlink as mav

TIME_ANSWER_MIN_S = 0.05  # a vehicle's own TIMESYNC requests are answered at most this often


class TimeAnswers:
    """Per vehicle, when it was last answered (see module docs)."""

    def __init__(self, min_s: float = TIME_ANSWER_MIN_S) -> None:
        self.min_s = float(min_s)
        self._answered: dict[int, float] = {}  # sysid -> ground time of its last answer

    def answer(self, sysid: int, ts1_ns: int, now: float) -> Any | None:
        """The TIMESYNC answer to ``sysid``'s request at ground time ``now`` (None: too soon)."""
        if now - self._answered.get(sysid, -math.inf) < self.min_s:
            return None
        self._answered[sysid] = now
        return mav.MAVLink_timesync_message(int(round(now * 1e9)), int(ts1_ns))


__all__ = ["TIME_ANSWER_MIN_S", "TimeAnswers"]
