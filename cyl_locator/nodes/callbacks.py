"""Callback groups that do not make rclpy's MultiThreadedExecutor spin.

The executor offers an entity again at once when its mutually exclusive group is busy, and keeps doing so
until the group is free: a second image while the first is handled, a timer due while its last tick
still runs, a request while the last one is served each make its spin loop run at full speed on the GIL,
starving the work it waits for. So the nodes use reentrant groups and guard what must not run twice at
once themselves. (The other busy loop, rclpy re-submitting a queued callback on every pass, is
:class:`~cyl_locator.nodes.runner.PoolExecutor`'s.)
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
