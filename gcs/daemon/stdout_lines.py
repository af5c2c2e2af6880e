"""The daemon's machine-readable stdout lines, the one place they are written and parsed.

``standoff-gcs run`` prints, on stdout (human messages go to the log on stderr):

- ``listening HOST:PORT`` once, when a ``udpin:`` socket is bound (with port 0 the OS's choice);
- ``progress T K`` after each step's checkpoint (with ``--progress``): mission time T in seconds
  and the number K of steps flown, so a supervisor that reads it knows the step is kept.

The demo, the soak bench and the tests read these through :func:`parse_line`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Listening:
    host: str
    port: int


@dataclass(frozen=True)
class Progress:
    time_s: float  # mission time of the step, s
    steps: int  # steps flown so far


def listening_line(host: str, port: int) -> str:
    return f"listening {host}:{port}"


def progress_line(time_s: float, steps: int) -> str:
    return f"progress {time_s:.3f} {steps}"


def parse_line(line: str) -> Listening | Progress | None:
    """The protocol line in ``line`` (trailing newline allowed), or None for any other text."""
    parts = line.split()
    try:
        if len(parts) == 2 and parts[0] == "listening":
            host, _, port = parts[1].rpartition(":")
            return Listening(host, int(port)) if host else None
        if len(parts) == 3 and parts[0] == "progress":
            return Progress(float(parts[1]), int(parts[2]))
    except ValueError:
        return None
    return None
