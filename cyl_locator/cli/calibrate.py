"""cyl-calibrate: calibration tools. ``handeye``: eye-in-hand calibration from robot and board poses."""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from cyl_locator.calibration.handeye import HandEyeError, best, refine, solve
from cyl_locator.calibration.handeye_file import save_handeye
from cyl_locator.robot.poses import from_pose_vector, quaternion_xyzw, rotation_vector

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-calibrate``."""
    parser = argparse.ArgumentParser(prog="cyl-calibrate", description="Calibration tools of the cell.")
    sub = parser.add_subparsers(dest="command", required=True)
    he = sub.add_parser("handeye", help="eye-in-hand calibration: tcp_T_camera from robot and board poses",
                        description="Solve AX = XB with every OpenCV method (Tsai, Park, Horaud, Andreff, Daniilidis), "
                        "rank them by the consistency of the board's pose in the base frame, optionally refine the "
                        "best, write DIR/handeye.yaml and DIR/report.png, print one JSON summary.")
    he.add_argument("--pairs", type=Path, required=True,
                    help="YAML: pairs: [{base_T_tcp: [x,y,z,rx,ry,rz], cam_T_target: [x,y,z,rx,ry,rz]}, ...] "
                    "(UR pose vectors: metres, rotation vectors; base_T_tcp as RTDE getActualTCPPose reports it)")
    he.add_argument("--out", type=Path, required=True, help="output folder")
    he.add_argument("--refine", action="store_true",
                    help="refine the best method's X by least squares on the views' pose residuals")
    return parser


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _load_pairs(path: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(doc, dict) or not isinstance(doc.get("pairs"), list):
        raise HandEyeError(f"{path}: expected a mapping with a 'pairs' list")
    robots, boards = [], []
    for k, pair in enumerate(doc["pairs"]):
        try:
            robots.append(from_pose_vector(pair["base_T_tcp"]))
            boards.append(from_pose_vector(pair["cam_T_target"]))
        except (KeyError, TypeError, ValueError) as err:
            raise HandEyeError(f"{path}: pair {k}: needs base_T_tcp and cam_T_target as 6 numbers ({err})") from None
    return robots, boards


def _report(out: Path, results: dict, chosen_name: str) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    chosen = results[chosen_name].consistency
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    views = np.arange(1, len(chosen.per_view_mm) + 1)
    axes[0].bar(views, chosen.per_view_mm)
    axes[0].set(xlabel="view", ylabel="mm", title=f"board position in base vs mean ({chosen_name})")
    axes[1].bar(views, chosen.per_view_deg, color="tab:orange")
    axes[1].set(xlabel="view", ylabel="deg", title="board rotation in base vs mean")
    names = list(results)
    axes[2].bar(names, [results[n].consistency.translation_rms_mm for n in names], color="tab:green")
    axes[2].set(ylabel="translation spread RMS (mm)", title="methods")
    axes[2].tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=90)
    plt.close(fig)


def _handeye(args: argparse.Namespace) -> int:
    try:
        robots, boards = _load_pairs(args.pairs)
        results = solve(robots, boards)
    except (OSError, yaml.YAMLError, HandEyeError) as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_USAGE if isinstance(err, OSError | yaml.YAMLError) else EXIT_FAILED
    chosen = best(results)
    if args.refine:
        refined = refine(robots, boards, chosen)
        results[refined.method] = refined
        if refined.consistency.score < chosen.consistency.score:
            chosen = refined
    methods = {name: {"translation_spread_mm": r.consistency.translation_rms_mm,
                      "translation_max_mm": r.consistency.translation_max_mm,
                      "rotation_spread_deg": r.consistency.rotation_rms_deg,
                      "rotation_max_deg": r.consistency.rotation_max_deg} for name, r in results.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    save_handeye(chosen.tcp_T_camera, args.out / "handeye.yaml",
                 meta={"method": chosen.method, "views": len(robots), "residuals": methods[chosen.method],
                       "source": str(args.pairs)})
    _report(args.out, results, chosen.method)
    x = chosen.tcp_T_camera
    _emit({"ok": True, "method": chosen.method, "pairs_used": len(robots), "methods": methods,
           "tcp_T_camera": {"translation": x[:3, 3].tolist(), "rotation_vector": rotation_vector(x[:3, :3]).tolist(),
                            "quaternion_xyzw": quaternion_xyzw(x[:3, :3]).tolist()},
           "out": str(args.out)})
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-calibrate``."""
    args = build_parser().parse_args(argv)
    return _handeye(args)


if __name__ == "__main__":
    sys.exit(main())
