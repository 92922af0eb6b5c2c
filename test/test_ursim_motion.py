"""The simulated arm's motions: profiles, straight moveL, limits, stops."""

import numpy as np
import pytest

from cyl_locator.robot.poses import from_pose_vector, to_pose_vector
from cyl_locator.sim.ursim.arm_motion import HOME_Q, ROBOT_MODE, RUNTIME_PLAYING, SAFETY_MODE, Profile, SimArm


def running_arm() -> SimArm:
    arm = SimArm()
    arm.robot_mode, arm.runtime_state = ROBOT_MODE["running"], RUNTIME_PLAYING
    return arm


@pytest.mark.parametrize(("length", "speed", "acc", "duration"),
                         [(1.0, 0.5, 1.0, 2.5), (0.1, 1.0, 1.0, 2 * np.sqrt(0.1))])
def test_trapezoid_and_triangle_profiles(length, speed, acc, duration):
    p = Profile(length, speed, acc)
    assert np.isclose(p.duration, duration)
    assert p.at(0) == 0 and np.isclose(p.at(p.duration), 1.0) and np.isclose(p.at(p.duration / 2), 0.5)
    samples = [p.at(t) for t in np.linspace(0, p.duration, 50)]
    assert np.all(np.diff(samples) >= 0)


def run(arm: SimArm, seconds: float, dt: float = 0.002) -> list[np.ndarray]:
    poses = []
    for _ in range(int(seconds / dt)):
        arm.step(dt)
        poses.append(arm.tcp_pose())
    return poses


def test_movel_is_straight_and_ends_on_target():
    arm = running_arm()
    start = arm.tcp_pose()
    target = start + np.array([0.05, -0.04, -0.1, 0, 0, 0])
    assert arm.command("movel", target, 0.25, 1.2) == ""
    poses = np.array(run(arm, 1.5))
    assert not arm.moving
    assert np.allclose(arm.tcp_pose(), target, atol=1e-6)
    direction = (target[:3] - start[:3]) / np.linalg.norm(target[:3] - start[:3])
    offsets = poses[:, :3] - start[:3]
    lateral = offsets - np.outer(offsets @ direction, direction)
    assert np.abs(lateral).max() < 1e-6  # straight line
    speeds = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1) / 0.002
    assert speeds.max() <= 0.25 + 1e-3


def test_movej_reaches_the_joint_target():
    arm = running_arm()
    target = HOME_Q + np.radians([20, -10, 15, 5, 0, 30])
    assert arm.command("movej", target, 1.0, 2.0) == ""
    run(arm, 2.0)
    assert np.allclose(arm.q, target)


def test_refusals_and_stops():
    arm = SimArm()
    assert "not running" in arm.command("movel", arm.tcp_pose(), 0.1, 1.0)
    arm = running_arm()
    assert "beyond the arm's reach" in arm.command("movel", np.array([1.5, 0, 0.3, 0, 3.14, 0]), 0.1, 1.0)
    assert "beyond the limits" in arm.command("movej", np.full(6, 7.0), 1.0, 1.0)
    assert arm.command("movel", arm.tcp_pose() + np.array([0, 0, -0.1, 0, 0, 0]), 0.1, 1.0) == ""
    run(arm, 0.3)
    arm.protective_stop()
    stopped = arm.tcp_pose()
    run(arm, 0.3)
    assert np.allclose(arm.tcp_pose(), stopped) and arm.safety_mode == SAFETY_MODE["protective_stop"]
    assert "safety mode" in arm.command("movel", stopped, 0.1, 1.0)
    assert to_pose_vector(from_pose_vector(stopped)).shape == (6,)
