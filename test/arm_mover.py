"""A process that starts one long linear move through URClient and then only waits (its watchdog kicker runs).

Usage: arm_mover.py HOST WATCHDOG_HZ. Prints "moving" once the move was accepted; the test then signals it.
"""

import sys
import time

from cyl_locator.robot.ur_client import URClient

if __name__ == "__main__":
    host, hz = sys.argv[1], float(sys.argv[2])
    client = URClient(host, timeout=10.0, watchdog_hz=hz)
    client.connect()
    pose = client.state().tcp_pose
    if not client.control("moveL", [pose[0], pose[1], pose[2] - 0.2, *pose[3:]], 0.05, 0.5, True):
        sys.exit("the move was refused")
    print("moving", flush=True)
    time.sleep(60.0)
    client.close()
