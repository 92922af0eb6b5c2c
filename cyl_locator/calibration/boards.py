"""Calibration targets: chessboards and ChArUco boards, their corners (board frame, metres) and detection.

The board frame has its origin at the outer corner of the first (top-left) square, x along the columns,
y along the rows, z into the board — OpenCV's ChArUco frame, and the chessboard uses the same. A detection
is a set of corner ids with image points (pixels); a chessboard is found whole or not at all (ids 0..N-1,
row by row, OpenCV's order), a ChArUco board also in part (ids as OpenCV numbers the inner corners, row
by row), which is what lets views near the image border count.
"""

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

MIN_CORNERS = 8  # fewer corners per view do not constrain a camera (and may be collinear)
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)


class BoardError(ValueError):
    """A board description that cannot be used; the message says which value and why."""


@dataclass(frozen=True)
class Corners:
    """Detected corners: ids (N,) into the board's corner list and image points (N, 2) in pixels."""

    ids: np.ndarray
    points: np.ndarray

    def common(self, other: "Corners") -> tuple["Corners", "Corners"]:
        """The corners both detections have, in the same order."""
        ids, a, b = np.intersect1d(self.ids, other.ids, assume_unique=True, return_indices=True)
        return Corners(ids, self.points[a]), Corners(ids, other.points[b])


def _inner_corners(cols: int, rows: int, square: float) -> np.ndarray:
    i, j = np.meshgrid(np.arange(1, cols + 1), np.arange(1, rows + 1))
    return np.stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)], axis=1)


def _gray8(image: np.ndarray) -> np.ndarray:
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    return (gray >> 8).astype(np.uint8) if gray.dtype != np.uint8 else gray


@dataclass(frozen=True)
class Chessboard:
    """``cols`` x ``rows`` inner corners, ``square`` metres, and a white border of ``border`` squares."""

    cols: int = 9
    rows: int = 6
    square: float = 0.030
    border: float = 0.7

    @property
    def squares(self) -> tuple[int, int]:
        """Squares along x and y."""
        return self.cols + 1, self.rows + 1

    def corners(self) -> np.ndarray:
        """Inner corners (cols * rows, 3) in the board frame, row by row (OpenCV's order)."""
        return _inner_corners(self.cols, self.rows, self.square)

    def detect(self, image: np.ndarray) -> Corners | None:
        """All inner corners with sub-pixel refinement, or None when the board is not found whole."""
        gray = _gray8(image)
        found, pts = cv2.findChessboardCorners(gray, (self.cols, self.rows),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            return None
        pts = cv2.cornerSubPix(gray, pts, (5, 5), (-1, -1), _SUBPIX).reshape(-1, 2).astype(float)
        return Corners(np.arange(len(pts)), pts)

    def describe(self) -> str:
        """One line for calibration files."""
        return f"{self.cols}x{self.rows} chessboard {self.square} m"


@dataclass(frozen=True)
class Charuco:
    """ChArUco board of ``cols`` x ``rows`` squares (the top-left one black), ``square`` and ``marker`` metres.

    Markers of the OpenCV predefined ``dictionary`` sit in the white squares, ids from 0 row by row; the
    layout is OpenCV's since 4.6 (boards with an even number of rows differ from older generators).
    """

    cols: int = 11
    rows: int = 8
    square: float = 0.030
    marker: float = 0.022
    dictionary: str = "DICT_5X5_100"
    border: float = 0.5

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise BoardError(f"a ChArUco board needs at least 3x3 squares, got {self.cols}x{self.rows}")
        if not 0 < self.marker < self.square:
            raise BoardError(f"marker size {self.marker} m must be positive and smaller than the square "
                             f"({self.square} m)")
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise BoardError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_5X5_100, DICT_4X4_50)")
        markers = (self.cols * self.rows) // 2
        size = len(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList)
        if markers > size:
            raise BoardError(f"{self.cols}x{self.rows} squares need {markers} markers; {self.dictionary} has {size}")

    @property
    def squares(self) -> tuple[int, int]:
        """Squares along x and y."""
        return self.cols, self.rows

    def corners(self) -> np.ndarray:
        """Inner corners ((cols - 1) * (rows - 1), 3) in the board frame, row by row (OpenCV's ids)."""
        return _inner_corners(self.cols - 1, self.rows - 1, self.square)

    def opencv(self) -> "cv2.aruco.CharucoBoard":
        """The OpenCV board object (built once per description)."""
        return _opencv_board(self.cols, self.rows, self.square, self.marker, self.dictionary)

    def detect(self, image: np.ndarray) -> Corners | None:
        """The inner corners seen (sub-pixel), or None when fewer than MIN_CORNERS are found."""
        gray = _gray8(image)
        board = self.opencv()
        if hasattr(cv2.aruco, "CharucoDetector"):  # OpenCV >= 4.7
            pts, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
        else:  # OpenCV 4.6 (Ubuntu 24.04)
            marks, mark_ids, _ = cv2.aruco.detectMarkers(gray, board.dictionary)
            if mark_ids is None:
                return None
            _, pts, ids = cv2.aruco.interpolateCornersCharuco(marks, mark_ids, gray, board)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        ids, pts = ids.ravel().astype(int), pts.reshape(-1, 2).astype(np.float32)
        order = np.argsort(ids)
        return Corners(ids[order], self._refine(gray, pts)[order])

    def _refine(self, gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Sub-pixel corners (OpenCV's ChArUco corners are only marker-homography estimates, biased ~0.5 px).

        The window stays inside the white margin around the markers: its half-width is 0.6 x that margin,
        scaled by the corner spacing seen in the image.
        """
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        np.fill_diagonal(dist, np.inf)
        margin_px = float(np.median(dist.min(axis=1))) * (self.square - self.marker) / (2 * self.square)
        half = int(np.clip(0.6 * margin_px, 2, 12))
        refined = cv2.cornerSubPix(gray, pts.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), _SUBPIX)
        return refined.reshape(-1, 2).astype(float)

    def describe(self) -> str:
        """One line for calibration files."""
        return f"{self.cols}x{self.rows} ChArUco {self.square}/{self.marker} m {self.dictionary}"


@cache
def _opencv_board(cols: int, rows: int, square: float, marker: float, dictionary: str) -> "cv2.aruco.CharucoBoard":
    words = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    if hasattr(cv2.aruco, "CharucoDetector"):
        return cv2.aruco.CharucoBoard((cols, rows), square, marker, words)
    return cv2.aruco.CharucoBoard_create(cols, rows, square, marker, words)


Board = Chessboard | Charuco


def board_image(board: Board, px_per_m: float) -> np.ndarray:
    """The board drawn at ``px_per_m`` (8-bit, white border included); squares are whole pixels wide."""
    pps = round(board.square * px_per_m)
    nx, ny = board.squares
    if isinstance(board, Charuco):
        cv_board = board.opencv()
        draw = getattr(cv_board, "generateImage", None) or cv_board.draw  # draw: OpenCV 4.6
        image = draw((nx * pps, ny * pps), marginSize=0, borderBits=1)
    else:
        i, j = np.meshgrid(np.arange(nx * pps) // pps, np.arange(ny * pps) // pps)
        image = np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)
    m = round(board.border * pps)
    return cv2.copyMakeBorder(image, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


MAX_PATTERN = 100  # columns or rows of a board (a printed 9x6 has 54 corners; 100x100 is 10 000)


def make_board(kind: str, pattern: str, square: float, marker: float | None = None,
               dictionary: str = "DICT_5X5_100") -> Board:
    """A board from the CLI's words: ``pattern`` is COLSxROWS inner corners (chessboard) or squares (charuco)."""
    try:
        cols, rows = (int(v) for v in pattern.lower().split("x"))
    except ValueError:
        raise BoardError(f"--pattern must be COLSxROWS, got {pattern!r}") from None
    if not square > 0:
        raise BoardError(f"square size must be positive (metres), got {square}")
    if cols > MAX_PATTERN or rows > MAX_PATTERN:
        raise BoardError(f"--pattern may have at most {MAX_PATTERN} columns and rows, got {pattern}")
    if kind == "chessboard":
        if cols < 2 or rows < 2:
            raise BoardError(f"a chessboard needs at least 2x2 inner corners, got {pattern}")
        return Chessboard(cols=cols, rows=rows, square=square)
    if kind == "charuco":
        return Charuco(cols=cols, rows=rows, square=square, marker=marker if marker is not None else 0.75 * square,
                       dictionary=dictionary)
    raise BoardError(f"board must be chessboard or charuco, got {kind!r}")


def board_from_spec(spec: dict) -> Board:
    """A board from a world file entry: {"type": "chessboard"|"charuco", "cols", "rows", "square", ...}."""
    kind = spec.get("type", "chessboard")
    return make_board(kind, f"{spec['cols']}x{spec['rows']}", float(spec["square"]), spec.get("marker"),
                      spec.get("dictionary", "DICT_5X5_100"))
