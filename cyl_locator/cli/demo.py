"""cyl-demo: pick cycles in the simulated cell (cyl-ursim, cyl-laser-sim, camera_driver, locator, grasp).

With ``--far`` the recognizer runs too, and parts placed out of the laser's reach are found coarse to fine.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from cyl_locator.robot.poses import from_pose_vector, rotation_vector

PARTS = {"bobbin": 0.120, "cloth_roll": 0.250, "unwinding_disk": 0.030}  # standing on the table: face height (m)
TABLE_XY = (-0.45, -0.25)  # where parts are expected on the table (base, m)


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-demo``."""
    parser = argparse.ArgumentParser(
        prog="cyl-demo",
        description="Start the simulated cell, pick parts placed at random inside the detection range, print a "
        "table (true vs measured face pose, grasp error, cycle time), write a report with plots, stop everything.")
    parser.add_argument("--cycles", type=int, default=10, help="pick cycles (default 10)")
    parser.add_argument("--out", type=Path, default=Path("demo_output/cell"), help="report folder")
    parser.add_argument("--seed", type=int, default=1, help="random placements seed")
    parser.add_argument("--max-offset", type=float, default=0.025, help="placement offset per axis (m)")
    parser.add_argument("--max-tilt", type=float, default=3.0, help="placement tilt (deg)")
    parser.add_argument("--far", type=int, default=0, help="of the cycles, the last N place the part 50-80 mm off "
                        "nominal, out of the laser's reach: found coarse to fine with the recognizer (default 0)")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID") or 64),
                        help="ROS_DOMAIN_ID of the cell's processes (default: $ROS_DOMAIN_ID or 64)")
    return parser


def placement(rng: np.random.Generator, part: str, max_offset: float, max_tilt_deg: float,
              far: bool = False) -> list[float]:
    """A face pose vector in base: on the table near the expected spot, slightly tilted, turned at random.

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
    return [float(xy[0]), float(xy[1]), PARTS[part], *rotation_vector(r).tolist()]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-demo``."""
    args = build_parser().parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    # imported after the environment is set: rclpy reads it on import
    from std_srvs.srv import Trigger  # noqa: PLC0415

    from cyl_locator.nodes.ros_client import RosClient  # noqa: PLC0415
    from cyl_locator.sim.cell import Cell  # noqa: PLC0415

    rng = np.random.default_rng(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    print(f"demo: starting the simulated cell (logs in {args.out})", flush=True)
    with Cell(args.out, domain_id=args.domain_id, recognizer=args.far > 0) as cell:
        client = RosClient("cyl_demo")
        try:
            for k in range(args.cycles):
                part = str(rng.choice(list(PARTS)))
                true_face = placement(rng, part, args.max_offset, args.max_tilt, far=k >= args.cycles - args.far)
                cell.robot(cmd="set_part", name=part, face_pose=true_face)
                client.set_parameters("/grasp", expected_face_position=[*TABLE_XY, PARTS[part]])
                start = time.monotonic()
                response = client.call(Trigger, "/grasp/pick", Trigger.Request(), timeout=180.0)
                reply = json.loads(response.message)
                world = cell.robot(cmd="state")
                row = {"cycle": k + 1, "part": part, "true_face": true_face, "ok": bool(response.success),
                       "cycle_s": time.monotonic() - start, "error": reply.get("error", ""),
                       "step": reply.get("step", "")}
                if response.success:
                    measured = np.array(reply["face_pose_base"])
                    truth = from_pose_vector(true_face)
                    row["measured_face"] = measured.tolist()
                    row["coarse"] = (reply.get("coarse") or {}).get("part")
                    row["position_error_mm"] = 1000 * float(np.linalg.norm(measured[:3] - truth[:3, 3]))
                    normal = from_pose_vector(measured)[:3, 2]
                    row["normal_error_deg"] = float(np.degrees(np.arccos(np.clip(normal @ truth[:3, 2], -1, 1))))
                    grasp = world["last_grasp"]
                    row["grasped"] = bool(grasp.get("success"))
                    row["grasp_error_mm"] = 1000 * float(grasp.get("lateral_error_m", np.nan))
                    row["ok"] = row["grasped"]
                    if not row["grasped"]:
                        row["error"] = "the gripper closed but did not hold the part"
                rows.append(row)
                print(_row_text(row), flush=True)
        finally:
            client.close()
    _report(args.out, rows)
    good = [r for r in rows if r["ok"]]
    median_err = float(np.median([r["grasp_error_mm"] for r in good])) if good else float("nan")
    median_cycle = float(np.median([r["cycle_s"] for r in good])) if good else float("nan")
    print(f"demo: report in {args.out / 'report.md'}")
    print(f"demo: {len(good)}/{len(rows)} picks succeeded, median grasp position error {median_err:.2f} mm, "
          f"median cycle {median_cycle:.1f} s")
    return 0 if len(good) == len(rows) else 1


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


def _report(out: Path, rows: list[dict]) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    (out / "report.json").write_text(json.dumps(rows, indent=2))
    lines = ["# Simulated cell: pick cycles", "",
             "| cycle | part | true face (mm) | coarse search | measured (mm) | pose error (mm) | normal (°) | "
             "grasp error (mm) | cycle (s) | result |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = ", ".join(f"{1000 * v:.1f}" for v in r["true_face"][:3])
        m = ", ".join(f"{1000 * v:.1f}" for v in r["measured_face"][:3]) if "measured_face" in r else "–"
        pe = f"{r['position_error_mm']:.3f}" if "position_error_mm" in r else "–"
        ne = f"{r['normal_error_deg']:.2f}" if "normal_error_deg" in r else "–"
        ge = f"{r['grasp_error_mm']:.3f}" if "grasp_error_mm" in r else "–"
        result = "picked" if r["ok"] else f"failed at {r['step'] or 'grasp'}: {r['error']}"
        coarse = f"found {r['coarse']}" if r.get("coarse") else "–"
        lines.append(f"| {r['cycle']} | {r['part']} | {t} | {coarse} | {m} | {pe} | {ne} | {ge} | {r['cycle_s']:.1f} | "
                     f"{result} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    good = [r for r in rows if "grasp_error_mm" in r]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    axes[0].bar([r["cycle"] for r in good], [r["position_error_mm"] for r in good])
    axes[0].set(xlabel="cycle", ylabel="mm", title="measured face centre vs truth (base)")
    axes[1].bar([r["cycle"] for r in good], [r["grasp_error_mm"] for r in good], color="tab:green")
    axes[1].set(xlabel="cycle", ylabel="mm", title="grasp: TCP off the part axis")
    axes[2].bar([r["cycle"] for r in rows], [r["cycle_s"] for r in rows],
                color=["tab:blue" if r["ok"] else "tab:red" for r in rows])
    axes[2].set(xlabel="cycle", ylabel="s", title="cycle time (red: failed)")
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=90)


if __name__ == "__main__":
    sys.exit(main())
