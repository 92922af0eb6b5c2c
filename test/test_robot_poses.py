"""Pose vectors, transforms and the UR5e kinematics."""

import numpy as np
import pytest

from cyl_locator.robot.poses import (
    BASE_LINK_T_BASE,
    angle_between,
    from_pose_vector,
    from_quaternion_xyzw,
    inverse,
    quaternion_xyzw,
    rotation_matrix,
    rotation_vector,
    to_pose_vector,
)
from cyl_locator.robot.ur_kinematics import Arm, UnreachableError

RNG = np.random.default_rng(11)


def random_rotvec(angle: float) -> np.ndarray:
    axis = RNG.normal(size=3)
    return angle * axis / np.linalg.norm(axis)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.3, 2.0, np.pi - 1e-3, np.pi - 1e-7, np.pi])
def test_rotation_vector_round_trip_over_the_whole_range(angle):
    for _ in range(20):
        v = random_rotvec(angle)
        r = rotation_matrix(v)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
        back = rotation_vector(r)
        assert np.allclose(rotation_matrix(back), r, atol=1e-9)
        if angle < np.pi - 1e-3:
            assert np.allclose(back, v, atol=1e-9)


def test_pose_vector_round_trip_and_inverse():
    p = np.array([0.3, -0.2, 0.5, *random_rotvec(1.2)])
    t = from_pose_vector(p)
    assert np.allclose(to_pose_vector(t), p, atol=1e-12)
    assert np.allclose(inverse(t) @ t, np.eye(4), atol=1e-12)


def test_known_rotation_vector():
    # 90° about z maps x to y
    t = from_pose_vector([0, 0, 0, 0, 0, np.pi / 2])
    assert np.allclose(t[:3, :3] @ [1, 0, 0], [0, 1, 0])


def test_quaternions_agree_with_the_rotation_vector():
    for angle in (0.0, 0.5, 3.0, np.pi):
        r = rotation_matrix(random_rotvec(angle))
        q = quaternion_xyzw(r)
        assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
        assert np.allclose(from_quaternion_xyzw(q), r, atol=1e-9)
        assert np.isclose(2 * np.arccos(min(1.0, q[3])), angle, atol=1e-6)


def test_angle_between_and_base_link():
    a = from_pose_vector([0, 0, 0, 0, 0, 0.2])
    b = from_pose_vector([0, 0, 0, 0, 0, 0.5])
    assert np.isclose(angle_between(a, b), 0.3)
    assert np.allclose(BASE_LINK_T_BASE[:3, :3], rotation_matrix([0, 0, np.pi]), atol=1e-12)


def test_bad_pose_vectors_are_refused():
    with pytest.raises(ValueError, match="6 finite numbers"):
        from_pose_vector([0, 0, 0, 0, np.nan, 0])
    with pytest.raises(ValueError, match="6 finite numbers"):
        from_pose_vector([0, 0, 0])


HOME = np.radians([0, -90, 90, -90, -90, 0])


def test_forward_kinematics_of_the_published_home_pose():
    flange = Arm().flange(HOME)
    # forearm horizontal along -x, wrist pointing down: x = -(a3 + d5), z = d1 - a2 - d6, y = -d4
    assert np.allclose(flange[:3, 3], [-0.3922 - 0.0997, -0.1333, 0.1625 + 0.425 - 0.0996], atol=1e-12)
    assert np.allclose(flange[:3, 2], [0, 0, -1], atol=1e-12)


def test_inverse_kinematics_recovers_random_configurations():
    arm = Arm(tool0_T_tcp=from_pose_vector([0, 0, 0.15, 0, 0, 0]))
    for _ in range(10):
        q = HOME + RNG.uniform(-0.4, 0.4, 6)
        target = arm.tcp(q)
        solved = arm.solve(target, HOME)
        assert np.allclose(arm.tcp(solved), target, atol=1e-8)


def test_unreachable_poses_are_refused():
    arm = Arm()
    with pytest.raises(UnreachableError, match="beyond the arm's reach"):
        arm.solve(from_pose_vector([1.2, 0, 0.3, 0, np.pi, 0]), HOME)
