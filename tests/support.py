"""Helpers shared by the tests: waiting on a condition with a deadline (never sleep, then
assert)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(cond: Callable[[], T], timeout_s: float, what: str = "", step_s: float = 0.02) -> T:
    """Poll ``cond`` until it returns something truthy and return that; past ``timeout_s`` wall
    seconds, fail the test saying what was awaited (and the last value seen)."""
    end = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what or cond!r}")
        time.sleep(step_s)
