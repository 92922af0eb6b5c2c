"""Stereo calibration (Zhang's method through OpenCV) from board views of both cameras.

Corners are found with sub-pixel refinement; views without the board in both images (for a ChArUco
board: fewer than MIN_CORNERS corners seen by both) are skipped, views repeating an earlier one are left
out. View sets that cannot calibrate are refused with the reason: too few different views, left and
right the same images, the board seen too small, too little tilt for the focal length. Each camera's
intrinsics come first from all the corners it saw, then the extrinsics, with the intrinsics fixed, from
the corners both saw. Per-view RMS and the epipolar error of the corner pairs are the report's figures.
Metres; x_right = R x_left + T.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np

from cyl_locator.calibration.boards import MIN_CORNERS, Board, Corners
from cyl_locator.calibration.distortion import DISTORTION_SIZES
from cyl_locator.calibration.rig import CameraModel, StereoRig

MIN_VIEWS = 5
OUTLIER_FACTOR = 3.0  # a view whose RMS is over this times the median is an outlier
SAME_VIEW_PX = 0.5  # views whose common corners move less than this (RMS, left image) are one view
SAME_IMAGE_PX = 0.5  # left and right corners closer than this (RMS): the same image given twice
MIN_BOARD_AREA = 0.02  # the board covers at least this share of the image in its largest view
MIN_TILT_SPAN_DEG = 5.0  # the board's normals differ at least this much between two views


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
    used: list[int]  # pair indices in the solution
    skipped: list[int] = field(default_factory=list)  # the board not found in both images
    repeated: list[int] = field(default_factory=list)  # the board where an earlier view had it
    coverage: dict[int, dict] = field(default_factory=dict)  # per pair: board centre, area, tilt (left image)
    outliers: list[int] = field(default_factory=list)  # per-view RMS over OUTLIER_FACTOR x the median
    corners_left: list[np.ndarray] = field(default_factory=list)
    corners_right: list[np.ndarray] = field(default_factory=list)
    residuals_left: list[np.ndarray] = field(default_factory=list)
    residuals_right: list[np.ndarray] = field(default_factory=list)


def _camera(k: np.ndarray, d: np.ndarray, size: tuple[int, int], model: str) -> CameraModel:
    return CameraModel(k, d.ravel()[: DISTORTION_SIZES[model]], size[0], size[1], model)


def _residuals(objs: list[np.ndarray], left: list[np.ndarray], right: list[np.ndarray],
               rig: StereoRig) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Reprojection residuals (px) per view: the board pose from the left corners, seen by both cameras."""
    res_l, res_r = [], []
    kl, dl, kr, dr = rig.left.K, rig.left.dist, rig.right.K, rig.right.dist
    rr = cv2.Rodrigues(rig.R)[0]
    for obj, pl, pr in zip(objs, left, right, strict=True):
        _, rv, tv = cv2.solvePnP(obj, pl, kl, dl)
        res_l.append(cv2.projectPoints(obj, rv, tv, kl, dl)[0].reshape(-1, 2) - pl)
        rv_r, tv_r = cv2.composeRT(rv, tv, rr, rig.T.reshape(3, 1))[:2]
        res_r.append(cv2.projectPoints(obj, rv_r, tv_r, kr, dr)[0].reshape(-1, 2) - pr)
    return res_l, res_r


def calibrate(pairs: list[tuple[np.ndarray, np.ndarray]], board: Board, model: str = "plumb_bob",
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
    corners = {}
    for k, (left, right) in enumerate(pairs):
        a, b = board.detect(left), board.detect(right)
        if a is not None and b is not None and len(a.common(b)[0].ids) >= MIN_CORNERS:
            corners[k] = (a, b)
    repeated = _repeated_views(corners)
    used = [k for k in corners if k not in repeated]
    if len(used) < MIN_VIEWS <= len(corners):
        raise StereoCalibrationError(f"only {len(used)} different views: {len(repeated)} pairs show the board where "
                                     f"an earlier one did; move or tilt the board between views")
    for k in used:
        if _apart(*corners[k][0].common(corners[k][1])) < SAME_IMAGE_PX:
            raise StereoCalibrationError(f"pair {k}: the left and right images show the board at the same pixels; "
                                         "give each camera its own images")
    areas = {k: board_area(corners[k][0].points, size) for k in used}
    if used and max(areas.values()) < MIN_BOARD_AREA:
        raise StereoCalibrationError(f"the board is seen too small: at most {100 * max(areas.values()):.1f}% of the "
                                     f"image in any view ({100 * MIN_BOARD_AREA:.0f}% needed); bring it closer")
    result = _solve(board, model, fixed, size, used, corners)
    coverage = _coverage(board, corners, used, result.rig, size, areas)
    span = _tilt_span([coverage[k]["normal"] for k in used])
    if fixed is None and span < MIN_TILT_SPAN_DEG:
        raise StereoCalibrationError(f"too little tilt: the board's orientation varies by {span:.1f}° over the views "
                                     f"({MIN_TILT_SPAN_DEG:.0f}° needed for the focal length); tilt it between views")
    per_view = np.maximum(result.per_view_left, result.per_view_right)
    limit = max(OUTLIER_FACTOR * float(np.median(per_view)), 0.1)
    outliers = [k for k, e in zip(used, per_view, strict=True) if e > limit]
    keep = [k for k in used if k not in outliers]
    if drop_outliers and outliers and len(keep) >= MIN_VIEWS:
        result = _solve(board, model, fixed, size, keep, corners)
        used = keep
    result.outliers = outliers
    result.skipped = sorted(set(range(len(pairs))) - set(corners))
    result.repeated = repeated
    result.coverage = {k: {key: v for key, v in c.items() if key != "normal"} for k, c in coverage.items()}
    return result


def _repeated_views(corners: dict[int, tuple[Corners, Corners]]) -> list[int]:
    """Pairs whose left corners lie within SAME_VIEW_PX (RMS) of an earlier pair's: the same view again."""
    kept: list[Corners] = []
    repeated = []
    for k, (left, _) in corners.items():
        for other in kept:
            a, b = left.common(other)
            if len(a.ids) >= MIN_CORNERS and _apart(a, b) < SAME_VIEW_PX:
                repeated.append(k)
                break
        else:
            kept.append(left)
    return repeated


def _apart(a: Corners, b: Corners) -> float:
    """RMS distance (px) between the same corners in two detections."""
    return float(np.sqrt(np.mean(np.sum((a.points - b.points) ** 2, axis=1))))


def board_area(points: np.ndarray, size: tuple[int, int]) -> float:
    """Share of the image inside the convex hull of the board's detected corners."""
    return float(cv2.contourArea(cv2.convexHull(points.astype(np.float32)))) / (size[0] * size[1])


def _coverage(board: Board, corners: dict[int, tuple[Corners, Corners]], used: list[int], rig: StereoRig,
              size: tuple[int, int], areas: dict[int, float]) -> dict[int, dict]:
    """Per used pair (left image): the board's centre (image fractions), area share, tilt and normal."""
    out = {}
    corners3d = board.corners().astype(np.float32)
    for k in used:
        left = corners[k][0]
        _, rvec, _ = cv2.solvePnP(corners3d[left.ids], left.points.astype(np.float32), rig.left.K, rig.left.dist)
        normal = cv2.Rodrigues(rvec)[0][:, 2]
        centre = left.points.mean(axis=0) / np.array(size, float)
        out[k] = {"centre": [float(centre[0]), float(centre[1])], "area": areas[k],
                  "tilt_deg": float(np.degrees(np.arccos(min(abs(normal[2]), 1.0)))), "normal": normal}
    return out


def _tilt_span(normals: list[np.ndarray]) -> float:
    """Largest angle (degrees) between two of the board's normals (sign-free)."""
    n = np.array(normals)
    cosines = np.clip(np.abs(n @ n.T), 0.0, 1.0)
    return float(np.degrees(np.arccos(cosines.min()))) if len(n) > 1 else 0.0


def _solve(board: Board, model: str, fixed: tuple[CameraModel, CameraModel] | None, size: tuple[int, int],
           used: list[int], corners: dict[int, tuple[Corners, Corners]]) -> StereoCalibration:
    if len(used) < MIN_VIEWS:
        raise StereoCalibrationError(f"the board was found in both images of {len(used)} pairs; at least "
                                     f"{MIN_VIEWS} are needed (15-25 advised)")
    corners3d = board.corners().astype(np.float32)
    flags = cv2.CALIB_RATIONAL_MODEL if model == "rational_polynomial" else 0
    intrinsics = []
    for side in (0, 1):
        if fixed is not None:
            d = np.zeros(8 if model == "rational_polynomial" else 5)
            d[: len(fixed[side].dist)] = fixed[side].dist
            intrinsics.append((fixed[side].K.copy(), d))
            continue
        views = [corners[k][side] for k in used]  # every corner this camera saw
        _, k, d, _, _ = cv2.calibrateCamera([corners3d[c.ids] for c in views],
                                            [c.points.astype(np.float32) for c in views], size, None, None,
                                            flags=flags)
        intrinsics.append((k, d.ravel()))
    (kl, dl), (kr, dr) = intrinsics
    both = [corners[k][0].common(corners[k][1]) for k in used]
    objs = [corners3d[a.ids] for a, _ in both]
    left = [a.points.astype(np.float32) for a, _ in both]
    right = [b.points.astype(np.float32) for _, b in both]
    solved = cv2.stereoCalibrateExtended(
        objs, left, right, kl, dl, kr, dr, size, None, None, flags=cv2.CALIB_FIX_INTRINSIC | flags,
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12))
    rms, r, t, per_view = solved[0], solved[5], solved[6], solved[-1]  # OpenCV >= 4.8 adds rvecs, tvecs
    rig = StereoRig(_camera(kl, dl, size, model), _camera(kr, dr, size, model), r, t.ravel(),
                    source="cyl-calibrate stereo")
    res_l, res_r = _residuals(objs, left, right, rig)
    # epipolar error: distance (px) of each right corner from the epipolar line of its left partner
    f = rig.fundamental_matrix()
    pl_u = cv2.undistortPoints(np.concatenate(left).reshape(-1, 1, 2), kl, dl, P=kl).reshape(-1, 2)
    pr_u = cv2.undistortPoints(np.concatenate(right).reshape(-1, 1, 2), kr, dr, P=kr).reshape(-1, 2)
    lines = (f @ np.column_stack([pl_u, np.ones(len(pl_u))]).T).T
    epi = np.abs(np.sum(lines[:, :2] * pr_u, axis=1) + lines[:, 2]) / np.linalg.norm(lines[:, :2], axis=1)
    per_l, per_r = per_view[:, 0].tolist(), per_view[:, 1].tolist()
    return StereoCalibration(rig=rig, rms=float(rms), rms_left=float(np.sqrt(np.mean(np.square(per_l)))),
                             rms_right=float(np.sqrt(np.mean(np.square(per_r)))), per_view_left=per_l,
                             per_view_right=per_r, epipolar_errors=epi, used=list(used), corners_left=left,
                             corners_right=right, residuals_left=res_l, residuals_right=res_r)
