"""The emulator's real clocks: each vehicle's own boot clock and a link with latency.

An emulated vehicle i boots ``boot_offsets_s[i]`` seconds before simulated time 0 and its
oscillator runs ``clock_drift_ppm[i]`` ppm fast, so its boot clock reads
``tau_i(t) = boot_offsets_s[i] + t (1 + drift_i 1e-6)`` at simulated time t; every message it
sends (telemetry ``time_boot_ms``, BEARING_REPORT ``time_usec``, HOME_POSITION, SYSTEM_TIME, its
TIMESYNC answers) is stamped with that clock, as a real autopilot and its on-board payload do.
``latency_ms = (lo, hi)`` delays every frame, each way, by a uniform draw in [lo, hi] ms of
simulated time (wall time divided by the speedup when paced), drawn from its own random stream
so the sensor noise stays that of the same seed without latency.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def parse_list(text: str | None, n: int, what: str) -> tuple[float, ...]:
    """``A,B,C`` (one per vehicle; a single value for all; empty: zeros). ValueError if bad."""
    if text is None or text.strip() == "":
        return (0.0,) * n
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected comma-separated numbers") from None
    if len(vals) == 1:
        vals = vals * n
    if len(vals) != n:
        raise ValueError(f"{what} {text!r}: {len(vals)} values for {n} vehicles")
    if not all(np.isfinite(vals)):
        raise ValueError(f"{what} {text!r}: values must be finite")
    return tuple(vals)


def parse_latency(text: str | None) -> tuple[float, float]:
    """``MIN-MAX`` (ms) or ``X`` -> (min, max). ValueError if bad."""
    if text is None or text.strip() == "":
        return (0.0, 0.0)
    lo_t, dash, hi_t = text.partition("-")
    try:
        lo = float(lo_t)
        hi = float(hi_t) if dash else lo
    except ValueError:
        raise ValueError(f"--latency-ms {text!r}: expected MIN-MAX in ms") from None
    if not (0.0 <= lo <= hi <= 60_000.0):
        raise ValueError(f"--latency-ms {text!r}: expected 0 <= MIN <= MAX <= 60000")
    return (lo, hi)


def add_clock_arguments(p: Any) -> None:
    """``--boot-offsets-s``, ``--clock-drift-ppm`` and ``--latency-ms`` of ``standoff-sim``."""
    p.add_argument(
        "--boot-offsets-s",
        default=None,
        metavar="LIST",
        help="each vehicle's boot clock at mission time 0 (s, comma-separated; one for all)",
    )
    p.add_argument(
        "--clock-drift-ppm",
        default=None,
        metavar="LIST",
        help="each vehicle's clock drift (ppm, comma-separated; one for all)",
    )
    p.add_argument(
        "--latency-ms",
        default=None,
        metavar="MIN-MAX",
        help="one-way link latency per frame, both ways, uniform in [MIN, MAX] ms",
    )


def clock_options(args: Any, n: int) -> dict[str, Any]:
    """FleetConfig keywords of :func:`add_clock_arguments`' options (ValueError if bad)."""
    drift = parse_list(args.clock_drift_ppm, n, "--clock-drift-ppm")
    if any(abs(d) > 1e4 for d in drift):
        raise ValueError("--clock-drift-ppm: at most 10000 ppm")
    offs = parse_list(args.boot_offsets_s, n, "--boot-offsets-s")
    if any(o < 0 or o > 4.0e6 for o in offs):
        raise ValueError("--boot-offsets-s: each in [0, 4e6] s (a boot clock is never negative)")
    return {
        "boot_offsets_s": offs,
        "clock_drift_ppm": drift,
        "latency_ms": parse_latency(args.latency_ms),
    }


@dataclass
class DelayLine:
    """Frames held until their release time (wall s); ``deliver`` is called when due."""

    deliver: Callable[..., Any]
    heap: list[tuple[float, int, tuple[Any, ...]]] = field(default_factory=list)
    _n: itertools.count = field(default_factory=itertools.count)

    def push(self, due: float, *item: Any) -> None:
        heapq.heappush(self.heap, (due, next(self._n), item))

    def next_due(self) -> float | None:
        return self.heap[0][0] if self.heap else None

    def flush(self, now: float) -> int:
        n = 0
        while self.heap and self.heap[0][0] <= now:
            _, _, item = heapq.heappop(self.heap)
            self.deliver(*item)
            n += 1
        return n


def vehicle_clock_s(boot_offset_s: float, drift_ppm: float, sim_t_s: float) -> float:
    """The vehicle's boot clock (s) at simulated time ``sim_t_s``."""
    return float(boot_offset_s + sim_t_s * (1.0 + drift_ppm * 1e-6))


__all__: Sequence[str] = [
    "DelayLine",
    "add_clock_arguments",
    "clock_options",
    "parse_latency",
    "parse_list",
    "vehicle_clock_s",
]
