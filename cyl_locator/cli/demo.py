"""cyl-demo: calibrate a simulated cell the engineer's way, then pick parts with only those calibrations.

The cell (cyl-ursim, cyl-laser-sim, camera_driver, locator, grasp) deviates from every nominal file by a
seeded, hidden amount (``sim.cell_truth``). The demo first runs ``cyl-calibrate collect``, ``stereo`` and
``handeye`` on it, then picks with the files they wrote; the part's face height comes from the part table.
With ``--far`` the recognizer runs too, and parts placed out of the laser's reach are found coarse to fine.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from cyl_locator.calibration import load_rig
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.cli.arguments import JsonArgumentParser
from cyl_locator.parts import load_parts
from cyl_locator.robot.poses import from_pose_vector, rotation_vector
from cyl_locator.sim.cell_calibration import CellCalibration, calibrate_cell
from cyl_locator.sim.cell_truth import CellTruth, draw, handeye_error, save_truth, stereo_error
from cyl_locator.sim.grasp_budget import split

BUDGET_KEYS = ("measurement_error_mm", "calibration_error_mm", "execution_error_mm")
TABLE_XY = (-0.45, -0.25)  # where parts are expected on the table (base, m); the table's nominal height is 0


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-demo``."""
    parser = JsonArgumentParser(
        prog="cyl-demo",
        description="Start a simulated cell whose rig, camera mount and arm differ from the nominal files, "
        "calibrate it with cyl-calibrate (collect, stereo, handeye), pick parts placed at random inside the "
        "detection range with those calibrations, print a table (true vs measured face pose, grasp error, cycle "
        "time), write a report with the error budget and plots, stop everything.")
    parser.add_argument("--cycles", type=int, default=10, help="pick cycles (default 10)")
    parser.add_argument("--out", type=Path, default=Path("demo_output/cell"), help="report folder")
    parser.add_argument("--seed", type=int, default=1, help="random placements seed")
    parser.add_argument("--cell-seed", type=int, default=1,
                        help="which simulated cell: seeds its deviations from the nominal files (default 1)")
    parser.add_argument("--views", type=int, default=20, help="calibration board views (default 20)")
    parser.add_argument("--max-offset", type=float, default=0.025, help="placement offset per axis (m)")
    parser.add_argument("--max-tilt", type=float, default=3.0, help="placement tilt (deg)")
    parser.add_argument("--far", type=int, default=0, help="of the cycles, the last N place the part 50-80 mm off "
                        "nominal, out of the laser's reach: found coarse to fine with the recognizer (default 0)")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID") or 64),
                        help="ROS_DOMAIN_ID of the cell's processes (default: $ROS_DOMAIN_ID or 64)")
    parser.add_argument("--robot-host", default="127.0.0.3", help="loopback address of the simulated robot")
    return parser


def placement(rng: np.random.Generator, height: float, max_offset: float, max_tilt_deg: float,
              far: bool = False) -> list[float]:
    """A face pose vector in base at ``height``: near the expected spot, slightly tilted, turned at random.

    ``far``: 50-80 mm from the expected spot instead, in any direction.
    """
    tilt = np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform())
    direction = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(direction), np.sin(direction), 0.0])
    spin = from_pose_vector([0, 0, 0, 0, 0, rng.uniform(-np.pi, np.pi)])
    lean = from_pose_vector([0, 0, 0, *(tilt * axis)])
    r = (lean @ spin)[:3, :3]
    if far:
        angle = rng.uniform(0.0, 2 * np.pi)
        xy = np.array(TABLE_XY) + rng.uniform(0.05, 0.08) * np.array([np.cos(angle), np.sin(angle)])
    else:
        xy = np.array(TABLE_XY) + rng.uniform(-max_offset, max_offset, 2)
    return [float(xy[0]), float(xy[1]), height, *rotation_vector(r).tolist()]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-demo``."""
    args = build_parser().parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    args.out.mkdir(parents=True, exist_ok=True)
    parts = {name: part.length for name, part in load_parts().items()}  # the part table: face height standing
    truth = draw(args.cell_seed, parts=tuple(parts))
    truth_file = save_truth(truth, args.out / "truth")
    print(f"demo: simulated cell {args.cell_seed} (its hidden deviations in {truth_file}); calibrating it with "
          f"cyl-calibrate collect, stereo, handeye ({args.views} board views)", flush=True)
    start = time.monotonic()
    try:
        calibration = calibrate_cell(args.out / "calibration", truth_file, truth, TABLE_XY, args.domain_id,
                                     args.robot_host, args.views)
    except (RuntimeError, OSError) as err:
        print(f"demo: calibration failed: {err}", file=sys.stderr)
        return 1
    budget = calibration_budget(truth, calibration)
    print(f"demo: calibrated in {time.monotonic() - start:.0f} s: {_calibration_text(budget)}", flush=True)
    rows = _cycles(args, truth, truth_file, calibration, parts)
    arm = [r["robot_error_mm"] for r in rows if "robot_error_mm" in r]
    budget["robot_error_mm"] = _median(arm) if arm else None
    _report(args.out, {"calibration": budget, "cycles": rows})
    good = [r for r in rows if r["ok"]]
    median_err = _median([r["grasp_error_mm"] for r in good])
    median_cycle = _median([r["cycle_s"] for r in good])
    print(f"demo: report in {args.out / 'report.md'}")
    print(f"demo: {len(good)}/{len(rows)} picks succeeded, median grasp position error {median_err:.2f} mm, "
          f"median cycle {median_cycle:.1f} s")
    return 0 if len(good) == len(rows) else 1


def calibration_budget(truth: CellTruth, calibration: CellCalibration) -> dict:
    """The calibrations' errors against the cell's truth (report.json's ``calibration``, without the arm's)."""
    return {"stereo_error": stereo_error(truth, load_rig(calibration.stereo)),
            "handeye_error": handeye_error(truth, load_handeye(calibration.handeye)[0]),
            "robot_error_mm": None, "files": {"stereo": str(calibration.stereo), "handeye": str(calibration.handeye)},
            "tools": calibration.summaries}


def _calibration_text(b: dict) -> str:
    s, h = b["stereo_error"], b["handeye_error"]
    return (f"stereo focal {s['focal_pct']:.3f} %, principal point {s['principal_point_px']:.2f} px, baseline "
            f"{s['baseline_mm']:.3f} mm, rotation {s['rotation_deg']:.4f}°; hand-eye {h['translation_mm']:.3f} mm "
            f"{h['rotation_deg']:.4f}° (errors against the cell's truth)")


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _cycles(args: argparse.Namespace, truth: CellTruth, truth_file: Path, calibration: CellCalibration,
            parts: dict[str, float]) -> list[dict]:
    """The pick cycles on the calibrated cell, each with its errors against the truth."""
    # imported once the environment is set: rclpy reads it on import
    from geometry_msgs.msg import PoseStamped  # noqa: PLC0415
    from std_srvs.srv import Trigger  # noqa: PLC0415

    from cyl_locator.nodes.ros_client import RosClient  # noqa: PLC0415
    from cyl_locator.sim.cell import Cell  # noqa: PLC0415

    rng = np.random.default_rng(args.seed)
    rows = []
    print(f"demo: starting the calibrated cell (logs in {args.out / 'processes'})", flush=True)
    with Cell(args.out / "processes", domain_id=args.domain_id, robot_host=args.robot_host,
              recognizer=args.far > 0, truth=truth_file, stereo=calibration.stereo,
              handeye=calibration.handeye) as cell:
        client = RosClient("cyl_demo")
        truths = client.subscribe(PoseStamped, "/stereo/camera_driver/ground_truth")
        try:
            for k in range(args.cycles):
                part = str(rng.choice(list(parts)))
                true_face = placement(rng, truth.face_height(part, parts[part]), args.max_offset, args.max_tilt,
                                      far=k >= args.cycles - args.far)
                cell.robot(cmd="set_part", name=part, face_pose=true_face)
                client.set_parameters("/grasp", expected_face_position=[*TABLE_XY, parts[part]])
                start = time.monotonic()
                response = client.call(Trigger, "/grasp/pick", Trigger.Request(), timeout=180.0)
                reply = json.loads(response.message)
                world = cell.robot(cmd="state")
                row = {"cycle": k + 1, "part": part, "true_face": true_face, "ok": bool(response.success),
                       "cycle_s": time.monotonic() - start, "error": reply.get("error", ""),
                       "step": reply.get("step", ""), "grasp_confirmed": bool(reply.get("grasp_confirmed")),
                       "time_budget_s": (reply.get("time_budget") or {}).get("by_kind", {})}
                if response.success:
                    seen = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose.position for m in truths}
                    row.update(_cycle_errors(reply, from_pose_vector(true_face), world["last_grasp"], seen))
                    if not row["grasped"]:
                        row["error"] = "the gripper closed but did not hold the part"
                    row["ok"] = row["grasped"]
                rows.append(row)
                print(_row_text(row), flush=True)
        finally:
            client.close()
    return rows


def _cycle_errors(reply: dict, truth: np.ndarray, grasp: dict, seen: dict) -> dict:
    """A picked cycle's measured pose, its errors against the truth and the grasp error's budget."""
    measured = np.array(reply["face_pose_base"])
    camera = reply["camera_result"]
    normal = from_pose_vector(measured)[:3, 2]
    row = {"measured_face": measured.tolist(), "coarse": (reply.get("coarse") or {}).get("part"),
           "position_error_mm": 1000 * float(np.linalg.norm(measured[:3] - truth[:3, 3])),
           "normal_error_deg": float(np.degrees(np.arccos(np.clip(normal @ truth[:3, 2], -1, 1)))),
           "grasped": bool(grasp.get("success")), "grasp_error_mm": 1000 * float(grasp.get("lateral_error_m", np.nan)),
           "grasp_error_deg": float(grasp.get("angle_deg", np.nan))}
    true_tcp, reported_tcp = grasp.get("true_tcp_pose"), grasp.get("tcp_pose")
    if true_tcp is not None and reported_tcp is not None:
        row["robot_error_mm"] = 1000 * float(np.linalg.norm(np.subtract(true_tcp[:3], reported_tcp[:3])))
    stamp = camera.get("stamp") or {}
    true_position = seen.get((stamp.get("sec"), stamp.get("nanosec")))
    if true_position is not None and true_tcp is not None and reported_tcp is not None:
        row.update(split(truth, from_pose_vector(measured), np.array(camera["position"]), np.array(camera["normal"]),
                         np.array([true_position.x, true_position.y, true_position.z]), from_pose_vector(true_tcp),
                         from_pose_vector(reported_tcp)))
    return row


def _row_text(r: dict) -> str:
    t = r["true_face"]
    head = f"cycle {r['cycle']:2d} {r['part']:15s} true ({1000 * t[0]:7.1f}, {1000 * t[1]:7.1f}, {1000 * t[2]:6.1f}) mm"
    if "measured_face" in r:
        m = r["measured_face"]
        return (f"{head}  measured ({1000 * m[0]:7.1f}, {1000 * m[1]:7.1f}, {1000 * m[2]:6.1f}) mm  pose error "
                f"{r['position_error_mm']:.3f} mm {r['normal_error_deg']:.2f}°  grasp error "
                f"{r['grasp_error_mm']:.3f} mm  {r['cycle_s']:.1f} s  "
                f"{'coarse to fine (' + r['coarse'] + ')  ' if r.get('coarse') else ''}"
                f"{'picked' if r['ok'] else 'FAILED: ' + r['error']}")
    return f"{head}  FAILED at {r['step']}: {r['error']}  {r['cycle_s']:.1f} s"


def _time_budget_lines(good: list[dict]) -> list[str]:
    """report.md's "where the time goes": the median seconds of each kind of step over the picks that succeeded."""
    kinds = {k for r in good for k in r["time_budget_s"]}
    medians = {k: _median([r["time_budget_s"].get(k, 0.0) for r in good]) for k in kinds}
    if not medians:
        return []
    cycle = _median([r["cycle_s"] for r in good])
    lines = [f"Where the time goes (median over the {len(good)} picks; cycle {cycle:.1f} s as the caller waited, "
             "the steps as the grasp node timed them):", "", "| step kind | median (s) | share of the cycle |",
             "|---|---|---|"]
    for k, median in sorted(medians.items(), key=lambda item: -item[1]):
        lines.append(f"| {k} | {median:.2f} | {100 * median / cycle:.0f} % |")
    return lines


def _report(out: Path, report: dict) -> None:
    """report.json (the contract), report.md and report.png (cycle errors and the grasp error's budget)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    (out / "report.json").write_text(json.dumps(report, indent=2))
    rows = report["cycles"]
    arm = report["calibration"]["robot_error_mm"]
    lines = ["# Simulated cell: calibrated with cyl-calibrate, then pick cycles", "",
             f"Calibration against the cell's truth: {_calibration_text(report['calibration'])}; the arm's absolute "
             f"TCP error at the grasps: median {'–' if arm is None else f'{arm:.3f}'} mm.", "",
             "| cycle | part | true face (mm) | coarse search | measured (mm) | pose error (mm) | normal (°) | "
             "grasp error (mm) | grasp (°) | measurement / calibration / execution (mm) | cycle (s) | result |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def cell(r: dict, key: str, digits: int) -> str:
        return f"{r[key]:.{digits}f}" if key in r else "–"

    for r in rows:
        t = ", ".join(f"{1000 * v:.1f}" for v in r["true_face"][:3])
        m = ", ".join(f"{1000 * v:.1f}" for v in r["measured_face"][:3]) if "measured_face" in r else "–"
        parts = " / ".join(cell(r, k, 3) for k in BUDGET_KEYS)
        result = "picked" if r["ok"] else f"failed at {r['step'] or 'grasp'}: {r['error']}"
        coarse = f"found {r['coarse']}" if r.get("coarse") else "–"
        lines.append(f"| {r['cycle']} | {r['part']} | {t} | {coarse} | {m} | {cell(r, 'position_error_mm', 3)} | "
                     f"{cell(r, 'normal_error_deg', 2)} | {cell(r, 'grasp_error_mm', 3)} | "
                     f"{cell(r, 'grasp_error_deg', 3)} | {parts} | {r['cycle_s']:.1f} | {result} |")
    lines += ["", *_time_budget_lines([r for r in rows if r["ok"]])]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    good = [r for r in rows if "grasp_error_mm" in r]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    cycles = np.array([r["cycle"] for r in good])
    series = [*zip(BUDGET_KEYS, ("measurement", "calibration", "execution"), strict=True),
              ("grasp_error_mm", "grasp error (their vector sum)")]
    for k, (key, label) in enumerate(series):
        axes[0].bar(cycles + (k - 1.5) * 0.2, [r.get(key, np.nan) for r in good], 0.2, label=label)
    axes[0].set(xlabel="cycle", ylabel="mm", title="lateral grasp error and its parts")
    axes[0].legend(fontsize=8)
    axes[1].bar(cycles, [r["grasp_error_deg"] for r in good], color="tab:green")
    axes[1].set(xlabel="cycle", ylabel="deg", title="grasp: TCP axis off the part axis")
    axes[2].bar([r["cycle"] for r in rows], [r["cycle_s"] for r in rows],
                color=["tab:blue" if r["ok"] else "tab:red" for r in rows])
    axes[2].set(xlabel="cycle", ylabel="s", title="cycle time (red: failed)")
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
