"""Stereo calibration (Zhang's method through OpenCV) from chessboard views of both cameras.

Corners are found with sub-pixel refinement; views without the board in both images are skipped; each
camera's intrinsics come first, then the extrinsics with the intrinsics fixed. Per-view RMS and the
epipolar error of the corner pairs are the report's figures. Metres; x_right = R x_left + T.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np

from cyl_locator.calibration.boards import Chessboard
from cyl_locator.calibration.distortion import DISTORTION_SIZES
from cyl_locator.calibration.rig import CameraModel, StereoRig

MIN_VIEWS = 5
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)


class StereoCalibrationError(ValueError):
    """Views that cannot give a calibration; the message says why."""


@dataclass
class StereoCalibration:
    """The rig and the figures of the report (pixels unless named)."""

    rig: StereoRig
    rms: float
    rms_left: float
    rms_right: float
    per_view_left: list[float]
    per_view_right: list[float]
    epipolar_errors: np.ndarray
    used: list[int]
    skipped: list[int] = field(default_factory=list)
    corners_left: list[np.ndarray] = field(default_factory=list)
    corners_right: list[np.ndarray] = field(default_factory=list)
    residuals_left: list[np.ndarray] = field(default_factory=list)
    residuals_right: list[np.ndarray] = field(default_factory=list)


def find_corners(image: np.ndarray, board: Chessboard) -> np.ndarray | None:
    """Inner corners (N, 2) in OpenCV's order with sub-pixel refinement, or None when the board is not found."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if gray.dtype != np.uint8:
        gray = (gray >> 8).astype(np.uint8)
    found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), _SUBPIX).reshape(-1, 2)


def _camera(k: np.ndarray, d: np.ndarray, size: tuple[int, int], model: str) -> CameraModel:
    return CameraModel(k, d.ravel()[: DISTORTION_SIZES[model]], size[0], size[1], model)


def _per_view(obj: np.ndarray, corners: list[np.ndarray], k: np.ndarray, d: np.ndarray, rvecs: tuple,
              tvecs: tuple) -> tuple[list[float], list[np.ndarray]]:
    rms, residuals = [], []
    for c, r, t in zip(corners, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(obj, r, t, k, d)
        res = proj.reshape(-1, 2) - c
        residuals.append(res)
        rms.append(float(np.sqrt(np.mean(np.sum(res**2, axis=1)))))
    return rms, residuals


def calibrate(pairs: list[tuple[np.ndarray, np.ndarray]], board: Chessboard, model: str = "plumb_bob",
              fixed: tuple[CameraModel, CameraModel] | None = None, drop_outliers: bool = False) -> StereoCalibration:
    """Calibrate from (left, right) image pairs; ``fixed`` keeps given intrinsics."""
    if model not in DISTORTION_SIZES:
        raise StereoCalibrationError(f"model must be one of {', '.join(DISTORTION_SIZES)}, got {model!r}")
    if not pairs:
        raise StereoCalibrationError("no image pairs")
    size = (pairs[0][0].shape[1], pairs[0][0].shape[0])
    for k, (left, right) in enumerate(pairs):
        if (left.shape[1], left.shape[0]) != size or (right.shape[1], right.shape[0]) != size:
            raise StereoCalibrationError(f"pair {k}: image size {left.shape[1]}x{left.shape[0]} / "
                                         f"{right.shape[1]}x{right.shape[0]} differs from {size[0]}x{size[1]}")
    found = [(k, find_corners(left, board), find_corners(right, board)) for k, (left, right) in enumerate(pairs)]
    used = [k for k, a, b in found if a is not None and b is not None]
    corners = {k: (a, b) for k, a, b in found if a is not None and b is not None}
    result = _solve(board, model, fixed, size, used, corners)
    if drop_outliers and len(used) > MIN_VIEWS:
        per_view = np.maximum(result.per_view_left, result.per_view_right)
        limit = max(3 * float(np.median(per_view)), 0.1)
        keep = [k for k, e in zip(used, per_view, strict=True) if e <= limit]
        if len(keep) < len(used) and len(keep) >= MIN_VIEWS:
            result = _solve(board, model, fixed, size, keep, corners)
            used = keep
    result.skipped = sorted(set(range(len(pairs))) - set(used))
    return result


def _solve(board: Chessboard, model: str, fixed: tuple[CameraModel, CameraModel] | None, size: tuple[int, int],
           used: list[int], corners: dict) -> StereoCalibration:
    if len(used) < MIN_VIEWS:
        raise StereoCalibrationError(f"the board was found in both images of {len(used)} pairs; at least "
                                     f"{MIN_VIEWS} are needed (15-25 advised)")
    obj = board.corners().astype(np.float32)
    objs = [obj] * len(used)
    left = [corners[k][0].astype(np.float32) for k in used]
    right = [corners[k][1].astype(np.float32) for k in used]
    flags = cv2.CALIB_RATIONAL_MODEL if model == "rational_polynomial" else 0
    intr = []
    for side, pts in enumerate((left, right)):
        if fixed is not None:
            cam = fixed[side]
            d = np.zeros(8 if model == "rational_polynomial" else 5)
            d[: len(cam.dist)] = cam.dist
            rvecs, tvecs = [], []
            for p in pts:
                _, r, t = cv2.solvePnP(obj, p, cam.K, d)
                rvecs.append(r)
                tvecs.append(t)
            intr.append((cam.K.copy(), d, tuple(rvecs), tuple(tvecs)))
        else:
            _, k, d, rvecs, tvecs = cv2.calibrateCamera(objs, pts, size, None, None, flags=flags)
            intr.append((k, d.ravel(), rvecs, tvecs))
    (kl, dl, rl, tl), (kr, dr, rr, tr) = intr
    rms, kl, dl, kr, dr, r, t, _, _ = cv2.stereoCalibrate(
        objs, left, right, kl, dl, kr, dr, size, flags=cv2.CALIB_FIX_INTRINSIC | flags,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12))
    rig = StereoRig(_camera(kl, dl, size, model), _camera(kr, dr, size, model), r, t.ravel(),
                    source="cyl-calibrate stereo")
    per_l, res_l = _per_view(obj, left, kl, dl, rl, tl)
    per_r, res_r = _per_view(obj, right, kr, dr, rr, tr)
    # epipolar error: distance (px) of each right corner from the epipolar line of its left partner
    f = rig.fundamental_matrix()
    pl_u = cv2.undistortPoints(np.concatenate(left).reshape(-1, 1, 2), kl, dl, P=kl).reshape(-1, 2)
    pr_u = cv2.undistortPoints(np.concatenate(right).reshape(-1, 1, 2), kr, dr, P=kr).reshape(-1, 2)
    lines = (f @ np.column_stack([pl_u, np.ones(len(pl_u))]).T).T
    epi = np.abs(np.sum(lines[:, :2] * pr_u, axis=1) + lines[:, 2]) / np.linalg.norm(lines[:, :2], axis=1)
    return StereoCalibration(rig=rig, rms=float(rms), rms_left=float(np.sqrt(np.mean(np.square(per_l)))),
                             rms_right=float(np.sqrt(np.mean(np.square(per_r)))), per_view_left=per_l,
                             per_view_right=per_r, epipolar_errors=epi, used=list(used), corners_left=left,
                             corners_right=right, residuals_left=res_l, residuals_right=res_r)
