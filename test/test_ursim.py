"""cyl-ursim against the unmodified ur_rtde client (through our supervised worker) on loopback addresses."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cyl_locator.robot.poses import from_pose_vector, to_pose_vector
from cyl_locator.robot.ur_client import URClient, URError

BIN = Path(sys.executable).parent
WATCHDOG_HZ = 2.0  # test clients' watchdog: loose enough for a busy machine (the grasp node's default is 10)
# a fresh loopback address per simulator (and per pytest-xdist worker): no port clashes
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw"))
_HOSTS = iter(f"127.0.0.{k}" for k in range(20 + 80 * _WORKER, 100 + 80 * _WORKER))


class Sim:
    """A cyl-ursim process and its control channel."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        self.host = next(_HOSTS)
        self.world = tmp_path / f"world_{self.host}.json"
        self.proc = subprocess.Popen([BIN / "cyl-ursim", "--host", self.host, "--world-file", str(self.world),
                                      "--max-runtime", "120", *args], stdout=subprocess.PIPE, text=True)
        self.ports = json.loads(self.proc.stdout.readline())
        self.control = socket.create_connection((self.host, self.ports["control"]), timeout=5)
        self.stream = self.control.makefile("rw")

    def send(self, **request: object) -> dict:
        self.stream.write(json.dumps(request) + "\n")
        self.stream.flush()
        return json.loads(self.stream.readline())

    def close(self) -> int:
        self.control.close()
        self.proc.terminate()
        return self.proc.wait(timeout=10)


def dashboard_replies(host: str, port: int, *commands: str) -> list[str]:
    """Dashboard commands over one connection, as an operator or a cell PLC gives them: their replies."""
    with socket.create_connection((host, port), timeout=5) as conn:
        stream = conn.makefile("rw")
        stream.readline()  # the greeting
        replies = []
        for cmd in commands:
            stream.write(cmd + "\n")
            stream.flush()
            replies.append(stream.readline().strip())
        return replies


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path, "--unlock-delay", "0.5")
    yield s
    if s.proc.poll() is None:
        s.close()


def ready_client(sim: Sim) -> URClient:
    client = URClient(sim.host, timeout=10.0, watchdog_hz=WATCHDOG_HZ)
    client.connect(control=False)
    client.dashboard("powerOn")
    client.dashboard("brakeRelease")
    client.start_control()
    return client


def test_moves_outputs_and_state_through_the_real_client(sim):
    client = ready_client(sim)
    try:
        state = client.state()
        assert state.robot_mode == 7 and state.safety_mode == 1 and state.program_running
        start = np.array(state.tcp_pose)
        target = start + np.array([0.03, -0.02, -0.05, 0, 0, 0])
        assert client.control("moveL", target.tolist(), 0.25, 1.2, timeout=20.0) is True
        time.sleep(0.02)  # the receive stream runs 2 ms behind the control stream's "done"
        assert np.allclose(client.state().tcp_pose[:3], target[:3], atol=1e-6)
        q = np.array(client.state().q) + np.radians([10, 0, 0, 0, 0, 0])
        assert client.control("moveJ", q.tolist(), 1.0, 1.4, timeout=20.0) is True
        time.sleep(0.02)
        assert np.allclose(client.state().q, q, atol=1e-9)
        # asynchronous move, watched and stopped
        pose = client.state().tcp_pose
        assert client.control("moveL", [pose[0] + 0.1, *pose[1:]], 0.05, 0.5, True) is True
        deadline = time.monotonic() + 10.0  # 5 mm take 0.15 s of controller time, more under load
        while client.state().tcp_pose[0] - pose[0] < 0.005:
            assert time.monotonic() < deadline, "the asynchronous move did not get 5 mm in 10 s"
            time.sleep(0.01)
        assert client.control("getAsyncOperationProgress") >= 0
        client.control("stopL", 2.0)
        before, deadline = client.state().tcp_pose, time.monotonic() + 10.0
        while True:  # at rest: two reads 0.2 s apart agree
            time.sleep(0.2)
            stopped = client.state().tcp_pose
            if np.allclose(stopped, before):
                break
            assert time.monotonic() < deadline, "the arm did not come to rest within 10 s of stopL"
            before = stopped
        assert 0.005 < stopped[0] - pose[0] < 0.05
        assert client.io("setStandardDigitalOut", 3, True) is True
        time.sleep(0.05)
        assert client.state().digital_out[3]
        assert "RUNNING" in client.dashboard("robotmode")
    finally:
        client.close()


def test_protective_stop_mid_move_then_recovery(sim):
    client = ready_client(sim)
    try:
        pose = client.state().tcp_pose
        assert client.control("moveL", [pose[0], pose[1], pose[2] - 0.2, *pose[3:]], 0.05, 0.5, True)
        time.sleep(0.2)
        assert sim.send(cmd="fault", name="protective_stop")["ok"]
        time.sleep(0.05)
        state = client.state()
        assert state.protective_stopped and state.safety_mode == 3 and not state.program_running
        assert client.control("moveL", pose, 0.25, 1.2) is False  # refused while stopped
        with pytest.raises(URError, match="Cannot unlock protective stop until 5s"):
            client.dashboard("unlockProtectiveStop")
        time.sleep(0.6)
        client.dashboard("unlockProtectiveStop")
        client.control("reuploadScript")
        deadline = time.monotonic() + 5
        while not client.state().program_running:
            assert time.monotonic() < deadline, "control script did not restart"
            time.sleep(0.05)
        assert client.control("moveL", pose, 0.25, 1.2, timeout=20.0) is True
    finally:
        client.close()


def test_dropped_and_refused_connections_are_errors_not_hangs(sim):
    client = ready_client(sim)
    try:
        sim.send(cmd="fault", name="refuse_connections", on=True)
        sim.send(cmd="fault", name="drop_connections")
        time.sleep(3.0)  # the receive side times out after 2.5 s without data
        fresh = URClient(sim.host, timeout=5.0, connect_timeout=8.0, watchdog_hz=WATCHDOG_HZ)
        with pytest.raises(URError):
            fresh.connect()  # refused
        fresh.kill()
        sim.send(cmd="clear")
        client.connect()  # a new worker, every interface built anew
        assert client.state().robot_mode == 7
    finally:
        client.close()


def test_stopped_program_refuses_moves(sim):
    client = ready_client(sim)
    try:
        sim.send(cmd="fault", name="program_stopped")
        time.sleep(0.05)
        pose = client.state().tcp_pose
        assert not client.state().program_running
        assert client.control("moveL", pose, 0.25, 1.2) is False
    finally:
        client.close()


def test_a_frozen_stream_ends_the_call_in_bounded_time(sim):
    """The client gives up after its 2.5 s read deadline (False), or our timeout (ours, or the watchdog kicker's)
    resets the link, and a call after it names why."""
    client = ready_client(sim)
    try:
        pose = client.state().tcp_pose
        sim.send(cmd="fault", name="freeze_stream", seconds=60)
        t = time.monotonic()
        try:
            result = client.control("moveL", [pose[0], pose[1], pose[2] - 0.01, *pose[3:]], 0.25, 1.2, timeout=3.0)
        except URError as err:
            result = str(err)
        assert result is False or "the link was reset" in result  # timed out, died or gone: the link rebuilt
        assert time.monotonic() - t < 20.0  # bounded (3 s, two 1 s stops, the kill; a busy machine adds), not 60 s
    finally:
        client.kill()


def test_gripper_takes_the_part_only_when_aligned(sim):
    client = ready_client(sim)
    try:
        tcp = from_pose_vector(client.state().tcp_pose)
        face = tcp.copy()
        face[:3, 2] *= -1  # face normal against the TCP z
        face[:3, 1] *= -1
        face[:3, 3] = tcp[:3, 3] + tcp[:3, 2] * -0.01 + tcp[:3, 0] * 0.01  # 10 mm off the axis
        sim.send(cmd="set_part", name="bobbin", face_pose=to_pose_vector(face).tolist())
        client.io("setStandardDigitalOut", 0, True)
        time.sleep(0.05)
        world = sim.send(cmd="state")
        assert world["gripper_closed"] and not world["holding"]
        assert abs(world["last_grasp"]["lateral_error_m"] - 0.01) < 1e-6
        client.io("setStandardDigitalOut", 0, False)
        face[:3, 3] = tcp[:3, 3] + tcp[:3, 2] * -0.01  # on the axis, TCP 10 mm deep in the part
        sim.send(cmd="set_part", name="bobbin", face_pose=to_pose_vector(face).tolist())
        time.sleep(0.05)
        client.io("setStandardDigitalOut", 0, True)
        time.sleep(0.05)
        assert sim.send(cmd="state")["holding"]
        pose = client.state().tcp_pose
        client.control("moveL", [pose[0], pose[1], pose[2] + 0.05, *pose[3:]], 0.25, 1.2, timeout=20.0)
        time.sleep(0.1)
        moved = json.loads(sim.world.read_text())
        assert abs(moved["face_pose"][2] - to_pose_vector(face)[2] - 0.05) < 1e-6  # the part went along
    finally:
        client.close()


def test_sigterm_and_bounded_lifetime(tmp_path):
    s = Sim(tmp_path, "--max-runtime", "1.0")
    assert s.proc.wait(timeout=10) == 0  # exits by itself
    s = Sim(tmp_path)
    assert s.close() == 0
