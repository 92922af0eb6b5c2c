"""The arm stops when the software commanding it fails: the controller's RTDE watchdog (cyl-ursim emulating
ur_rtde's control script, driven by the real ur_rtde client) and the stop before a faulty link is dropped."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_ursim import Sim

from cyl_locator.robot.ur_client import URClient, URError

MOVER = Path(__file__).parent / "arm_mover.py"
WATCHDOG_HZ = 4.0  # a cell PC runs 10 Hz; a busy test machine's stalls must not run this one out
MOVE_S = 4.0  # the movers' move: 0.2 m at 0.05 m/s
SLACK_S = 0.6  # scheduling on a busy machine; far below what is left of the move


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path, "--robot-mode", "running")
    yield s
    if s.proc.poll() is None:
        s.close()


def z(sim: Sim) -> float:
    return sim.send(cmd="state")["tcp_pose"][2]


def time_to_rest(robot: object, within: float) -> float:
    """Seconds until the TCP stands still (three readings 20 ms apart unchanged), at most ``within``.

    ``robot``: a cyl-ursim with a ``send`` (Sim) or a ``robot`` (Cell) control request.
    """
    ask = getattr(robot, "send", None) or robot.robot

    def position() -> np.ndarray:
        return np.array(ask(cmd="state")["tcp_pose"][:3])

    start = time.monotonic()
    last, still = position(), 0
    while time.monotonic() - start < within and still < 3:
        time.sleep(0.02)
        now = position()
        still = still + 1 if np.linalg.norm(now - last) < 1e-7 else 0
        last = now
    return time.monotonic() - start


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP, "network"], ids=["SIGKILL", "SIGSTOP", "network"])
def test_the_arm_stops_when_the_commanding_process_is_killed_frozen_or_cut_off(sim, how):
    """The network: every connection cut and no new one accepted (a pulled cable)."""
    mover = subprocess.Popen([sys.executable, str(MOVER), sim.host, str(WATCHDOG_HZ)], stdout=subprocess.PIPE,
                             text=True)
    try:
        assert mover.stdout.readline().strip() == "moving"
        start = z(sim)
        time.sleep(1.0)  # kicked all along: four watchdog periods later the arm still moves
        assert start - z(sim) > 0.002  # (how far depends on how much CPU the simulator got)
        if how == "network":
            sim.send(cmd="fault", name="refuse_connections", on=True)
            sim.send(cmd="fault", name="drop_connections")
        else:
            mover.send_signal(how)
        assert time_to_rest(sim, MOVE_S) < MOVE_S, "the arm did not come to rest"
        left = 0.2 - (start - z(sim))
        assert left > 0.1, left  # stopped early in the move, not at its end
        # in controller time (the simulator's 2 ms ticks, which a stall of its process delays but does not
        # skip): the watchdog stopped the program one tick after its period without a kick
        fired = [m for m in sim.send(cmd="state")["messages"]
                 if m.startswith(f"RTDE watchdog: input_int_register_0 not updated at {WATCHDOG_HZ:g} Hz")
                 and m.endswith("program stopped")]
        assert len(fired) == 1, fired
        silent_ms = float(fired[0].split("(silent ")[1].split(" ms)")[0])
        assert 1000 / WATCHDOG_HZ < silent_ms <= 1000 / WATCHDOG_HZ + 10, fired
    finally:
        mover.kill()
        mover.wait(timeout=10)


def test_a_request_timeout_mid_move_stops_the_arm_before_the_link_is_dropped_and_says_how(sim):
    """The worker hangs (SIGSTOP): the request times out after 1 s, long before the slow watchdog (0.2 Hz)."""
    client = URClient(sim.host, timeout=1.0, watchdog_hz=0.2)
    try:
        client.connect()
        pose = client.state().tcp_pose
        assert client.control("moveL", [pose[0], pose[1], pose[2] - 0.2, *pose[3:]], 0.05, 0.5, True)
        time.sleep(0.3)
        os.kill(client._proc.pid, signal.SIGSTOP)  # the ur_rtde worker hangs
        start = time.monotonic()
        with pytest.raises(URError) as caught:
            client.state()
        message = str(caught.value)
        assert "no answer from the robot" in message and "the arm was stopped by the dashboard's stop (Stopped)" \
            in message and "the link was reset" in message, message
        assert time_to_rest(sim, MOVE_S) < SLACK_S and time.monotonic() - start < 1.0 + 2.0 + SLACK_S + 1.0
        world = sim.send(cmd="state")
        assert world["runtime_state"] != 2 and not any("watchdog" in m for m in world["messages"]), world
        assert not client.connected
    finally:
        client.kill()


def test_a_blocking_move_is_waited_for_under_the_watchdog(sim):
    """ur_rtde's blocking moveL would starve the kicks; the client makes it asynchronous and waits itself."""
    client = URClient(sim.host, timeout=5.0, watchdog_hz=WATCHDOG_HZ)
    try:
        client.connect()
        pose = np.array(client.state().tcp_pose)
        target = pose + np.array([0.0, 0.0, -0.05, 0, 0, 0])
        t = time.monotonic()
        assert client.control("moveL", target.tolist(), 0.05, 0.5, timeout=20.0) is True  # 1 s, four periods
        assert time.monotonic() - t > 0.9
        assert np.linalg.norm(np.array(client.state().tcp_pose)[:3] - target[:3]) < 1e-3
        assert client.state().program_running  # the watchdog never fired
    finally:
        client.close()
