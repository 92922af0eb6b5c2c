"""Callback groups that do not make rclpy's MultiThreadedExecutor spin.

The executor offers an entity again at once when its mutually exclusive group is busy, and keeps doing so
until the group is free: a second image while the first is handled, a timer due while its last tick
still runs, a request while the last one is served each make it spin at full speed on the GIL, starving
the work it waits for (measured: 4000-5000 executor passes per second in a locator fed 10 pairs a second).
So the nodes use reentrant groups and guard what must not run twice at once themselves.
"""

import threading
from collections.abc import Callable
from typing import Any


def skip_if_running(callback: Callable[..., Any]) -> Callable[..., Any]:
    """``callback`` for a timer in a reentrant group: a tick due while the last one still runs is skipped."""
    running = threading.Lock()

    def tick(*args: Any) -> Any:
        if not running.acquire(blocking=False):
            return None
        try:
            return callback(*args)
        finally:
            running.release()
    return tick
