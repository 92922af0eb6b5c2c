"""Pairing left and right images by their capture stamps (no ROS import: stamps are integer nanoseconds).

Exact pairing (the default) needs identical stamps, as one capture's images carry; approximate pairing
accepts the nearest partner within a tolerance, as stereo_image_proc's ``approximate_sync`` does. Frames
that find no partner are dropped once newer frames make a partner impossible, or when the queue is full;
frames older than ``max_age_ns`` on arrival are stale. Every drop is counted by its reason.
"""

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

SIDES = ("left", "right")


@dataclass
class Frame:
    """One received image: capture stamp (ns), receive time (ns) and the payload (the message)."""

    stamp_ns: int
    received_ns: int
    data: Any


@dataclass
class StereoPairer:
    """Queues per side; ``add`` returns a completed pair (left, right) or None."""

    tolerance_ns: int = 0
    queue_size: int = 5
    max_age_ns: int | None = None
    dropped: Counter = field(default_factory=Counter)
    paired: int = 0
    last_mismatch_ns: int | None = None

    def __post_init__(self) -> None:
        self._queues: dict[str, list[Frame]] = {side: [] for side in SIDES}

    def add(self, side: str, frame: Frame) -> tuple[Frame, Frame] | None:
        """Offer a frame of ``side``; the oldest matching pair it completes is returned and removed."""
        if self.max_age_ns is not None and frame.received_ns - frame.stamp_ns > self.max_age_ns:
            self.dropped["stale"] += 1
            return None
        other_side = SIDES[1 - SIDES.index(side)]
        others = self._queues[other_side]
        best = min(others, key=lambda f: abs(f.stamp_ns - frame.stamp_ns), default=None)
        if best is not None and abs(best.stamp_ns - frame.stamp_ns) <= self.tolerance_ns:
            # older frames of the other side can no longer be paired
            for f in [f for f in others if f.stamp_ns < best.stamp_ns]:
                others.remove(f)
                self.dropped["unpaired"] += 1
            others.remove(best)
            own = self._queues[side]
            for f in [f for f in own if f.stamp_ns < frame.stamp_ns]:
                own.remove(f)
                self.dropped["unpaired"] += 1
            self.paired += 1
            return (frame, best) if side == "left" else (best, frame)
        if best is not None:
            self.last_mismatch_ns = abs(best.stamp_ns - frame.stamp_ns)
        queue = self._queues[side]
        queue.append(frame)
        queue.sort(key=lambda f: f.stamp_ns)
        while len(queue) > self.queue_size:
            queue.pop(0)
            self.dropped["unpaired"] += 1
        return None

    def nearest_waiting_mismatch_ns(self) -> int | None:
        """The smallest stamp difference between a waiting left and a waiting right frame (None: a side is empty)."""
        left, right = (self._queues[side] for side in SIDES)
        return min((abs(a.stamp_ns - b.stamp_ns) for a in left for b in right), default=None)

    def waiting(self) -> dict[str, int]:
        """Frames waiting for a partner, per side."""
        return {side: len(q) for side, q in self._queues.items()}

    def clear(self) -> None:
        """Forget the queued frames (counters are kept)."""
        for q in self._queues.values():
            q.clear()
