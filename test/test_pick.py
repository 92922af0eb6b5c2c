"""Pick planning: frames chain, detection range, waypoints, workspace and reachability checks."""

import numpy as np
import pytest

from cyl_locator.robot.pick import (
    PickRefused,
    PickSettings,
    check_motion,
    check_range,
    face_in_base,
    overview_direction,
    plan,
    pose_error,
    target_frame,
)
from cyl_locator.robot.poses import face_transform, from_pose_vector, inverse
from cyl_locator.robot.ur_kinematics import Arm

HOME = np.radians([0, -90, 90, -90, -90, 0])
ARM = Arm(tool0_T_tcp=from_pose_vector([0, 0, 0.15, 0, 0, 0]))
TCP_T_CAMERA = from_pose_vector([0.0, 0.09, -0.05, 0.0, 0.0, np.pi / 2])


def test_face_transform_convention():
    t = face_transform([0.1, 0.0, 0.4], [0.0, 0.1, -1.0])
    n = np.array([0.0, 0.1, -1.0]) / np.linalg.norm([0.0, 0.1, -1.0])
    assert np.allclose(t[:3, 2], n) and abs(t[1, 0]) < 1e-12 and np.isclose(np.linalg.det(t[:3, :3]), 1.0)


def test_face_in_base_inverts_the_camera_chain():
    base_T_tcp = ARM.tcp(HOME)
    base_T_face = from_pose_vector([0.5, -0.1, 0.05, np.pi, 0.0, 0.0])  # face up, on the table
    camera_T_face = inverse(base_T_tcp @ TCP_T_CAMERA) @ base_T_face
    assert np.allclose(face_in_base(base_T_tcp, TCP_T_CAMERA, camera_T_face), base_T_face, atol=1e-12)


def settings(**kw) -> PickSettings:
    return PickSettings(**{"expected_position": np.array([-0.45, -0.13, 0.05]),
                           "expected_normal": np.array([0, 0, 1.0]), **kw})


def face_at(position, normal=(0, 0, 1.0)) -> np.ndarray:
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    t = np.eye(4)
    x = np.cross([0, 1.0, 0], n)
    x /= np.linalg.norm(x)
    t[:3, :3] = np.stack([x, np.cross(n, x), n], axis=1)
    t[:3, 3] = position
    return t


def test_waypoints_approach_along_the_axis_into_the_face():
    s = settings()
    face = face_at([-0.44, -0.12, 0.05])
    view = ARM.tcp(HOME)
    wp = plan(face, view, s)
    assert np.allclose(wp["grasp"][:3, 2], [0, 0, -1])  # TCP z into the face
    assert np.allclose(wp["pre_grasp"][:3, 3], face[:3, 3] + [0, 0, s.approach])
    assert np.allclose(wp["grasp"][:3, 3], face[:3, 3] - [0, 0, s.grasp_depth])
    assert np.allclose(wp["lift"][:3, 3], wp["grasp"][:3, 3] + [0, 0, s.lift])
    assert pose_error(wp["grasp"], view)[1] < np.pi / 2  # x kept close to the view pose's
    qs = check_motion(ARM, list(wp.items()), HOME, s)
    assert len(qs) == 3 and all(np.allclose(ARM.tcp(q), t, atol=1e-7) for q, t in zip(qs, wp.values(), strict=True))


@pytest.mark.parametrize(("face", "words"), [
    (face_at([-0.35, -0.13, 0.05]), "100.0 mm from the expected position"),
    (face_at([-0.45, -0.13, 0.05], normal=(0.5, 0, 1.0)), "tilted 26.6°"),
    (face_at([np.nan, 0, 0]), "outside the detection range"),
])
def test_parts_outside_the_detection_range_are_refused(face, words):
    with pytest.raises(PickRefused, match=words):
        plan(face, ARM.tcp(HOME), settings())


def test_motion_leaving_the_workspace_or_out_of_reach_is_refused():
    s = settings(workspace_min=(-0.8, -0.8, 0.1))
    wp = plan(face_at([-0.44, -0.12, 0.05]), ARM.tcp(HOME), s)
    with pytest.raises(PickRefused, match="grasp: the TCP would leave the workspace box"):
        check_motion(ARM, list(wp.items()), HOME, s)
    far = settings(expected_position=np.array([-1.2, 0.0, 0.05]), max_offset=0.1)
    wp = plan(face_at([-1.2, 0.0, 0.05]), ARM.tcp(HOME), far)
    with pytest.raises(PickRefused, match=r"pre_grasp: .*beyond the arm's reach"):
        check_motion(ARM, list(wp.items()), HOME, settings(workspace_min=(-2, -2, -1), workspace_max=(2, 2, 2)))


def test_check_range_names_the_range_and_the_excess():
    face = face_at([0.03, 0.04, 0.0], [0.0, np.sin(0.2), np.cos(0.2)])
    check_range(face, np.zeros(3), np.array([0, 0, 1.0]), 0.051, 12.0, "search range")
    with pytest.raises(PickRefused, match=r"outside the search range: 50.0 mm .*limit 49 mm"):
        check_range(face, np.zeros(3), np.array([0, 0, 1.0]), 0.049, 12.0, "search range")
    with pytest.raises(PickRefused, match=r"tilted 11.5° .*limit 11.0°"):
        check_range(face, np.zeros(3), np.array([0, 0, 1.0]), 0.051, 11.0, "search range")


def test_target_frame_is_right_handed_with_x_from_the_base_x():
    t = target_frame(np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.6, 0.8]))
    assert np.allclose(t[:3, 2], [0.0, 0.6, 0.8]) and np.allclose(t[:3, 0], [1.0, 0.0, 0.0])
    assert np.isclose(np.linalg.det(t[:3, :3]), 1.0) and np.allclose(t[:3, 3], [0.1, 0.2, 0.3])
    along_x = target_frame(np.zeros(3), np.array([1.0, 0.0, 0.0]))  # base x unusable: base y instead
    assert np.allclose(along_x[:3, 0], [0.0, 1.0, 0.0]) and np.isclose(np.linalg.det(along_x[:3, :3]), 1.0)


def test_overview_direction_tilts_the_normal_toward_the_robot():
    d = overview_direction(np.array([-0.45, -0.25, 0.12]), np.array([0, 0, 1.0]), 35.0)
    assert np.isclose(np.linalg.norm(d), 1.0) and np.isclose(np.degrees(np.arccos(d[2])), 35.0)
    toward_base = np.array([0.45, 0.25]) / np.linalg.norm([0.45, 0.25])
    assert np.allclose(d[:2] / np.linalg.norm(d[:2]), toward_base)
    assert np.allclose(overview_direction(np.array([0.0, 0.0, 0.3]), np.array([0, 0, 1.0]), 20.0),
                       [np.sin(np.radians(20)), 0.0, np.cos(np.radians(20))])  # above the base: about base y
    turned = overview_direction(np.array([-0.45, -0.25, 0.12]), np.array([0, 0, 1.0]), 35.0, 90.0)
    assert np.isclose(np.degrees(np.arccos(turned[2])), 35.0)
    assert np.allclose(turned[:2] / np.linalg.norm(turned[:2]), [-toward_base[1], toward_base[0]])  # counter-clockwise
