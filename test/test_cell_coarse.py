"""Coarse to fine in the simulated cell: the part is outside the laser's reach at the view pose, the recognizer
finds it from the overview pose, the rig moves over it and the locator measures it (real rclpy, ur_rtde, pyserial).
"""

import json
import os
import re

import numpy as np
import pytest
from ros_processes import Client
from std_srvs.srv import Trigger

from cyl_locator.robot.poses import from_pose_vector
from cyl_locator.sim.cell import Cell

NOMINAL = np.array([-0.45, -0.25, 0.12])

pytestmark = pytest.mark.usefixtures("fresh_cell")  # conftest: each test from the cell as it came up


def face_at(dx: float, dy: float) -> list[float]:
    """A bobbin's face pose vector standing on the table (dx, dy) m from the nominal position."""
    return [NOMINAL[0] + dx, NOMINAL[1] + dy, NOMINAL[2], 0.0, 0.0, 0.3]


def call(client: Client, service: str, timeout: float = 180.0) -> tuple[bool, dict]:
    response = client.call(Trigger, f"/grasp/{service}", Trigger.Request(), timeout=timeout)
    return response.success, json.loads(response.message)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    c = Cell(tmp_path_factory.mktemp("coarse_cell"), domain_id=int(os.environ["ROS_DOMAIN_ID"]),
             robot_host="127.0.0.9", recognizer=True)
    client = Client("coarse_cell_client")
    yield c, client
    client.close()
    c.close()



def test_a_part_out_of_the_lasers_reach_is_found_coarse_then_measured_and_picked(cell):
    c, client = cell
    true_face = face_at(0.07, -0.05)  # 86 mm off: the laser cross misses it
    assert c.robot(cmd="set_part", name="bobbin", face_pose=true_face)["ok"]
    ok, reply = call(client, "pick")
    assert ok, reply
    coarse = reply["coarse"]
    assert coarse["part"] == "bobbin"
    assert np.linalg.norm(np.array(coarse["face_pose_base"][:3]) - true_face[:3]) < 0.005
    measured = np.array(reply["face_pose_base"])
    # one measurement: the locator's bound on its default family (radial p95 0.24 mm, bench/results/locator.md)
    assert np.linalg.norm(measured[:3] - true_face[:3]) < 3e-4
    assert from_pose_vector(measured)[2, 2] > np.cos(np.radians(0.5))  # normal within 0.5° of vertical
    world = c.robot(cmd="state")
    assert world["last_grasp"]["success"] and world["last_grasp"]["lateral_error_m"] < 5e-4
    assert all(c.alive().values())


@pytest.mark.parametrize(("offset", "search_radius", "words"), [
    (None, 0.15, "coarse search found nothing: no part recognised"),
    ((0.07, -0.05), 0.05, "the nearest recognised bobbin is part outside the search range: "),
])
def test_no_part_in_the_search_range_stops_before_any_move_toward_it(cell, offset, search_radius, words):
    c, client = cell
    face = None if offset is None else face_at(*offset)
    c.robot(cmd="set_part", name="bobbin", face_pose=face)
    assert client.set_parameters("/grasp", search_radius_m=search_radius)[0].successful
    ok, reply = call(client, "pick")
    assert not ok and reply["step"] == "recognize" and "measurement refused" in reply["error"], reply
    assert words in reply["error"], reply
    if offset is not None:  # the part is 86.0 mm from the expected position; the coarse estimate within 5 mm
        distance = float(re.search(r"outside the search range: ([0-9.]+) mm", reply["error"]).group(1))
        assert abs(distance - 1e3 * np.hypot(*offset)) < 5.0, reply
    world = c.robot(cmd="state")
    assert "overview pose: " in reply["error"] and "overview pose 2: " in reply["error"]  # both overviews tried
    # still at an overview pose (TCP above 0.4 m; the pre-grasp would be at 0.2 m), nothing grasped
    assert world["tcp_pose"][2] > 0.3 and not world["gripper_closed"]
    assert all(c.alive().values())
