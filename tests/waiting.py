"""Waiting for another process in tests: poll a condition until it holds.

No test decides on time: the deadline only turns a hang into a failure with a message, and is
generous (minutes) so that a loaded machine never trips it.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

#: The longest any condition is waited for (a hang guard, not a speed requirement).
HANG_GUARD_S = 240.0


def wait_until(condition: Callable[[], object], what: str, *, guard_s: float = HANG_GUARD_S,
               every_s: float = 0.05, give_up: Callable[[], bool] | None = None):
    """Return ``condition()``'s first true value; fail after ``guard_s`` seconds (a hang), or as
    soon as ``give_up()`` is true (e.g. the process waited on has ended)."""
    pause = threading.Event()
    end = time.monotonic() + guard_s
    while True:
        value = condition()
        if value:
            return value
        if give_up is not None and give_up():
            raise AssertionError(f"gave up waiting for {what}")
        if time.monotonic() > end:
            raise AssertionError(f"no {what} after {guard_s:.0f} s: hung?")
        pause.wait(every_s)
