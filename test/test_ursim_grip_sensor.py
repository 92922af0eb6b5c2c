"""cyl-ursim's grip sensor (--grip-sensor) and slip fault, read through the grasp node's own client (real ur_rtde)."""

import time

import numpy as np
import pytest
from test_ursim import Sim, ready_client
from test_ursim_conformance import send_script, wait_for

from cyl_locator.robot.grip_sensor import GripSensor
from cyl_locator.robot.poses import from_pose_vector, to_pose_vector
from cyl_locator.robot.ur_client import URClient

# wiring -> (open, closed on nothing, holding a part)
WIRINGS = {"tool_digital_input:1": (False, False, True), "standard_digital_input:3": (False, False, True),
           "tool_analog_input:0": (0.5, 2.5, 5.0), "standard_analog_input:1": (0.5, 2.5, 5.0)}


def reading(client: URClient, wiring: str) -> float | bool:
    kind, _, n = wiring.partition(":")
    sensor = GripSensor(kind, int(n))
    return sensor.reading(client.state(), client.tool_analog_in() if kind == "tool_analog_input" else None)


def part_on_axis(sim: Sim, client: URClient) -> np.ndarray:
    """Place the part with its face 10 mm above the TCP, on its axis (a grasp there holds it): base_T_face."""
    tcp = from_pose_vector(client.state().tcp_pose)
    face = tcp.copy()
    face[:3, 2] *= -1
    face[:3, 1] *= -1
    face[:3, 3] = tcp[:3, 3] + tcp[:3, 2] * -0.01
    assert sim.send(cmd="set_part", name="bobbin", face_pose=to_pose_vector(face).tolist())["ok"]
    return face


def close_gripper(client: URClient, close: bool) -> None:
    client.io("setStandardDigitalOut", 0, close)
    wait_for(lambda: client.state().digital_out[0] == close, what="the gripper output")


@pytest.mark.parametrize("wiring", WIRINGS)
def test_the_wired_input_shows_the_part_held_and_a_slip_drops_it(tmp_path, wiring):
    sim = Sim(tmp_path, "--grip-sensor", wiring)
    client = ready_client(sim)
    try:
        opened, empty, holding = WIRINGS[wiring]
        assert reading(client, wiring) == opened
        close_gripper(client, True)  # nothing under the jaws
        wait_for(lambda: reading(client, wiring) == empty, what="closed on nothing")
        close_gripper(client, False)
        face = part_on_axis(sim, client)
        close_gripper(client, True)
        wait_for(lambda: reading(client, wiring) == holding, what="holding")
        assert sim.send(cmd="state")["grip_sensor"] == wiring
        assert sim.send(cmd="fault", name="slip")["ok"]
        wait_for(lambda: reading(client, wiring) == empty, what="the part dropped")
        world = sim.send(cmd="state")
        assert world["gripper_closed"] and not world["holding"]
        assert np.allclose(world["face_pose"][:3], face[:3, 3], atol=1e-6)  # fell back where it was gripped
    finally:
        client.close()
        sim.close()


def test_a_slip_on_lift_drops_the_part_once_the_tcp_rises(tmp_path):
    sim = Sim(tmp_path, "--grip-sensor", "tool_digital_input:0")
    client = ready_client(sim)
    try:
        face = part_on_axis(sim, client)
        close_gripper(client, True)
        assert sim.send(cmd="fault", name="slip", when="lift")["ok"]
        time.sleep(0.1)
        assert sim.send(cmd="state")["holding"]  # not yet: the arm has not moved
        pose = client.state().tcp_pose
        assert client.control("moveL", [pose[0], pose[1], pose[2] + 0.05, *pose[3:]], 0.25, 1.2, timeout=20.0)
        world = sim.send(cmd="state")
        assert not world["holding"] and "slipped out during the lift" in world["last_grasp"]["dropped"]
        assert abs(world["face_pose"][2] - face[2, 3]) < 1e-6  # on the table, not 50 mm up with the gripper
        assert not reading(client, "tool_digital_input:0")
        assert not sim.send(cmd="fault", name="slip", when="later")["ok"]
    finally:
        client.close()
        sim.close()


def test_urscript_reads_the_same_wiring(tmp_path):
    sim = Sim(tmp_path, "--grip-sensor", "tool_digital_input:0", "--robot-mode", "running")
    try:
        sim.send(cmd="set_part", name="bobbin", face_pose=None)
        send_script(sim, "set_standard_digital_out(0, True)\n"
                         "textmsg(\"tool \", get_tool_digital_in(0))\n"
                         "textmsg(\"standard \", get_standard_digital_in(3))\n"
                         "textmsg(\"analog \", get_tool_analog_in(0))\n")
        text = "\n".join(wait_for(lambda: [m for m in sim.send(cmd="state")["messages"] if "analog" in m] and
                                  sim.send(cmd="state")["messages"], what="the script's messages"))
        assert "textmsg: tool False" in text and "textmsg: standard False" in text and "textmsg: analog 0" in text
        client = ready_client(sim)
        try:
            part_on_axis(sim, client)
        finally:
            client.close()
        send_script(sim, "set_standard_digital_out(0, False)\nset_standard_digital_out(0, True)\n"
                         "textmsg(\"held \", get_tool_digital_in(0))\n")
        wait_for(lambda: any("textmsg: held True" in m for m in sim.send(cmd="state")["messages"]),
                 what="the script to read the held part")
    finally:
        sim.close()
