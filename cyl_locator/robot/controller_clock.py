"""The robot controller's timestamps on the ROS clock.

RTDE stamps every state with the controller's own time (s since it started). A state read at ROS time
``arrived`` was sampled at most the link's latency before; the least ``arrived - controller time`` over the
reads of the last ``window_s`` is the clocks' offset plus the least latency, so stamps keep the
controller's spacing and follow a clock that drifts or, as a simulator's under load, falls behind (the
window is short for that: a stamp lags by at most what the controller's clock lost within it).
The window holds at least the last ``min_reads`` reads: a reader starved for longer than the window reads
old states when it resumes (those queued meanwhile), and they are stamped by the offset of the reads
before it stalled, not as if they had just been sampled. A controller time that goes back (a restart)
starts afresh. The last state read again (the same controller time) gets no stamp: a link that has died keeps
giving its last state, which must not be stamped anew.
"""

from collections import deque


class ControllerClock:
    """Maps controller times (s) to ROS times (integer ns) by the least offset of the reads of the last ``window_s``."""

    def __init__(self, window_s: float = 0.2, min_reads: int = 10) -> None:
        self.window_ns = round(window_s * 1e9)
        self.min_reads = min_reads
        self._reads: deque[tuple[int, int]] = deque()  # (arrived ns, offset ns)
        self._last_s: float | None = None

    def stamp_ns(self, controller_s: float, arrived_ns: int) -> int | None:
        """The ROS time (ns) of a state the controller stamped ``controller_s``, read at ``arrived_ns``.

        None when it is the last state read again.
        """
        if controller_s == self._last_s:
            return None
        if self._last_s is not None and controller_s < self._last_s:
            self._reads.clear()
        self._last_s = controller_s
        sampled_ns = round(controller_s * 1e9)
        self._reads.append((arrived_ns, arrived_ns - sampled_ns))
        while len(self._reads) > self.min_reads and self._reads[0][0] < arrived_ns - self.window_ns:
            self._reads.popleft()
        return sampled_ns + min(offset for _, offset in self._reads)

    def silent_ns(self, now_ns: int) -> int:
        """How long (ns) before ``now_ns`` the last new state was read (0 before the first)."""
        return now_ns - self._reads[-1][0] if self._reads else 0
