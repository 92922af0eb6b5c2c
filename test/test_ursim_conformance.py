"""cyl-ursim against what a real e-Series controller does: UR's field table, protocol versions, controller time,
registers in use, programs and URScript, the physics a client reads. Our own RTDE probe and ur_rtde."""

import math
import re
import socket
import struct
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from ros_processes import Client, spawn, stop
from rtde_probe import Probe
from std_srvs.srv import Trigger
from test_ursim import WATCHDOG_HZ, Sim, dashboard_replies

from cyl_locator.robot.ur_client import URClient, URError
from cyl_locator.sim.ursim.arm_motion import RUNTIME_PAUSED
from cyl_locator.sim.ursim.programs import EXAMPLE_PROGRAMS

UR_RECORD = Path(__file__).parent / "data" / "ur_record_configuration.xml"


def ur_fields() -> dict[str, list[tuple[str, str]]]:
    """UR's record_configuration.xml, commented-out fields included: recipe key -> [(name, type)]."""
    text = re.sub(r"<!--|-->", "", UR_RECORD.read_text().split("<rtde_config>", 1)[1])
    root = ET.fromstring("<rtde_config>" + text)
    return {r.get("key"): [(f.get("name"), f.get("type")) for f in r] for r in root}


def dashboard(sim: Sim, *commands: str) -> list[str]:
    return dashboard_replies(sim.host, sim.ports["dashboard"], *commands)


def send_script(sim: Sim, text: str, port: str = "script_30002") -> None:
    with socket.create_connection((sim.host, sim.ports[port]), timeout=5) as conn:
        conn.sendall(text.encode())
        time.sleep(0.2)


def wait_for(predicate, timeout: float = 10.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)
    return value


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path, "--robot-mode", "running", "--programs", str(EXAMPLE_PROGRAMS))
    yield s
    s.close()


def test_every_field_of_urs_record_configuration_has_urs_type(sim):
    fields = ur_fields()
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        for key, direction in (("out", "output"), ("in", "input")):
            names = [n for n, _ in fields[key]]
            if direction == "output":
                recipe, types = probe.setup_outputs(names, 125.0)
            else:
                recipe, types = probe.setup_inputs(names)
            assert recipe == 1 and types == [t for _, t in fields[key]], direction
        assert len(fields["out"]) == 393 and len(fields["in"]) == 175
        # what a real controller does not have: single bit registers below 64, registers above 47, typos
        for name in ("output_bit_register_0", "output_bit_register_63", "output_int_register_48", "tcp_pose"):
            assert probe.setup_outputs(["timestamp", name])[1] == ["DOUBLE", "NOT_FOUND"]
            assert probe.setup_outputs(["timestamp", name])[0] == 0
        assert probe.setup_inputs(["input_bit_register_12"]) == (0, ["NOT_FOUND"])
        assert probe.setup_inputs(["output_int_register_0"]) == (0, ["NOT_FOUND"])  # outputs are not writable
    finally:
        probe.close()


def test_protocol_versions_and_version_1_framing(sim):
    probe = Probe(sim.host)
    try:
        assert not probe.version(0) and not probe.version(3)
        assert probe.version(1)
        recipe, types = probe.setup_outputs(["timestamp", "actual_q", "runtime_state"])
        assert recipe is None and types == ["DOUBLE", "VECTOR6D", "UINT32"]
        assert probe.start()
        stamps = [probe.package()["timestamp"] for _ in range(30)]
        steps = np.round(np.diff(stamps) / 0.002, 6)
        # version 1 streams at 125 Hz: every step on its grid (a busy machine may skip a package, never more often)
        assert np.all(steps % 4.0 == 0) and np.all(steps > 0) and 4.0 in steps, steps
        assert probe.pause()
    finally:
        probe.close()


@pytest.mark.parametrize("frequency", [0.0, -1.0, math.nan, math.inf, 500.5, 1e6])
def test_a_frequency_outside_0_to_500_hz_is_refused(sim, frequency):
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        recipe, types = probe.setup_outputs(["timestamp"], frequency)
        assert recipe == 0 and types == ["DOUBLE"]
        assert not probe.start()
        probe.sock.settimeout(0.3)
        with pytest.raises(TimeoutError):
            probe.receive(b"U")
    finally:
        probe.close()


@pytest.mark.parametrize("frequency", [500.0, 125.0])
def test_controller_time_rises_on_the_2_ms_grid_through_a_stall(sim, frequency):
    """A stalled real-time loop (0.3 s) catches up 100 ms of ticks: the stream skips, never repeats."""
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(["timestamp", "actual_q"], frequency)
        assert probe.start()
        stamps = [probe.package()["timestamp"] for _ in range(int(0.5 * frequency))]
        assert sim.send(cmd="fault", name="stall_clock", seconds=0.3)["ok"]
        stamps += [probe.package()["timestamp"] for _ in range(int(0.5 * frequency))]
    finally:
        probe.close()
    ticks = np.diff(stamps) / 0.002
    step = 500.0 / frequency
    assert np.all(ticks > 0), "a timestamp repeated or went back"
    assert np.allclose(ticks / step, np.round(ticks / step), atol=1e-6), "off the frequency's grid"
    # The catch-up's 50 ticks were skipped, not sent late; an uncapped catch-up would jump the whole stall's
    # 150 ticks. A busy machine may add a few scheduling delays of its own, so the bound leaves room for them.
    assert 45 <= ticks.max() <= 100
    assert np.isclose(ticks, step).any()  # it streams at its frequency (how steadily under load: bench/ursim_clock.py)


def test_an_input_field_in_use_is_in_use_for_every_other_connection(sim):
    first, second = Probe(sim.host), Probe(sim.host)
    try:
        assert first.version(2) and second.version(2)
        assert first.setup_inputs(["input_int_register_30", "input_double_register_30"]) == (1, ["INT32", "DOUBLE"])
        assert first.setup_inputs(["input_int_register_30"]) == (2, ["INT32"])  # its own: fine
        assert second.setup_inputs(["input_double_register_31", "input_int_register_30"]) == (
            0, ["DOUBLE", "IN_USE"])
        assert second.setup_inputs(["standard_digital_output_mask", "standard_digital_output"]) == (
            1, ["UINT8", "UINT8"])
        assert first.setup_inputs(["standard_digital_output"])[1] == ["IN_USE"]
        first.close()
        wait_for(lambda: second.setup_inputs(["input_int_register_30"])[0] == 2, what="the release on close")
    finally:
        first.close()
        second.close()


@pytest.mark.parametrize("fieldbus", ["ethernetip", "modbus"])
def test_a_fieldbus_adapter_holds_the_lower_registers(tmp_path, fieldbus):
    sim = Sim(tmp_path, "--robot-mode", "running", "--fieldbus", fieldbus)
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        assert probe.setup_inputs(["input_int_register_0"]) == (0, ["IN_USE"])
        assert probe.setup_inputs(["input_double_register_23"]) == (0, ["IN_USE"])
        assert probe.setup_inputs(["input_int_register_24", "input_double_register_47"]) == (1, ["INT32", "DOUBLE"])
        io = probe.setup_inputs(["standard_digital_output_mask", "standard_digital_output"])
        assert io == ((0, ["IN_USE", "IN_USE"]) if fieldbus == "ethernetip" else (2, ["UINT8", "UINT8"]))
    finally:
        probe.close()
        sim.close()


def test_the_grasp_nodes_client_names_the_fix_and_the_upper_range_works(tmp_path):
    sim = Sim(tmp_path, "--robot-mode", "running", "--fieldbus", "modbus")
    try:
        client = URClient(sim.host, timeout=10.0, watchdog_hz=WATCHDOG_HZ)
        with pytest.raises(URError, match="disable the fieldbus adapter or move to the upper register range "
                                          r"\(grasp node parameter rtde_upper_range_registers: true\)"):
            client.connect()
        client.kill()
        client = URClient(sim.host, timeout=10.0, upper_range_registers=True, watchdog_hz=WATCHDOG_HZ)
        client.connect()
        try:
            pose = client.state().tcp_pose
            assert client.control("moveL", [pose[0] + 0.02, *pose[1:]], 0.25, 1.2, timeout=20.0) is True
            time.sleep(0.02)
            assert abs(client.state().tcp_pose[0] - pose[0] - 0.02) < 1e-6
            assert client.io("setStandardDigitalOut", 2, True) is True
            wait_for(lambda: client.state().digital_out[2], what="digital output 2")
        finally:
            client.close()
    finally:
        sim.close()


def test_the_grasp_node_reports_registers_in_use_with_the_fix(tmp_path):
    sim = Sim(tmp_path, "--robot-mode", "running", "--fieldbus", "profinet")
    grasp = spawn("grasp", "/fieldbus", f"robot_host:={sim.host}", "motion_enabled:=true", log=tmp_path / "grasp.log",
                  params_file=Path(__file__).parents[1] / "config" / "grasp.yaml", name="grasp")
    client = Client("fieldbus_test_client")
    try:
        reply = client.call(Trigger, "/fieldbus/grasp/pick", Trigger.Request(), timeout=60.0)
        assert not reply.success
        assert "disable the fieldbus adapter or move to the upper register range" in reply.message
        assert sim.send(cmd="state")["runtime_state"] == 1  # nothing started on the robot
    finally:
        client.close()
        stop(grasp)
        sim.close()


def until(probe: Probe, predicate, timeout: float = 10.0) -> dict:
    """The first output package for which predicate(package) holds."""
    deadline = time.monotonic() + timeout
    while not predicate(state := probe.package()):
        assert time.monotonic() < deadline, "timed out waiting for a package"
    return state


def test_what_an_idle_and_a_moving_arm_report(sim):
    names = ["timestamp", "actual_tool_accelerometer", "actual_TCP_force", "actual_current", "target_current",
             "target_q", "actual_q", "joint_mode", "actual_robot_voltage", "actual_main_voltage", "speed_scaling",
             "runtime_state", "script_control_line", "output_int_register_0", "robot_mode", "payload"]
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(names)
        assert probe.start()
        rest = [probe.package() for _ in range(200)]
        accel = np.array([s["actual_tool_accelerometer"] for s in rest])
        assert np.allclose(np.linalg.norm(accel, axis=1), 9.81, atol=1e-6)  # gravity, at rest
        force = np.array([s["actual_TCP_force"] for s in rest])[:, :3]
        assert np.all(np.abs(force.mean(axis=0)) < 0.3) and 0.3 < force.std() < 2.0  # zero ± sensor noise
        current = np.array([s["target_current"] for s in rest])
        assert abs(current[:, 0]).max() < 0.05 and 0.5 < abs(current[0, 1]) < 10 and abs(current[0, 2]) > 0.1
        assert rest[0]["joint_mode"] == [253] * 6 and 47 < rest[0]["actual_robot_voltage"] < 49
        # a program moves the arm: target_q leads actual_q, the script line is reported
        send_script(sim, "def move_down():\n  pose = get_actual_tcp_pose()\n  pose[2] = pose[2] - 0.1\n"
                         "  movel(pose, a=1.2, v=0.1)\n  write_output_integer_register(0, 7)\nend\n")
        moving = [probe.package() for _ in range(300)]
        lead = [np.max(np.abs(np.subtract(s["target_q"], s["actual_q"]))) for s in moving]
        assert max(lead) > 1e-4 and 4 in {s["script_control_line"] for s in moving}  # the movel line
        until(probe, lambda s: s["output_int_register_0"] == 7)
        assert until(probe, lambda s: s["runtime_state"] == 1)["script_control_line"] == 0
        dashboard(sim, "power off")
        off = until(probe, lambda s: s["robot_mode"] == 3)
        assert off["joint_mode"] == [239] * 6 and off["actual_robot_voltage"] == 0.0
        assert 47 < off["actual_main_voltage"] < 49 and off["actual_current"] == [0.0] * 6
    finally:
        probe.close()


def bracket(probe: Probe, value: int, timeout: float = 10.0) -> tuple[float, float]:
    """Controller times of the last package before output_int_register_1 became ``value`` and the first with it
    (a loaded stream skips packages: the change happened in between)."""
    deadline, before = time.monotonic() + timeout, -math.inf
    while (state := probe.package())["output_int_register_1"] != value:
        assert time.monotonic() < deadline, f"timed out waiting for register 1 = {value}"
        before = state["timestamp"]
    return before, state["timestamp"]


def test_the_speed_slider_scales_motion(sim):
    durations = {}  # fraction -> (shortest, longest) duration the packages allow
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(["timestamp", "output_int_register_1", "target_speed_fraction", "speed_scaling"])
        slider, _ = probe.setup_inputs(["speed_slider_mask", "speed_slider_fraction"])
        assert probe.start()
        for fraction in (1.0, 0.5):
            probe.write(slider, ["UINT32", "DOUBLE"], [1, fraction])
            until(probe, lambda s, f=fraction: s["target_speed_fraction"] == f)
            send_script(sim, "def slide():\n  write_output_integer_register(1, 1)\n  pose = get_actual_tcp_pose()\n"
                             "  pose[1] = pose[1] + 0.05\n  movel(pose, a=1.0, v=0.1)\n"
                             "  write_output_integer_register(1, 2)\nend\n", "script_30003")
            (start_before, start), (end_before, end) = bracket(probe, 1), bracket(probe, 2)
            durations[fraction] = (end_before - start, end - start_before)
        (short_full, long_full), (short_half, long_half) = durations[1.0], durations[0.5]
        assert short_half <= 1.05 * 2 * long_full and long_half >= 0.95 * 2 * short_full  # 2x, within 5 %
        assert long_full - short_full < 0.15 and long_half - short_half < 0.15
    finally:
        probe.close()


def test_urs_control_loop_program_loaded_and_played_through_the_dashboard(sim):
    """The handshake of UR's example_control_loop.py against the URScript port of its rtde_control_loop.urp.

    The program's 1 Hz watchdog pauses it when this client, like UR's, kicks only after each package it
    receives and goes silent for a second: on a busy machine that is this process starved, not the
    controller wrong. Such a pause is played on, but only after a silence of over a second on this side
    (from before one kick's write to after the next's: a stall between a write and its timestamp counts).
    """
    setpoints = ([-0.12, -0.43, 0.14, 0, 3.11, 0.04], [-0.12, -0.51, 0.21, 0, 3.11, 0.04])
    assert dashboard(sim, "load rtde_control_loop.script", "get loaded program", "programState",
                     "isProgramSaved") == [
        "Loading program: /programs/rtde_control_loop.script",
        "Loaded program: /programs/rtde_control_loop.script",
        "STOPPED rtde_control_loop.script", "true rtde_control_loop.script"]
    assert dashboard(sim, "play", "programState", "running") == [
        "Starting program", "PLAYING rtde_control_loop.script", "Program running: true"]
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(["target_q", "target_qd", "output_int_register_0", "actual_TCP_pose", "runtime_state"],
                            125.0)
        setp, _ = probe.setup_inputs([f"input_double_register_{i}" for i in range(6)])
        watchdog, _ = probe.setup_inputs(["input_int_register_0"])
        assert probe.start()
        moved, pending, deadline = 0, None, time.monotonic() + 120  # a starved simulator's clock runs slow
        kicked, silence, replayed, replaying = time.monotonic(), 0.0, [], False
        while moved < 3 and time.monotonic() < deadline:
            state = probe.package()
            paused = state["runtime_state"] == RUNTIME_PAUSED
            if paused and not replaying:
                messages = sim.send(cmd="state")["messages"]
                assert silence > 1.0, f"paused while kicked every {silence:.2f} s at most: {messages}"
                replayed.append(round(silence, 2))
                assert dashboard(sim, "play") == ["Starting program"]
            replaying = paused and (replaying or bool(replayed))  # the packages sent before the play took effect
            silence = 0.0 if replaying else silence
            before = time.monotonic()  # this iteration's kick is sent between before and after
            if pending is None and state["output_int_register_0"] == 1:
                pending = setpoints[moved % 2]
                probe.write(setp, ["DOUBLE"] * 6, pending)
                probe.write(watchdog, ["INT32"], [1])
            elif pending is not None and state["output_int_register_0"] == 0:
                assert np.allclose(state["actual_TCP_pose"][:3], pending[:3], atol=1e-4)
                moved, pending = moved + 1, None
                probe.write(watchdog, ["INT32"], [0])
            else:
                probe.write(watchdog, ["INT32"], [int(pending is not None)])
            # the longest time between two kicks, at most: a stall of this process either side of a write counts
            silence, kicked = max(silence, time.monotonic() - kicked), before
        assert moved == 3, (moved, replayed, sim.send(cmd="state")["messages"])
        assert dashboard(sim, "pause", "programState", "play", "stop", "programState") == [
            "Pausing program", "PAUSED rtde_control_loop.script", "Starting program", "Stopped",
            "STOPPED rtde_control_loop.script"]
    finally:
        probe.close()


def test_the_rtde_watchdog_pauses_the_program(sim):
    dashboard(sim, "load rtde_control_loop.script", "play")
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        watchdog, _ = probe.setup_inputs(["input_int_register_0"])
        time.sleep(0.1)  # the program has set its watchdog
        probe.write(watchdog, ["INT32"], [0])  # the first update arms it; then silence
        time.sleep(0.5)
        assert dashboard(sim, "programState") == ["PLAYING rtde_control_loop.script"]
        wait_for(lambda: dashboard(sim, "programState") == ["PAUSED rtde_control_loop.script"], timeout=3.0)
        assert any("RTDE watchdog: input_int_register_0" in m for m in sim.send(cmd="state")["messages"])
    finally:
        probe.close()


def test_programs_that_cannot_load_or_run(sim, tmp_path):
    assert dashboard(sim, "load missing.script", "load ../../etc/passwd", "get loaded program", "play") == [
        "File not found: /programs/missing.script", "File not found: /programs/../../etc/passwd",
        "No program loaded", "Failed to execute: play"]
    # a script with an unknown function never starts; one with a runtime fault stops with the controller's error
    send_script(sim, "def bad():\n  textmsg(\"before\")\n  launch_rockets(3)\nend\n")
    send_script(sim, "def faulty():\n  textmsg(\"before\")\n  x = 1 / 0\n  textmsg(\"after\")\nend\n")
    wait_for(lambda: any("faulty: Runtime error" in m for m in sim.send(cmd="state")["messages"]), what="the fault")
    text = "\n".join(sim.send(cmd="state")["messages"])
    assert "script rejected: Compile error: line 3" in text and "launch_rockets" in text
    assert "textmsg: before" in text and "faulty: Runtime error: line 3" in text and "after" not in text
    assert sim.send(cmd="state")["runtime_state"] == 1


def test_a_script_sets_outputs_and_registers_a_client_reads(sim):
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(["actual_digital_output_bits", "output_int_register_5", "output_double_register_6",
                             "output_bit_register_70", "output_bit_registers0_to_31"])
        assert probe.start()
        send_script(sim, "set_standard_digital_out(4, True)\nwrite_output_integer_register(5, -42)\n"
                         "write_output_float_register(6, 2.5)\nwrite_output_boolean_register(70, True)\n"
                         "write_output_boolean_register(3, True)\n", "script_30001")
        state = until(probe, lambda s: s["output_int_register_5"] == -42)
        assert state["actual_digital_output_bits"] & (1 << 4) and state["output_double_register_6"] == 2.5
        assert state["output_bit_register_70"] is True and state["output_bit_registers0_to_31"] == 1 << 3
    finally:
        probe.close()


def test_a_recipe_package_is_exactly_the_types_size(sim):
    probe = Probe(sim.host)
    try:
        assert probe.version(2)
        probe.setup_outputs(["timestamp", "joint_mode", "actual_digital_output_bits", "output_bit_register_64"])
        assert probe.start()
        payload = probe.receive(b"U")
        assert len(payload) == 1 + 8 + 24 + 8 + 1 and payload[0] == 1
        assert struct.unpack(">6i", payload[9:33]) == (253,) * 6
    finally:
        probe.close()
