"""The serial laser switch (real pyserial) against the simulated controller on a pseudo-terminal."""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cyl_locator.robot.laser import LaserError, LaserProtocol, LaserSwitch, SerialSettings
from cyl_locator.sim.laser_controller import LaserControllerSim


@pytest.fixture
def sim(tmp_path):
    controller = LaserControllerSim(link=tmp_path / "ttyLASER", state_file=tmp_path / "laser.json", slow_s=1.0)
    yield controller
    controller.close()


def switch(sim, **kw) -> LaserSwitch:
    return LaserSwitch(SerialSettings(port=sim.port, timeout=kw.pop("timeout", 0.3), **kw))


def test_on_off_are_acknowledged_read_back_and_seen_by_the_camera(sim):
    laser = switch(sim)
    laser.set(True)
    assert laser.state is True and laser.query() is True
    assert json.loads(sim.state_file.read_text())["on"] is True
    laser.set(False)
    assert laser.query() is False and json.loads(sim.state_file.read_text())["on"] is False
    # open (reads the state), LASER ON, read-back, query, LASER OFF, read-back, query
    assert sim.commands == ["LASER?", "LASER ON", "LASER?", "LASER?", "LASER OFF", "LASER?", "LASER?"]
    laser.close()


def test_the_state_is_read_on_connecting(sim):
    sim.on = True
    laser = switch(sim)
    assert laser.query() is True and laser.state is True
    laser.close()


def test_no_reply_is_an_error_naming_the_port(sim):
    laser = switch(sim)
    laser.set(True)
    sim.set_fault("no_reply")
    with pytest.raises(LaserError, match=rf"no answer from the laser on {sim.port} to 'LASER OFF' within 0.3 s"):
        laser.set(False)
    assert laser.state is None  # unknown until read back
    sim.set_fault("none")
    assert laser.query() is True  # reconnected and re-read: the laser is still on


def test_garbage_is_an_error(sim):
    laser = switch(sim)
    sim.set_fault("garbage")
    with pytest.raises(LaserError, match="unexpected answer"):
        laser.set(True)


def test_a_slow_reply_beyond_the_timeout_is_an_error_and_within_it_is_fine(sim):
    sim.set_fault("slow")
    with pytest.raises(LaserError, match="no answer"):
        switch(sim, timeout=0.3).query()
    time.sleep(1.2)  # let the late answer come and go
    patient = switch(sim, timeout=2.0)
    patient.set(True)
    assert patient.state is True


def test_a_vanished_port_is_an_error_then_reconnects(sim):
    laser = switch(sim)
    laser.set(True)
    sim.set_fault("closed")
    with pytest.raises(LaserError, match=f"laser serial port {sim.port} lost|no answer"):
        laser.set(False)
    with pytest.raises(LaserError, match=r"cannot open|no answer|lost"):
        laser.query()  # still gone
    sim.set_fault("none")  # a new pty at the same symlink
    assert laser.query() is True and laser.state is True


def test_refused_command_and_missing_port(sim, tmp_path):
    laser = LaserSwitch(SerialSettings(port=sim.port, timeout=0.3), LaserProtocol(on="BEAM ON"))
    with pytest.raises(LaserError, match="refused 'BEAM ON': ERR unknown command"):
        laser.set(True)
    with pytest.raises(LaserError, match="cannot open the laser's serial port"):
        LaserSwitch(SerialSettings(port=str(tmp_path / "ttyNONE"))).query()
    with pytest.raises(ValueError, match="mode must be one of"):
        LaserSwitch(SerialSettings(port="x", mode="usb"))


def test_rts_and_dtr_modes_drive_the_modem_line():
    """A pty has no modem lines (the ioctl fails), so pyserial's loopback port stands in for the relay board.

    The port opens with its line low: the laser does not flash on at start."""
    for mode in ("rts", "dtr"):
        laser = LaserSwitch(SerialSettings(port="loop://", mode=mode))
        assert laser.query() is False  # just opened
        laser.set(True)
        assert laser.query() is True
        laser.set(False)
        assert laser.query() is False
        laser.close()


def test_modem_line_mode_on_a_pty_is_a_clear_error(sim):
    with pytest.raises(LaserError, match=r"lost: .*Inappropriate ioctl"):
        switch(sim, mode="rts").set(True)
    assert sim.commands == []  # nothing was sent as text


def test_cli_prints_its_port_and_takes_faults_on_the_control_port(tmp_path):
    exe = Path(sys.executable).parent / "cyl-laser-sim"
    proc = subprocess.Popen([exe, "--link", str(tmp_path / "ttyL"), "--state-file", str(tmp_path / "s.json"),
                             "--max-runtime", "60"], stdout=subprocess.PIPE, text=True)
    try:
        info = json.loads(proc.stdout.readline())
        assert info["port"] == str(tmp_path / "ttyL") and info["pty"].startswith("/dev/pts/")
        laser = LaserSwitch(SerialSettings(port=info["port"], timeout=0.5))
        laser.set(True)
        with socket.create_connection(("127.0.0.1", info["control_port"]), timeout=5) as control:
            stream = control.makefile("rw")
            stream.write("fault no_reply\n")
            stream.flush()
            assert stream.readline().strip() == "OK"
            with pytest.raises(LaserError, match="no answer"):
                laser.query()
            stream.write("fault none\nstate\n")
            stream.flush()
            assert stream.readline().strip() == "OK"
            assert json.loads(stream.readline())["on"] is True
        assert laser.query() is True
        laser.close()
        proc.terminate()
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()


def test_a_laser_left_on_too_long_is_switched_off(monkeypatch):
    """The grasp node's laser_max_on_s: the switch knows since when it is on."""
    clock = [100.0]
    monkeypatch.setattr("cyl_locator.robot.laser.time.monotonic", lambda: clock[0])
    laser = LaserSwitch(SerialSettings(port="loop://", mode="rts"))
    laser.set(True)
    clock[0] += 30.0
    assert not laser.off_if_on_longer_than(60.0) and laser.query() is True
    clock[0] += 31.0
    assert laser.off_if_on_longer_than(60.0) and laser.query() is False and laser.on_since is None
    assert not laser.off_if_on_longer_than(60.0)
    laser.close()
