"""Calibration targets: geometry of the chessboard (inner corners in the board frame, metres).

The board frame has its origin at the outer corner of the first square, x along the columns, y along the
rows, z into the board. OpenCV orders the detected inner corners row by row, as ``corners`` does.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Chessboard:
    """``cols`` x ``rows`` inner corners, ``square`` metres, and a white border of ``border`` squares."""

    cols: int = 9
    rows: int = 6
    square: float = 0.030
    border: float = 0.7

    def corners(self) -> np.ndarray:
        """Inner corners (cols * rows, 3) in the board frame, row by row (OpenCV's order)."""
        i, j = np.meshgrid(np.arange(1, self.cols + 1), np.arange(1, self.rows + 1))
        return np.stack([i.ravel() * self.square, j.ravel() * self.square, np.zeros(i.size)], axis=1)
