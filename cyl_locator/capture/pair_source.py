"""What the camera driver needs of a source of stereo pairs, and what a capture gives.

A source captures one pair at a time and takes the stamp from the driver's clock at its exposure instant
(right after a file was read or a frame grabbed; a simulator renders first).
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass
class Shot:
    """One captured pair, its stamp and, from a simulator, the true face (centre, normal; left optical frame, m).

    A replayed recording may carry the stamp it was recorded with (``recorded_ns``, used instead of
    ``stamp``) and its recorded camera infos (camera_info documents, published instead of the driver's).
    """

    left: np.ndarray
    right: np.ndarray
    stamp: Any
    truth: tuple[np.ndarray, np.ndarray] | None = None
    recorded_ns: int | None = None
    infos: tuple[dict, dict] | None = None
    skew_s: float = 0.0  # between the two images' exposures, where the source measures it (s)


class PairSource(Protocol):
    """What the camera driver needs of a source."""

    has_ground_truth: bool  # the driver then publishes ~/ground_truth
    paced: bool  # capture() waits for each pair's time itself: free run then captures back to back

    def capture(self, now: Callable[[], Any]) -> Shot | None:
        """One pair stamped ``now()`` at its exposure; None when there are no more; OSError when it failed."""

    def configure(self, values: dict[str, Any], changed: set[str]) -> str | None:
        """Apply changed parameters (``values`` holds all of them, new ones included); the reason if refused."""

    def close(self) -> None:
        """Release devices and links."""
