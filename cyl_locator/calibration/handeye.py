"""Eye-in-hand calibration: solve AX = XB for tcp_T_camera with every OpenCV method, judge, refine.

Input per view: ``base_T_tcp`` (the robot's TCP pose, as RTDE reports it) and ``cam_T_target`` (the
board's pose in the camera optical frame). A good X makes the board's pose in the base frame,
``base_T_tcp @ X @ cam_T_target``, the same for every view: its spread (translation in mm, rotation in
degrees) is each method's consistency figure, and the best method is the most consistent one.
Metres and radians.
"""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from cyl_locator.robot.poses import angle_between, inverse, rotation_matrix, rotation_vector, transform

METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK, "horaud": cv2.CALIB_HAND_EYE_HORAUD,
           "andreff": cv2.CALIB_HAND_EYE_ANDREFF, "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
MM_PER_DEG = 10.0  # weighting of rotation against translation spread when ranking (0.1° ~ 1 mm)
MIN_VIEWS = 3
SAME_POSE = (5e-4, np.deg2rad(0.05))  # m, rad: two views this close in robot and board pose are one view


class HandEyeError(ValueError):
    """Input that cannot give a hand-eye calibration; the message says why."""


@dataclass
class Consistency:
    """The board's pose in base over the views: RMS and max deviation from their mean, per-view residuals."""

    translation_rms_mm: float
    translation_max_mm: float
    rotation_rms_deg: float
    rotation_max_deg: float
    per_view_mm: list[float]
    per_view_deg: list[float]
    base_T_target: np.ndarray

    @property
    def score(self) -> float:
        """Ranking figure (smaller is better)."""
        return self.translation_rms_mm + MM_PER_DEG * self.rotation_rms_deg


@dataclass
class HandEyeResult:
    """One method's tcp_T_camera and its consistency."""

    method: str
    tcp_T_camera: np.ndarray
    consistency: Consistency


def _mean_rotation(rotations: list[np.ndarray]) -> np.ndarray:
    u, _, vt = np.linalg.svd(sum(rotations))
    r = u @ vt
    return r if np.linalg.det(r) > 0 else u @ np.diag([1, 1, -1]) @ vt


def consistency(base_T_tcp: list[np.ndarray], cam_T_target: list[np.ndarray], tcp_T_camera: np.ndarray) -> Consistency:
    """How well one X maps every view's board to the same pose in base."""
    poses = [b @ tcp_T_camera @ c for b, c in zip(base_T_tcp, cam_T_target, strict=True)]
    mean = transform(_mean_rotation([p[:3, :3] for p in poses]), np.mean([p[:3, 3] for p in poses], axis=0))
    mm = [1000 * float(np.linalg.norm(p[:3, 3] - mean[:3, 3])) for p in poses]
    deg = [float(np.degrees(angle_between(p, mean))) for p in poses]
    return Consistency(float(np.sqrt(np.mean(np.square(mm)))), max(mm), float(np.sqrt(np.mean(np.square(deg)))),
                       max(deg), mm, deg, mean)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.linalg.norm(a[:3, 3] - b[:3, 3]) < SAME_POSE[0] and angle_between(a, b) < SAME_POSE[1])


def repeated_views(base_T_tcp: list[np.ndarray], cam_T_target: list[np.ndarray]) -> list[int]:
    """Views whose robot pose and board pose both repeat an earlier view's (within SAME_POSE)."""
    repeated = []
    for k in range(len(base_T_tcp)):
        if any(j not in repeated and _same(base_T_tcp[k], base_T_tcp[j]) and _same(cam_T_target[k], cam_T_target[j])
               for j in range(k)):
            repeated.append(k)
    return repeated


def check_views(base_T_tcp: list[np.ndarray], cam_T_target: list[np.ndarray]) -> None:
    """HandEyeError for too few different views, mismatched lists, or motions without enough rotation."""
    if len(base_T_tcp) != len(cam_T_target):
        raise HandEyeError(f"{len(base_T_tcp)} robot poses but {len(cam_T_target)} board poses")
    repeated = repeated_views(base_T_tcp, cam_T_target)
    if len(base_T_tcp) - len(repeated) < MIN_VIEWS:
        again = f" ({len(repeated)} repeat an earlier view's robot and board pose)" if repeated else ""
        raise HandEyeError(f"{len(base_T_tcp) - len(repeated)} different views{again}: a hand-eye calibration needs "
                           f"at least {MIN_VIEWS} (10+ advised)")
    axes = [rotation_vector((inverse(base_T_tcp[0]) @ b)[:3, :3]) for b in base_T_tcp[1:]]
    axes = [a / np.linalg.norm(a) for a in axes if np.linalg.norm(a) > np.deg2rad(2.0)]
    if len(axes) < 2 or np.linalg.matrix_rank(np.array(axes), tol=0.1) < 2:
        raise HandEyeError("the robot poses rotate about fewer than two distinct axes (by more than 2°): "
                           "tilt the tool about different axes between the views")


def solve(base_T_tcp: list[np.ndarray], cam_T_target: list[np.ndarray]) -> dict[str, HandEyeResult]:
    """tcp_T_camera by each OpenCV method, with its consistency."""
    check_views(base_T_tcp, cam_T_target)
    r_g = [b[:3, :3] for b in base_T_tcp]
    t_g = [b[:3, 3].reshape(3, 1) for b in base_T_tcp]
    r_t = [c[:3, :3] for c in cam_T_target]
    t_t = [c[:3, 3].reshape(3, 1) for c in cam_T_target]
    results = {}
    for name, flag in METHODS.items():
        try:
            r, t = cv2.calibrateHandEye(r_g, t_g, r_t, t_t, method=flag)
        except cv2.error:
            continue  # this method failed on these views (numerically degenerate); the others still count
        x = transform(r, t.ravel())
        if np.all(np.isfinite(x)):
            results[name] = HandEyeResult(name, x, consistency(base_T_tcp, cam_T_target, x))
    if not results:
        raise HandEyeError("no OpenCV method gave a finite solution (degenerate motions?)")
    return results


def best(results: dict[str, HandEyeResult]) -> HandEyeResult:
    """The most consistent method's result."""
    return min(results.values(), key=lambda r: r.consistency.score)


def refine(base_T_tcp: list[np.ndarray], cam_T_target: list[np.ndarray], start: HandEyeResult) -> HandEyeResult:
    """Least-squares refinement of X and the board's pose in base on the views' pose residuals.

    Residuals: board position (mm) and rotation (deg x MM_PER_DEG) of every view against one common pose.
    """
    def unpack(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return transform(rotation_matrix(v[:3]), v[3:6]), transform(rotation_matrix(v[6:9]), v[9:12])

    def residuals(v: np.ndarray) -> np.ndarray:
        x, target = unpack(v)
        out = []
        for b, c in zip(base_T_tcp, cam_T_target, strict=True):
            p = b @ x @ c
            out.extend(1000 * (p[:3, 3] - target[:3, 3]))
            out.extend(np.degrees(rotation_vector(target[:3, :3].T @ p[:3, :3])) * MM_PER_DEG)
        return np.array(out)

    x0, t0 = start.tcp_T_camera, start.consistency.base_T_target
    v0 = np.concatenate([rotation_vector(x0[:3, :3]), x0[:3, 3], rotation_vector(t0[:3, :3]), t0[:3, 3]])
    fit = least_squares(residuals, v0, loss="soft_l1", f_scale=1.0)
    x, _ = unpack(fit.x)
    return HandEyeResult(f"{start.method}+refined", x, consistency(base_T_tcp, cam_T_target, x))


def board_poses(corners: list[np.ndarray], object_points: list[np.ndarray], k: np.ndarray,
                d: np.ndarray) -> list[np.ndarray]:
    """cam_T_target of each view from its detected corners and their board points (PnP, camera intrinsics)."""
    poses = []
    for c, obj in zip(corners, object_points, strict=True):
        ok, r, t = cv2.solvePnP(obj, c.reshape(-1, 1, 2), k, d, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise HandEyeError("the board pose could not be computed from its corners")
        poses.append(transform(rotation_matrix(r.ravel()), t.ravel()))
    return poses


def refine_reprojection(base_T_tcp: list[np.ndarray], corners: list[np.ndarray], object_points: list[np.ndarray],
                        k: np.ndarray, d: np.ndarray, start: HandEyeResult) -> tuple[HandEyeResult, float]:
    """Refine X and the board's pose in base on the corners' reprojection error; (result, RMS px)."""
    def unpack(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return transform(rotation_matrix(v[:3]), v[3:6]), transform(rotation_matrix(v[6:9]), v[9:12])

    def residuals(v: np.ndarray) -> np.ndarray:
        x, target = unpack(v)
        out = []
        for b, c, obj in zip(base_T_tcp, corners, object_points, strict=True):
            cam_T_target = inverse(b @ x) @ target
            proj, _ = cv2.projectPoints(obj, rotation_vector(cam_T_target[:3, :3]), cam_T_target[:3, 3],
                                        k, d)
            out.append((proj.reshape(-1, 2) - c).ravel())
        return np.concatenate(out)

    x0, t0 = start.tcp_T_camera, start.consistency.base_T_target
    v0 = np.concatenate([rotation_vector(x0[:3, :3]), x0[:3, 3], rotation_vector(t0[:3, :3]), t0[:3, 3]])
    fit = least_squares(residuals, v0, loss="soft_l1", f_scale=1.0)
    x, _ = unpack(fit.x)
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    return HandEyeResult(f"{start.method}+reprojection", x,
                         consistency_of(base_T_tcp, corners, object_points, k, d, x)), rms


def consistency_of(base_T_tcp: list[np.ndarray], corners: list[np.ndarray], object_points: list[np.ndarray],
                   k: np.ndarray, d: np.ndarray, x: np.ndarray) -> Consistency:
    """Consistency of X with board poses measured from the corners."""
    return consistency(base_T_tcp, board_poses(corners, object_points, k, d), x)
