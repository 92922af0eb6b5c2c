"""Hand-eye data collection: arm poses around a board, a stereo pair at each, written for ``cyl-calibrate``.

The views look at the board centre from ``distance`` with tilts up to ``max_tilt_deg`` about varied axes
and turns about the viewing axis, aimed with a rough hand-eye guess. Metres, radians, UR base frame.
Board frame: z into the board, so a board lying face up has z pointing down, as the camera looks.
"""

import numpy as np

from cyl_locator.robot.poses import inverse, rotation_matrix, transform
from cyl_locator.robot.ur_kinematics import Arm, UnreachableError


def view_poses(base_T_board_centre: np.ndarray, tcp_T_camera: np.ndarray, arm: Arm, seed_q: np.ndarray,
               count: int, distance: float = 0.45, max_tilt_deg: float = 20.0, max_turn_deg: float = 30.0,
               seed: int = 0) -> list[np.ndarray]:
    """Reachable base_T_tcp poses whose camera looks at the board centre; tilt axes spread around."""
    rng = np.random.default_rng(seed)
    poses = []
    q = np.asarray(seed_q, dtype=float)
    attempts = 0
    while len(poses) < count and attempts < 20 * count:
        attempts += 1
        k = len(poses)
        azimuth = 2 * np.pi * (k * 0.618034 % 1.0)  # golden-angle spread of the tilt axes
        tilt = np.deg2rad(max_tilt_deg) * (0.35 + 0.65 * rng.uniform())
        axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        look = rotation_matrix(tilt * axis) @ rotation_matrix([0.0, 0.0, np.deg2rad(max_turn_deg) * rng.uniform(-1, 1)])
        r = base_T_board_centre[:3, :3] @ look
        camera = transform(r, base_T_board_centre[:3, 3] - distance * r[:, 2])
        tcp = camera @ inverse(tcp_T_camera)
        try:
            q = arm.solve(tcp, q)
        except UnreachableError:
            continue
        poses.append(tcp)
    return poses
