"""The grasp node killed or frozen in the middle of a move: the controller's watchdog stops the arm (the real
ur_rtde client in the node against cyl-ursim; slow moves so that the signal falls mid-move)."""

import os
import signal
import threading
import time

import numpy as np
import pytest
from std_srvs.srv import Trigger
from test_watchdog import time_to_rest

from cyl_locator.nodes.ros_client import RosClient
from cyl_locator.sim.cell import Cell

WATCHDOG_HZ = 4.0  # see test_watchdog
SLACK_S = 0.6


def _pick_in_background() -> None:
    client = RosClient("watchdog_pick_client")
    try:
        client.call(Trigger, "/grasp/pick", Trigger.Request(), timeout=30.0)
    except TimeoutError:
        pass  # the node is gone: no answer is the expected outcome
    finally:
        client.close()


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["SIGKILL", "SIGSTOP"])
def test_the_arm_stops_when_the_grasp_node_dies_or_freezes_mid_move(tmp_path, how):
    with Cell(tmp_path / "cell", domain_id=int(os.environ["ROS_DOMAIN_ID"]), robot_host="127.0.0.12",
              grasp_params=("speed:=0.02", f"watchdog_hz:={WATCHDOG_HZ}")) as cell:
        start = np.array(cell.robot(cmd="state")["tcp_pose"][:3])
        threading.Thread(target=_pick_in_background, daemon=True).start()
        deadline = time.monotonic() + 60.0
        while np.linalg.norm(np.array(cell.robot(cmd="state")["tcp_pose"][:3]) - start) < 0.005:
            assert time.monotonic() < deadline, "the pick never started moving the arm"
            time.sleep(0.02)
        cell.procs["grasp"].send_signal(how)
        try:
            stopped_after = time_to_rest(cell, 5.0)
            assert stopped_after < 1.0 / WATCHDOG_HZ + SLACK_S, stopped_after
            messages = cell.robot(cmd="state")["messages"]
            assert any("RTDE watchdog" in m and "program stopped" in m for m in messages), messages
        finally:
            cell.procs["grasp"].kill()
