"""Every RTDE output field of the simulated controller, with the values a real idle or moving UR5e reports.

``target_*`` is the planned trajectory; ``actual_*`` follows it ``LAG_TICKS`` behind, as a real joint
controller's tracking lag. Torques and currents come from :mod:`dynamics`; the force/torque sensor, the
currents and the controller's execution time carry noise of a real arm's size. Fields the simulation has
nothing behind (Euromap67, encoders, inputs with nothing wired) read what an unwired controller reads; a grip
sensor (``cyl-ursim --grip-sensor``) shows on its input.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cyl_locator.robot.poses import to_pose_vector
from cyl_locator.sim.ursim import dynamics
from cyl_locator.sim.ursim.arm_motion import ROBOT_MODE, RUNTIME_PLAYING
from cyl_locator.sim.ursim.rtde_types import BIT_WORDS, register
from cyl_locator.sim.ursim.urscript import TICK_S

if TYPE_CHECKING:
    from cyl_locator.sim.ursim.controller import Controller

LAG_TICKS = 2  # actual_q follows target_q by 4 ms
FORCE_NOISE = (0.8, 0.03)  # N, Nm (1 sigma) of the TCP force at rest
CURRENT_NOISE = 0.02  # A
JOINT_MODE = {ROBOT_MODE[mode]: code for mode, code in (("power_off", 239), ("booting", 247), ("power_on", 246),
                                                          ("idle", 255), ("backdrive", 238), ("running", 253))}
FT_OFFSET = np.array([1.9, -0.7, 3.4, 0.021, -0.012, 0.004])  # raw sensor bias (N, Nm)
PAYLOAD_INERTIA = [0.002, 0.002, 0.001, 0.0, 0.0, 0.0]  # kg·m² (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)
TEMPERATURES = [31.2, 33.5, 32.8, 35.1, 34.6, 33.9]  # °C


def _jacobian(frames: list[np.ndarray], point: np.ndarray) -> np.ndarray:
    """Geometric 6 x n Jacobian of ``point`` (base) on link n: linear rows, then angular."""
    parents = np.array([np.eye(4), *frames[:-1]])
    z, o = parents[:, :3, 2], parents[:, :3, 3]
    return np.vstack([dynamics.cross(z, point - o).T, z.T])


def _speed(frames: list[np.ndarray], point: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Twist (m/s, rad/s in base) of ``point`` on link len(frames) at joint speeds qd; zero at rest."""
    if not qd.any():
        return np.zeros(6)
    return _jacobian(frames, point) @ qd[:len(frames)]


def outputs(c: Controller) -> Snapshot:
    """Every output field name -> value (as RTDE packs it) for the controller's current tick."""
    arm, model, rng = c.arm, c.arm.arm, c.rng
    mode = arm.robot_mode
    powered = c.powered()
    braked = mode != ROBOT_MODE["running"]
    q, qd, qdd = arm.q.copy(), arm.qd.copy(), arm.qdd.copy()
    q_act, qd_act = c.history[0]
    frames_t = model.frames(q)
    frames_a = frames_t if np.array_equal(q, q_act) else model.frames(q_act)  # equal at rest
    tcp_t, tcp_a = frames_t[-1] @ model.tool0_T_tcp, frames_a[-1] @ model.tool0_T_tcp
    pose_t = to_pose_vector(tcp_t)
    pose_a = pose_t if frames_a is frames_t else to_pose_vector(tcp_a)
    speed_t, speed_a = _speed(frames_t, tcp_t[:3, 3], qd), _speed(frames_a, tcp_a[:3, 3], qd_act)
    payload_kg, payload_cog = c.payload()
    torque = np.zeros(6) if braked else dynamics.joint_torques(frames_t, qd, qdd, payload_kg, payload_cog)
    current_t = dynamics.currents(torque)
    noise = rng.normal(0.0, CURRENT_NOISE, 6) if powered else np.zeros(6)
    current_a = current_t + noise
    force = np.concatenate([rng.normal(0.0, FORCE_NOISE[0], 3), rng.normal(0.0, FORCE_NOISE[1], 3)])
    force = force if powered else np.zeros(6)
    tool_R = frames_a[-1][:3, :3]
    payload_weight = tool_R.T @ (payload_kg * dynamics.GRAVITY)
    raw = FT_OFFSET + np.concatenate([payload_weight, dynamics.cross(payload_cog, payload_weight)]) + force
    accel = dynamics.accelerometer(tool_R, _speed(frames_a, tcp_a[:3, 3], qdd)[:3])
    joint_mode = JOINT_MODE.get(mode, 239)  # robot mode -> joint mode code
    elbow = frames_a[1][:3, 3]  # the elbow joint's origin: links 1 and 2 only
    deviation = float(np.max(np.abs(q - q_act)))
    playing = c.runtime_state == RUNTIME_PLAYING
    speed_scaling = c.speed_fraction if playing else 0.0
    digital = c.digital_out
    standard_in, tool_in = c.analog_inputs("standard"), c.analog_inputs("tool")
    values = {
        "timestamp": c.ticks * TICK_S,
        "target_q": list(q), "target_qd": list(qd), "target_qdd": list(qdd),
        "target_current": list(current_t), "target_moment": list(torque),
        "actual_q": list(q_act), "actual_qd": list(qd_act), "actual_current": list(current_a),
        "actual_current_window": list(np.abs(current_t) * 0.25 + 1.0) if powered else [0.0] * 6,
        "actual_current_as_torque": list(current_a * dynamics.TORQUE_PER_AMP),
        "joint_control_output": list(current_a),
        "actual_TCP_pose": list(pose_a), "actual_TCP_speed": list(speed_a),
        "actual_TCP_force": list(force), "target_TCP_pose": list(pose_t),
        "target_TCP_speed": list(speed_t),
        "actual_digital_input_bits": c.digital_input_bits(), "joint_temperatures": TEMPERATURES,
        "actual_execution_time": float(0.32 + abs(rng.normal(0.0, 0.04))),
        "robot_mode": mode, "joint_mode": [joint_mode] * 6, "safety_mode": arm.safety_mode,
        "safety_status": arm.safety_mode, "actual_tool_accelerometer": list(accel),
        "speed_scaling": speed_scaling, "target_speed_fraction": c.speed_fraction,
        "actual_momentum": float((payload_kg + 2.0) * np.linalg.norm(speed_a[:3])),
        "actual_main_voltage": float(48.1 + rng.normal(0.0, 0.02)),
        "actual_robot_voltage": float(47.9 + rng.normal(0.0, 0.02)) if powered else 0.0,
        "actual_robot_current": float(0.35 + 0.12 * np.abs(current_a).sum()) if powered else 0.0,
        "actual_joint_voltage": [47.8] * 6 if powered else [0.0] * 6,
        "actual_digital_output_bits": digital, "runtime_state": c.runtime_state,
        "elbow_position": list(elbow), "elbow_velocity": list(_speed(frames_a[:2], elbow, qd_act)[:3]),
        "robot_status_bits": c.robot_status_bits(), "safety_status_bits": c.safety_status_bits(),
        "analog_io_types": c.analog_types << 2,
        "standard_analog_input0": standard_in[0], "standard_analog_input1": standard_in[1],
        "standard_analog_output0": c.analog_out[0], "standard_analog_output1": c.analog_out[1],
        "io_current": 0.03 + 0.11 * bin(digital & 0xFFFF).count("1"),
        "euromap67_input_bits": 0, "euromap67_output_bits": 0, "euromap67_24V_voltage": 0.0,
        "euromap67_24V_current": 0.0,
        "tool_mode": joint_mode, "tool_analog_input_types": 0,
        "tool_analog_input0": tool_in[0], "tool_analog_input1": tool_in[1],
        "tool_output_voltage": 0, "tool_output_current": 0.0, "tool_temperature": 32.4 if powered else 24.0,
        "tcp_force_scalar": float(np.linalg.norm(force[:3])),
        "tool_output_mode": 0, "tool_digital_output0_mode": 1, "tool_digital_output1_mode": 1,
        "actual_configurable_digital_input_bits": 0, "actual_configurable_digital_output_bits": (digital >> 8) & 0xFF,
        "encoder0_raw": 0, "encoder1_raw": 0,
        "payload": payload_kg, "payload_cog": list(payload_cog), "payload_inertia": PAYLOAD_INERTIA,
        "script_control_line": c.script_line(), "ft_raw_wrench": list(raw),
        "joint_position_deviation_ratio": min(1.0, deviation / 0.05 + 0.002) if powered else 0.0,
        "collision_detection_ratio": float(min(1.0, np.abs(noise).max() / 0.5)) if powered else 0.0,
        "time_scale_source": 0,
        "tcp_offset": c.tcp_offset(),
    }
    return Snapshot(values, {k: list(v) if isinstance(v, list) else v for k, v in c.registers.items()})


class Snapshot(dict):
    """Output fields by name; the registers (a frozen copy) are looked up only when a recipe names them."""

    def __init__(self, values: dict, registers: dict) -> None:
        super().__init__(values)
        self.registers = registers

    def __missing__(self, name: str) -> float | int | bool:
        reg = register(name)
        direction, _, rest = name.partition("_")
        if reg is not None:
            direction, kind, index = reg
            if kind == "bit":
                return bool(self.registers[f"{direction}_bits"] >> index & 1)
            return self.registers[f"{direction}_{kind}"][index]
        if rest in BIT_WORDS and direction in ("input", "output"):
            return self.registers[f"{direction}_bits"] >> BIT_WORDS[rest] & 0xFFFFFFFF
        raise KeyError(name)

