"""The grasp node killed or frozen in the middle of a move: the controller's watchdog stops the arm (the real
ur_rtde client in the node against cyl-ursim; slow moves so that the signal falls mid-move)."""

import os
import re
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
SPEED_M_S = 0.02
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
              grasp_params=(f"speed:={SPEED_M_S}", f"watchdog_hz:={WATCHDOG_HZ}")) as cell:
        def tcp() -> np.ndarray:
            return np.array(cell.robot(cmd="state")["tcp_pose"][:3])

        start = tcp()
        threading.Thread(target=_pick_in_background, daemon=True).start()
        deadline = time.monotonic() + 60.0
        while np.linalg.norm(tcp() - start) < 0.005:
            assert time.monotonic() < deadline, "the pick never started moving the arm"
            time.sleep(0.02)
        before = tcp()
        cell.procs["grasp"].send_signal(how)
        try:
            assert time_to_rest(cell, 10.0) < 10.0, "the arm did not come to rest"
            # judged by the controller's clock, not ours: a starved simulator's runs slow, a real controller's
            # does not. The watchdog fired one period after the last kick, and the arm braked at once.
            travelled = np.linalg.norm(tcp() - before)
            assert travelled < SPEED_M_S * (1.0 / WATCHDOG_HZ + SLACK_S), travelled
            messages = cell.robot(cmd="state")["messages"]
            fired = [m for m in messages if "RTDE watchdog" in m and "program stopped" in m]
            assert fired, messages
            silent_ms = float(re.search(r"silent ([0-9]+) ms", fired[-1]).group(1))
            assert 1000 / WATCHDOG_HZ < silent_ms < 1000 / WATCHDOG_HZ + 10, fired
        finally:
            cell.procs["grasp"].kill()
