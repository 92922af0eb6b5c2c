"""Pick planning without ROS: the measured face into the base frame, validation, and the waypoints.

Frames (eye-in-hand): ``base`` (UR controller base), ``tcp`` (the gripper's tool centre point), the left
camera optical frame ``camera``, and ``face`` (origin at the end-face centre, z = outward normal).
``base_T_face = base_T_tcp(at the capture) @ tcp_T_camera @ camera_T_face``. The gripper takes the part
along its axis: the TCP z axis points into the face (-normal).
"""

from dataclasses import dataclass

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.robot.poses import angle_between, face_transform, inverse, transform
from cyl_locator.robot.ur_kinematics import Arm, UnreachableError


class PickRefused(ValueError):  # noqa: N818 (a refusal is an outcome, not a bug)
    """A measured part or planned motion that must not be executed; the message says why."""


@dataclass(frozen=True)
class PickSettings:
    """Where the part is expected, how far it may be off, and how to approach, grasp, lift and place."""

    expected_position: np.ndarray          # face centre in base (m)
    expected_normal: np.ndarray            # outward face normal in base
    max_offset: float = 0.05               # detection range: face centre from the expected one (m)
    max_tilt_deg: float = 15.0             # detection range: normal from the expected one
    approach: float = 0.08                 # pre-grasp distance above the face along the normal (m)
    grasp_depth: float = 0.01              # TCP this far below the face along the axis at the grasp (m)
    lift: float = 0.10                     # lift straight up along the normal after closing (m)
    workspace_min: tuple[float, float, float] = (-0.8, -0.8, -0.05)  # box the TCP never leaves (base, m)
    workspace_max: tuple[float, float, float] = (0.8, 0.8, 0.9)


def face_in_base(base_T_tcp: np.ndarray, tcp_T_camera: np.ndarray, camera_T_face: np.ndarray) -> np.ndarray:
    """base_T_face from the TCP pose at the capture, the hand-eye and the measured face."""
    return base_T_tcp @ tcp_T_camera @ camera_T_face


def check_range(base_T_face: np.ndarray, position: np.ndarray, normal: np.ndarray, max_offset: float,
                max_tilt_deg: float, what: str) -> None:
    """PickRefused when the face is out of a range around (``position``, ``normal``).

    Out means the centre farther than ``max_offset`` (m) or the normal tilted more than ``max_tilt_deg``;
    ``what`` names the range in the message.
    """
    offset = float(np.linalg.norm(base_T_face[:3, 3] - position))
    if not np.isfinite(offset) or offset > max_offset:
        raise PickRefused(f"part outside the {what}: {1000 * offset:.1f} mm from the expected position "
                          f"(limit {1000 * max_offset:.0f} mm)")
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    tilt = float(np.degrees(np.arccos(np.clip(base_T_face[:3, 2] @ n, -1.0, 1.0))))
    if tilt > max_tilt_deg:
        raise PickRefused(f"part outside the {what}: face tilted {tilt:.1f}° from the expected normal "
                          f"(limit {max_tilt_deg}°)")


def check_detection_range(base_T_face: np.ndarray, s: PickSettings) -> None:
    """PickRefused when the measured face is farther from the expected pose than the detection range."""
    check_range(base_T_face, s.expected_position, s.expected_normal, s.max_offset, s.max_tilt_deg,
                "detection range")


def target_frame(position: np.ndarray, toward_camera: np.ndarray) -> np.ndarray:
    """base_T_target: origin at ``position``, z = ``toward_camera`` (unit), x = base x projected (else base y)."""
    z = np.asarray(toward_camera, dtype=float) / np.linalg.norm(toward_camera)
    x = np.array([1.0, 0.0, 0.0]) - z * z[0]
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z * z[1]
    x /= np.linalg.norm(x)
    return transform(np.stack([x, np.cross(z, x), z], axis=1), position)


def tcp_seeing(rig: StereoRig, tcp_T_camera: np.ndarray, base_T_target: np.ndarray, distance: float) -> np.ndarray:
    """base_T_tcp putting the target on the rig's viewing axis at ``distance`` (m), its z toward the rig."""
    mid = 0.5 * (rig.camera_centre("left") + rig.camera_centre("right"))
    axis = rig.viewing_axis()
    return base_T_target @ inverse(face_transform(mid + distance * axis, -axis)) @ inverse(tcp_T_camera)


def overview_direction(position: np.ndarray, normal: np.ndarray, tilt_deg: float,
                       azimuth_deg: float = 0.0) -> np.ndarray:
    """Unit direction from the face to an overview camera (base frame).

    ``normal`` tilted by ``tilt_deg`` toward the base's z axis (where the robot stands), turned by
    ``azimuth_deg`` about the normal (90: to the robot's left), so the camera sees the part's side as well
    as its face.
    """
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    inward = -np.asarray(position, dtype=float) * np.array([1.0, 1.0, 0.0])
    inward -= n * (inward @ n)
    if np.linalg.norm(inward) < 1e-6:  # straight above the base or the face turned toward it: tilt about base y
        inward = np.array([1.0, 0.0, 0.0]) - n * n[0]
    inward /= np.linalg.norm(inward)
    a = np.radians(azimuth_deg)
    inward = np.cos(a) * inward + np.sin(a) * np.cross(n, inward)
    t = np.radians(tilt_deg)
    return np.cos(t) * n + np.sin(t) * inward


def grasp_frame(base_T_face: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """base_T_tcp at the face centre, z into the face, x as close as possible to ``reference``'s x."""
    z = -base_T_face[:3, 2]
    x = reference[:3, 0] - z * (reference[:3, 0] @ z)
    if np.linalg.norm(x) < 1e-6:  # reference x along the approach: use its y instead
        x = reference[:3, 1] - z * (reference[:3, 1] @ z)
    x /= np.linalg.norm(x)
    return transform(np.stack([x, np.cross(z, x), z], axis=1), base_T_face[:3, 3])


def plan(base_T_face: np.ndarray, base_T_view: np.ndarray, s: PickSettings) -> dict[str, np.ndarray]:
    """The TCP waypoints of one pick (base frame): pre_grasp, grasp, lift; validated against the settings."""
    check_detection_range(base_T_face, s)
    at_face = grasp_frame(base_T_face, base_T_view)
    z = at_face[:3, 2]

    def along(d: float) -> np.ndarray:
        t = at_face.copy()
        t[:3, 3] = at_face[:3, 3] + d * z
        return t
    return {"pre_grasp": along(-s.approach), "grasp": along(s.grasp_depth),
            "lift": along(s.grasp_depth - s.lift)}


def check_motion(arm: Arm, waypoints: list[tuple[str, np.ndarray]], seed: np.ndarray, s: PickSettings,
                 steps: int = 10) -> list[np.ndarray]:
    """Joint solutions of the waypoints, each straight segment inside the workspace box and reachable.

    Raises PickRefused naming the waypoint. Segments are checked at ``steps`` points (moveL is linear).
    """
    q = np.asarray(seed, dtype=float)
    current = arm.tcp(q)
    solutions = []
    for name, target in waypoints:
        for k in range(1, steps + 1):
            f = k / steps
            point = target[:3, 3] * f + current[:3, 3] * (1 - f)
            if np.any(point < s.workspace_min) or np.any(point > s.workspace_max):
                raise PickRefused(f"{name}: the TCP would leave the workspace box at "
                                  f"{np.round(point, 3).tolist()} m (box {list(s.workspace_min)} .. "
                                  f"{list(s.workspace_max)})")
        try:
            q = arm.solve(target, q)
        except UnreachableError as err:
            raise PickRefused(f"{name}: {err}") from None
        solutions.append(q)
        current = target
    return solutions


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(position distance m, rotation angle rad) between two transforms."""
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), angle_between(a, b)

