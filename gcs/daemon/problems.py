"""Problems said at once: the daemon's list of what is wrong now, each said when it starts and
when it ends (never every step).

:class:`Problems` is a small state machine keyed by (code, subject): :meth:`Problems.raise_`
opens a problem (logged at warning level, or error for ``severity="error"``, once) and
:meth:`Problems.clear` closes it (logged at info level, once); raising an open problem again only
updates its message, clearing a closed one does nothing. :meth:`Problems.active` is the list the
status feed publishes in its health payload (``problems``, see :mod:`gcs.feed.schema`).

Codes (``subject`` in brackets; the daemon raises them from :mod:`gcs.daemon.runner`):

* ``unknown_system`` [``system N``]: a system the mission does not know is talking; ends
  :data:`UNKNOWN_QUIET_S` wall seconds after its last frame;
* ``not_guided`` [UAV]: a vehicle is not in GUIDED (it left it, or was found in another mode), so
  it is not commanded; ends when it is back in GUIDED;
* ``vehicle_lost`` [UAV] (error): silent for ``lost_after_s``; ends when heard again;
* ``target_uncovered`` [target] (error): the last step left the target with no follower;
* ``coverage_degraded`` [target]: followed, but by fewer than K UAVs;
* ``step_incomplete`` [-]: steps ran without every scan of the fleet (the scan timeout);
  ends after :data:`CLEAR_AFTER_STEPS` complete steps in a row;
* ``step_late`` [-]: a step's setpoints left more than ``late_s`` wall seconds after its last
  report arrived; ends after :data:`CLEAR_AFTER_STEPS` steps on time;
* ``step_failed`` [-] (error): a step raised (its traceback is in the log); ends with the next
  step that succeeds;
* ``clock_unsynced`` [UAV]: the vehicle's clock cannot be mapped onto the mission clock (raised
  by the clock synchronisation through :meth:`Problems.raise_`, cleared by :meth:`clear`);
* ``feed_not_started`` [-]: the operator status feed could not be opened.

Times: ``since_s`` is mission time (seconds, the daemon's last step time when raised).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

CODES = (
    "unknown_system",
    "not_guided",
    "vehicle_lost",
    "target_uncovered",
    "coverage_degraded",
    "step_incomplete",
    "step_late",
    "step_failed",
    "clock_unsynced",
    "feed_not_started",
)
ERROR_CODES = frozenset({"vehicle_lost", "target_uncovered", "step_failed"})
SEVERITIES = ("warning", "error")
UNKNOWN_QUIET_S = 10.0  # wall s without a frame before an unknown system is no longer a problem
CLEAR_AFTER_STEPS = 3  # good steps in a row that end step_incomplete / step_late
STEP_LATE_S = 0.5  # wall s from a step's last report to its setpoints leaving before it is late


@dataclass
class Problem:
    """One open problem (the feed contract's fields)."""

    code: str
    severity: str  # "warning" | "error"
    subject: str | None
    message: str
    since_s: float  # mission time when it started, s

    def as_dict(self) -> dict[str, Any]:
        return {
            "code": self.code,
            "severity": self.severity,
            "subject": self.subject,
            "message": self.message,
            "since_s": float(self.since_s),
        }


class Problems:
    """The open problems of one daemon (see the module docstring)."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.log = logger if logger is not None else log
        self._open: dict[tuple[str, str | None], Problem] = {}
        self.raised = 0  # problems opened so far
        self.cleared = 0  # problems closed so far
        self._streak: dict[str, int] = {}

    def raise_(
        self,
        code: str,
        subject: str | None,
        message: str,
        t_s: float,
        severity: str | None = None,
        **fields: Any,
    ) -> bool:
        """Open problem (code, subject) at mission time ``t_s``; True when it was not open.

        Logged once when it opens (warning; error for the codes of :data:`ERROR_CODES` or
        ``severity="error"``), with ``code``, ``subject``, ``t_s`` and ``fields`` as extras. An
        open problem only takes the new message.
        """
        sev = severity or ("error" if code in ERROR_CODES else "warning")
        if sev not in SEVERITIES:
            raise ValueError(f"severity must be one of {SEVERITIES}, got {sev!r}")
        key = (code, subject)
        p = self._open.get(key)
        if p is not None:
            p.message = message
            return False
        self._open[key] = Problem(code, sev, subject, message, float(t_s))
        self.raised += 1
        level = logging.ERROR if sev == "error" else logging.WARNING
        extra = {"code": code, "subject": subject, "t_s": float(t_s), **fields}
        self.log.log(level, "problem: %s", message, extra=extra)
        return True

    def clear(
        self, code: str, subject: str | None, t_s: float, why: str = "", **fields: Any
    ) -> bool:
        """Close problem (code, subject); True when it was open (then logged once at info)."""
        p = self._open.pop((code, subject), None)
        if p is None:
            return False
        self.cleared += 1
        extra = {"code": code, "subject": subject, "t_s": float(t_s), **fields}
        lasted = float(t_s) - p.since_s
        why_txt = f", {why}" if why else ""
        self.log.info("problem over after %.1f s%s: %s", lasted, why_txt, p.message, extra=extra)
        return True

    def set(self, code: str, subject: str | None, on: bool, message: str, t_s: float) -> bool:
        """:meth:`raise_` when ``on`` else :meth:`clear`; True when the state changed."""
        if on:
            return self.raise_(code, subject, message, t_s)
        return self.clear(code, subject, t_s)

    def sync(self, code: str, now_open: Mapping[str | None, str], t_s: float) -> None:
        """Make the open problems of ``code`` exactly ``now_open`` (subject -> message)."""
        for subject, message in now_open.items():
            self.raise_(code, subject, message, t_s)
        for c, subject in list(self._open):
            if c == code and subject not in now_open:
                self.clear(c, subject, t_s)

    def streak(
        self, code: str, bad: bool, message: str, t_s: float, clear_after: int = CLEAR_AFTER_STEPS
    ) -> None:
        """A per-step condition with hysteresis: opens at the first bad step, closes after
        ``clear_after`` good steps in a row (so a flapping condition is said once)."""
        if bad:
            self._streak[code] = 0
            self.raise_(code, None, message, t_s)
            return
        n = self._streak.get(code, 0) + 1
        self._streak[code] = n
        if n >= clear_after:
            self.clear(code, None, t_s)

    def is_open(self, code: str, subject: str | None = None) -> bool:
        return (code, subject) in self._open

    def subjects(self, code: str) -> list[str | None]:
        return [s for c, s in self._open if c == code]

    def active(self) -> list[dict[str, Any]]:
        """The open problems as the feed's dicts, errors first, then by start time."""
        ps = sorted(self._open.values(), key=lambda p: (p.severity != "error", p.since_s))
        return [p.as_dict() for p in ps]

    def clear_all(self, codes: Iterable[str], t_s: float, why: str = "") -> None:
        """Close every open problem of ``codes``."""
        wanted = set(codes)
        for c, subject in list(self._open):
            if c in wanted:
                self.clear(c, subject, t_s, why)

    def __len__(self) -> int:
        return len(self._open)


__all__ = [
    "CLEAR_AFTER_STEPS",
    "CODES",
    "ERROR_CODES",
    "Problem",
    "Problems",
    "STEP_LATE_S",
    "UNKNOWN_QUIET_S",
]
