"""cyl-ursim: a Universal Robots controller simulator for the unmodified ur_rtde client."""

import argparse
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

from cyl_locator.calibration import CalibrationError
from cyl_locator.cli.arguments import JsonArgumentParser
from cyl_locator.parts import load_parts
from cyl_locator.robot.grip_sensor import INPUTS
from cyl_locator.sim.cell_truth import load_truth
from cyl_locator.sim.ursim.arm_motion import ROBOT_MODE
from cyl_locator.sim.ursim.controller import SENSOR_EMPTY_V, SENSOR_HOLDING_V, SENSOR_OPEN_V, Controller
from cyl_locator.sim.ursim.servers import FIELDBUS, URSim


def grip_sensor(text: str) -> tuple[str, int]:
    """``KIND:N`` of --grip-sensor as (kind, input number)."""
    kind, _, number = text.partition(":")
    if kind not in INPUTS or not number.isdigit() or int(number) >= INPUTS[kind]:
        raise argparse.ArgumentTypeError(f"{text!r} is not KIND:N with KIND one of {', '.join(INPUTS)} and N one "
                                         "of its inputs")
    return kind, int(number)


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-ursim``."""
    parser = JsonArgumentParser(
        prog="cyl-ursim",
        description="Simulated UR5e (e-Series) controller: RTDE (30004, protocol 1 and 2, the e-Series field "
        "table), dashboard (29999, with programs from --programs) and script ports (30001-30003: ur_rtde's "
        "control script emulated, other URScript interpreted), a UR5e moving at the commanded speeds scaled by "
        "the speed slider, a gripper on digital output 0 (its part sensor on an input with --grip-sensor) and a part "
        "to grasp. Starts at the home pose "
        "q = [0, -90, 90, -90, -90, 0] deg. Prints one JSON line with the ports. Control port (JSON lines): "
        "{\"cmd\": \"state\"}, {\"cmd\": \"set_part\", \"name\": N, "
        "\"face_pose\": [x, y, z, rx, ry, rz]}, {\"cmd\": \"set_board\", \"board\": {\"pose\": [...], \"cols\": 9, "
        "\"rows\": 6, \"square\": 0.03} or null}, {\"cmd\": \"fault\", \"name\": protective_stop | emergency_stop | "
        "program_stopped | drop_connections | freeze_stream (\"seconds\") | stall_clock (\"seconds\") | "
        "refuse_connections (\"on\") | slip (\"when\": now | lift: the held part drops now or once the TCP "
        "rises)}, "
        "{\"cmd\": \"clear\"}.",
    )
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1; any 127.x.y.z keeps several apart)")
    parser.add_argument("--rtde-port", type=int, default=30004)
    parser.add_argument("--dashboard-port", type=int, default=29999)
    parser.add_argument("--script-ports", type=int, nargs="*", default=[30001, 30002, 30003])
    parser.add_argument("--control-port", type=int, default=0, help="fault/world control port (0: any free)")
    parser.add_argument("--version", default="5.15.0.0", help="controller (PolyScope) version a.b.c.d")
    parser.add_argument("--robot-mode", choices=sorted(ROBOT_MODE), default="power_off",
                        help="robot mode at start (default power_off: power on and release the brakes)")
    parser.add_argument("--local-control", action="store_true",
                        help="the teach pendant in local control (the dashboard's 'is in remote control' is false)")
    parser.add_argument("--tcp", type=float, nargs=6, metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                        default=[0.0, 0.0, 0.15, 0.0, 0.0, 0.0], help="TCP on the flange (m, rad; default 0.15 m)")
    parser.add_argument("--world-file", type=Path, help="write the world state (part, gripper, arm) here as JSON")
    parser.add_argument("--part", help="a part of the part table (config/parts.yaml) on the table at start, its "
                        "face at --part-pose (default: none until the control port's set_part)")
    parser.add_argument("--part-pose", type=float, nargs=6, metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                        help="the part's face in base (pose vector: m, rad; its z axis the outward normal)")
    parser.add_argument("--cell-truth", type=Path,
                        help="a simulated cell's truth (cell_truth.json): the arm really moves with its kinematics "
                        "and repeatability while the controller reports its calibrated ones (default: exact arm)")
    parser.add_argument("--unlock-delay", type=float, default=5.0,
                        help="seconds after a protective stop before it may be unlocked (real robots: 5)")
    parser.add_argument("--fieldbus", choices=sorted(FIELDBUS),
                        help="a fieldbus adapter is enabled: it holds the lower input registers (int and double "
                        "0-23, bits 0-63), which RTDE clients then get as IN_USE")
    parser.add_argument("--programs", type=Path,
                        help="the controller's programs folder: URScript files the dashboard can load and play")
    parser.add_argument("--grip-sensor", type=grip_sensor, metavar="KIND:N",
                        help="wire the gripper's part sensor to an input: standard_digital_input:0-7 or "
                        "tool_digital_input:0-1 (high while holding a part), standard_analog_input:0-1 or "
                        f"tool_analog_input:0-1 ({SENSOR_OPEN_V:g} V open, {SENSOR_EMPTY_V:g} V closed on nothing, "
                        f"{SENSOR_HOLDING_V:g} V on a part); default: nothing wired")
    parser.add_argument("--max-runtime", type=float, default=1200.0,
                        help="exit by itself after this many seconds (default 1200)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-ursim``."""
    args = build_parser().parse_args(argv)
    try:
        version = tuple(int(x) for x in args.version.split("."))
        if len(version) != 4:
            raise ValueError
    except ValueError:
        print(f"cyl-ursim: --version must be a.b.c.d, got {args.version!r}", file=sys.stderr)
        return 2
    if (args.part is None) != (args.part_pose is None):
        print("cyl-ursim: --part and --part-pose go together", file=sys.stderr)
        return 2
    if args.part is not None:
        try:
            names = load_parts()
        except (OSError, ValueError) as err:
            print(f"cyl-ursim: --part: {err}", file=sys.stderr)
            return 2
        if args.part not in names or not all(math.isfinite(v) for v in args.part_pose):
            print(f"cyl-ursim: --part {args.part} at {args.part_pose}: needs one of {', '.join(names)} and six "
                  "finite numbers", file=sys.stderr)
            return 2
    truth = None
    if args.cell_truth is not None:
        try:
            truth = load_truth(args.cell_truth)
        except (OSError, ValueError, CalibrationError) as err:
            print(f"cyl-ursim: --cell-truth: {err}", file=sys.stderr)
            return 2
    if args.programs is not None and not args.programs.is_dir():
        print(f"cyl-ursim: --programs: {args.programs} is not a folder", file=sys.stderr)
        return 2
    controller = Controller(version=version, robot_mode=args.robot_mode, tcp=args.tcp, world_file=args.world_file,
                            unlock_delay_s=args.unlock_delay, truth=truth)
    controller.remote_control = not args.local_control
    controller.gripper.sensor = args.grip_sensor
    if args.part is not None:
        controller.set_part(args.part, args.part_pose)
    try:
        sim = URSim(controller, args.host, args.rtde_port, args.dashboard_port, tuple(args.script_ports),
                    args.control_port, args.fieldbus, args.programs)
    except OSError as err:
        print(f"cyl-ursim: cannot listen on {args.host}: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    print(json.dumps({"host": args.host, **sim.ports}), flush=True)
    deadline = time.monotonic() + args.max_runtime
    while not stop.is_set() and time.monotonic() < deadline:
        stop.wait(0.2)
    sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
