"""cyl-calibrate: calibration tools.

``stereo``: the stereo rig from board views; ``laser``: the cross laser's light planes from views of a flat
surface under it; ``handeye``: the eye-in-hand calibration from robot and board poses; ``collect``: hand-eye
views over RTDE; ``board``: a printable calibration board.
"""

import argparse
import contextlib
import glob
import json
import os
import signal
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from cyl_locator.calibration import (
    CalibrationError,
    load_camera_info_pair,
    load_stereo_yaml,
    save_camera_info_pair,
    save_stereo_yaml,
)
from cyl_locator.calibration.boards import Board, BoardError, board_image, make_board
from cyl_locator.calibration.collect import view_poses
from cyl_locator.calibration.handeye import (
    METHODS,
    HandEyeError,
    best,
    board_poses,
    refine,
    refine_reprojection,
    repeated_views,
    solve,
)
from cyl_locator.calibration.handeye_file import load_handeye, save_handeye
from cyl_locator.calibration.stereo_calibration import (
    MIN_BOARD_AREA,
    StereoCalibration,
    StereoCalibrationError,
    board_area,
    calibrate,
)
from cyl_locator.capture.image_messages import to_bgr_or_mono
from cyl_locator.cli.arguments import EXIT_FAILED, EXIT_OK, EXIT_USAGE, JsonArgumentParser, number
from cyl_locator.image_io import ImageError, read_image
from cyl_locator.locate.failure import LocateFailure
from cyl_locator.locate.laser_calibration import LaserCalibrationError, fit_laser_planes, view_lines
from cyl_locator.parameter_files import parameter_values
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import from_pose_vector, quaternion_xyzw, rotation_vector
from cyl_locator.yaml_io import YamlError, read_yaml


def _board_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard", help="target type")
    parser.add_argument("--pattern", default="9x6",
                        help="COLSxROWS: inner corners of a chessboard, squares of a ChArUco board (default 9x6)")
    parser.add_argument("--square-size", type=number(above=0.0), default=0.030,
                        help="square size in metres (default 0.030)")
    parser.add_argument("--marker-size", type=number(above=0.0),
                        help="ChArUco marker size in metres (default 0.75 x the square size)")
    parser.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco marker dictionary (OpenCV name)")


def _pair_options(parser: argparse.ArgumentParser) -> None:
    """Where a subcommand's stereo pairs are: --left/--right globs or a --pairs folder (read by _image_pairs)."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--left", help="glob of the left images (paired with --right by sorted order)")
    src.add_argument("--pairs", type=Path, help="folder with left* and right* images (paired by sorted order)")
    parser.add_argument("--right", help="glob of the right images")


def _board(args: argparse.Namespace) -> Board:
    return make_board(args.board, args.pattern, args.square_size, args.marker_size, args.dictionary)


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-calibrate``."""
    parser = JsonArgumentParser(prog="cyl-calibrate", description="Calibration tools of the cell.")
    sub = parser.add_subparsers(dest="command", required=True)
    st = sub.add_parser("stereo", help="stereo calibration from board views of both cameras",
                        description="Zhang's method through OpenCV: sub-pixel corners, per-camera intrinsics, then the "
                        "stereo extrinsics. Writes DIR/stereo.yaml, DIR/left.yaml + right.yaml (ROS camera_info), "
                        "DIR/report.png and DIR/report.json; prints one JSON summary.")
    _pair_options(st)
    _board_options(st)
    st.add_argument("--model", choices=("plumb_bob", "rational_polynomial"), default="plumb_bob")
    st.add_argument("--fix-intrinsics", nargs=2, type=Path, metavar=("LEFT_YAML", "RIGHT_YAML"),
                    help="keep these cameras' intrinsics (ROS camera_info files); only the extrinsics are solved")
    st.add_argument("--drop-outliers", action="store_true",
                    help="drop views whose RMS is over 3x the median and solve again")
    st.add_argument("--out", type=Path, required=True, help="output folder")
    la = sub.add_parser("laser", help="the cross laser's light planes from stereo views of a flat surface",
                        description="A flat surface (a board's back, the table, a wall) under the laser at two or "
                        "more distances at least 20 mm apart (tilts help), one stereo pair each: each stripe's 3-D "
                        "line by the spatial-line stereo match, each laser line's plane fitted to its lines. Writes "
                        "DIR/stereo.yaml, the --calib file with laser_planes added; prints one JSON summary.")
    _pair_options(la)
    la.add_argument("--calib", type=Path, required=True, help="the rig's stereo.yaml (cyl-calibrate stereo)")
    la.add_argument("--out", type=Path, required=True, help="output folder")
    he = sub.add_parser("handeye", help="eye-in-hand calibration: tcp_T_camera from robot and board poses",
                        description="Solve AX = XB with every OpenCV method (Tsai, Park, Horaud, Andreff, Daniilidis), "
                        "rank them by the consistency of the board's pose in the base frame, optionally refine the "
                        "best, write DIR/handeye.yaml and DIR/report.png, print one JSON summary.")
    he_src = he.add_mutually_exclusive_group(required=True)
    he_src.add_argument("--pairs", type=Path,
                        help="YAML: pairs: [{base_T_tcp: [x,y,z,rx,ry,rz], cam_T_target: [x,y,z,rx,ry,rz]}, ...] "
                        "(UR pose vectors: metres, rotation vectors; base_T_tcp as RTDE getActualTCPPose reports)")
    he_src.add_argument("--images", type=Path,
                        help="folder of board images from the (left) camera: left*.png if any, else *.png, "
                        "sorted; with --robot-poses and --calib")
    he.add_argument("--robot-poses", type=Path,
                    help="YAML: poses: [[x,y,z,rx,ry,rz], ...], the TCP pose in base at each image (sorted order)")
    he.add_argument("--calib", type=Path, help="stereo.yaml whose left camera took the images (intrinsics)")
    he.add_argument("--tcp", type=float, nargs=6, metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                    help="the TCP on the flange (UR pose vector, m/rad) the robot poses were reported with, written "
                    "into handeye.yaml (the grasp node refuses the file with another tcp); default: the 'tcp' of "
                    "the --pairs or --robot-poses file (cyl-calibrate collect records it)")
    _board_options(he)
    he.add_argument("--out", type=Path, required=True, help="output folder")
    co = sub.add_parser("collect", help="move the arm around the board and capture a stereo pair at each pose",
                        description="Hand-eye data collection over RTDE and ROS: moves the UR arm through views of the "
                        "board, captures a pair from the camera driver after each move, and writes DIR/left_NN.png, "
                        "DIR/right_NN.png and DIR/poses.yaml (TCP poses in base) for `cyl-calibrate handeye --images`. "
                        "It moves only with --allow-motion, in remote control and normal safety, every view and the "
                        "straight path to it inside the workspace box and reachable, under the controller's "
                        "watchdog; Ctrl-C or SIGTERM stops the arm (stopL) before it exits.")
    co.add_argument("--robot-host", default="127.0.0.1", help="UR controller address")
    co.add_argument("--board-centre", type=float, nargs=6, required=True, metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                    help="the board centre's pose in base (UR pose vector, z into the board)")
    co.add_argument("--handeye-guess", type=Path, help="rough hand-eye to aim the camera (default config/handeye.yaml)")
    co.add_argument("--tcp", type=float, nargs=6, default=[0.0, 0.0, 0.15, 0.0, 0.0, 0.0], help="TCP on the flange")
    co.add_argument("--views", type=number(int, at_least=1, at_most=1000), default=15,
                    help="number of views (default 15)")
    co.add_argument("--distance", type=number(above=0.0), default=0.45, help="camera to board centre (m)")
    co.add_argument("--max-tilt", type=number(at_least=0.0, at_most=80.0), default=20.0, help="largest view tilt (deg)")
    co.add_argument("--allow-motion", action="store_true",
                    help="let collect move the arm (required: the cell must be clear; nothing moves without it)")
    co.add_argument("--power-on", action="store_true",
                    help="power the arm on and release its brakes if it is not running (otherwise refused)")
    co.add_argument("--workspace", type=float, nargs=6, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                    help="the box the TCP never leaves (base, m); or --grasp-params")
    co.add_argument("--grasp-params", type=Path,
                    help="the grasp node's parameter file: its workspace_min / workspace_max are the box")
    co.add_argument("--speed", type=number(above=0.0, at_most=0.5), default=0.25, help="TCP speed (m/s, at most 0.5)")
    co.add_argument("--acceleration", type=number(above=0.0, at_most=2.0), default=1.2,
                    help="TCP acceleration (m/s², at most 2)")
    co.add_argument("--watchdog-hz", type=number(at_least=1.0, at_most=125.0), default=10.0,
                    help="the controller stops the arm when this tool's watchdog kicks come less often (Hz)")
    co.add_argument("--namespace", default="/stereo", help="namespace of the camera driver")
    co.add_argument("--settle", type=number(at_least=0.0, at_most=60.0), default=0.3, help="wait after each move (s)")
    co.add_argument("--out", type=Path, required=True, help="output folder")
    he.add_argument("--refine", action="store_true",
                    help="refine the best method's X by least squares on the views' pose residuals")
    bo = sub.add_parser("board", help="write a printable calibration board (PNG at a given resolution)",
                        description="Draws the board the other subcommands detect, at true size for --dpi: print it "
                        "at 100 %% scale and measure a square to check the printer.")
    _board_options(bo)
    bo.add_argument("--dpi", type=number(int, at_least=50, at_most=2400), default=300,
                    help="print resolution (default 300)")
    bo.add_argument("--out", type=Path, required=True, help="PNG file to write")
    return parser


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _load_pairs(path: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    doc = read_yaml(path)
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


def _recorded_tcp(args: argparse.Namespace) -> list[float]:
    """The TCP the robot poses were reported with: --tcp, else the poses file's ``tcp`` (HandEyeError if neither)."""
    path = args.pairs if args.pairs is not None else args.robot_poses
    if args.tcp is not None:
        tcp, where = args.tcp, "--tcp"
    else:
        doc = read_yaml(path)
        tcp, where = (doc.get("tcp") if isinstance(doc, dict) else None), f"{path}: tcp"
        if tcp is None:
            raise HandEyeError(f"{path} does not say which TCP the robot poses were reported with: give --tcp X Y Z "
                               "RX RY RZ (the TCP set on the robot while the poses were taken)")
    try:
        from_pose_vector(tcp)  # six finite numbers
    except (TypeError, ValueError) as err:
        raise HandEyeError(f"{where} must be 6 finite numbers (x, y, z, rx, ry, rz): {err}") from None
    return [float(v) for v in tcp]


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


def _load_image_views(args: argparse.Namespace) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """Robot poses and board corners of the images where the board was found (+ what refinement needs)."""
    if args.robot_poses is None or args.calib is None:
        raise HandEyeError("--images needs --robot-poses and --calib")
    board = _board(args)
    files = sorted(args.images.glob("left*.png")) or sorted(args.images.glob("*.png"))
    doc = read_yaml(args.robot_poses)
    poses = doc.get("poses") if isinstance(doc, dict) else None
    if not files:
        raise HandEyeError(f"{args.images}: no images")
    if not isinstance(poses, list) or len(poses) != len(files):
        raise HandEyeError(f"{args.robot_poses}: expected 'poses' with one pose per image ({len(files)})")
    cam = load_stereo_yaml(args.calib).left
    robots, corners, objs, skipped, areas = [], [], [], [], []
    for path, pose in zip(files, poses, strict=True):
        try:
            image = read_image(path)
        except ImageError as err:
            raise HandEyeError(str(err)) from None
        found = board.detect(image)
        if found is None:
            skipped.append(path.name)
            continue
        robots.append(from_pose_vector(pose))
        corners.append(found.points)
        objs.append(board.corners()[found.ids])
        areas.append(board_area(found.points, (image.shape[1], image.shape[0])))
    if areas and max(areas) < MIN_BOARD_AREA:
        raise HandEyeError(f"the board is seen too small: at most {100 * max(areas):.1f}% of the image in any view "
                           f"({100 * MIN_BOARD_AREA:.0f}% needed); bring the camera closer")
    return robots, corners, {"skipped": skipped, "object_points": objs, "k": cam.K,
                             "d": np.concatenate([cam.dist, np.zeros(max(0, 5 - len(cam.dist)))])}


def _handeye(args: argparse.Namespace) -> int:
    extra: dict = {}
    try:
        if args.pairs is not None:
            robots, boards = _load_pairs(args.pairs)
        else:
            robots, corners, extra = _load_image_views(args)
            boards = board_poses(corners, extra["object_points"], extra["k"], extra["d"])
        results = solve(robots, boards)
        tcp = _recorded_tcp(args)
    except (OSError, YamlError, HandEyeError, CalibrationError, BoardError, ValueError) as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_USAGE if isinstance(err, OSError | YamlError) else EXIT_FAILED
    chosen = best(results)
    reprojection_rms = None
    if args.refine:
        if args.pairs is not None:
            refined = refine(robots, boards, chosen)
        else:
            refined, reprojection_rms = refine_reprojection(robots, corners, extra["object_points"], extra["k"],
                                                            extra["d"], chosen)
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
                       "source": str(args.pairs)}, tcp=tcp)
    _report(args.out, results, chosen.method)
    x = chosen.tcp_T_camera
    _emit({"ok": True, "method": chosen.method, "pairs_used": len(robots), "methods": methods,
           "methods_failed": sorted(set(METHODS) - set(results)), "views_repeated": repeated_views(robots, boards),
           "images_skipped": extra.get("skipped", []), "reprojection_rms_px": reprojection_rms,
           "tcp_T_camera": {"translation": x[:3, 3].tolist(), "rotation_vector": rotation_vector(x[:3, :3]).tolist(),
                            "quaternion_xyzw": quaternion_xyzw(x[:3, :3]).tolist()},
           "out": str(args.out)})
    return EXIT_OK


def _image_pairs(args: argparse.Namespace) -> list[tuple[Path, Path]]:
    if args.pairs is not None:
        if not args.pairs.is_dir():
            raise StereoCalibrationError(f"{args.pairs}: no such folder")
        lefts = sorted(p for p in args.pairs.iterdir() if p.name.startswith("left"))
        rights = sorted(p for p in args.pairs.iterdir() if p.name.startswith("right"))
    else:
        if not args.right:
            raise StereoCalibrationError("--left needs --right")
        lefts, rights = sorted(map(Path, glob.glob(args.left))), sorted(map(Path, glob.glob(args.right)))
    if not lefts or not rights:
        raise StereoCalibrationError("no images found")
    if len(lefts) != len(rights):
        raise StereoCalibrationError(f"{len(lefts)} left but {len(rights)} right images")
    return list(zip(lefts, rights, strict=True))


def _stereo_report(out: Path, result: StereoCalibration, names: list[str]) -> dict:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    rig = result.rig
    report = {"rms": result.rms, "rms_left": result.rms_left, "rms_right": result.rms_right,
              "per_view": [{"pair": names[k], "rms_left": a, "rms_right": b, **result.coverage.get(k, {})}
                           for k, a, b in zip(result.used, result.per_view_left, result.per_view_right, strict=True)],
              "skipped": [names[k] for k in result.skipped], "outliers": [names[k] for k in result.outliers],
              "repeated": [names[k] for k in result.repeated],
              "epipolar_error_px": {"median": float(np.median(result.epipolar_errors)),
                                    "p95": float(np.percentile(result.epipolar_errors, 95)),
                                    "max": float(result.epipolar_errors.max())},
              "baseline_m": float(np.linalg.norm(rig.T)), "image_size": [rig.left.width, rig.left.height]}
    (out / "report.json").write_text(json.dumps(report, indent=2))
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    x = np.arange(len(result.used))
    axes[0, 0].bar(x - 0.2, result.per_view_left, 0.4, label="left")
    axes[0, 0].bar(x + 0.2, result.per_view_right, 0.4, label="right")
    axes[0, 0].set(xlabel="view", ylabel="RMS (px)", title="per-view reprojection RMS")
    axes[0, 0].legend()
    for corners, colour in ((result.corners_left, "tab:blue"), (result.corners_right, "tab:orange")):
        pts = np.concatenate(corners)
        axes[0, 1].plot(pts[:, 0], pts[:, 1], ".", ms=2, color=colour)
    axes[0, 1].set(xlim=(0, rig.left.width), ylim=(rig.left.height, 0), title="corner coverage (left, right)")
    res = np.concatenate(result.residuals_left)
    pts = np.concatenate(result.corners_left)
    axes[1, 0].quiver(pts[:, 0], pts[:, 1], res[:, 0], -res[:, 1], scale=5, scale_units="xy", width=0.002)
    axes[1, 0].set(xlim=(0, rig.left.width), ylim=(rig.left.height, 0),
                   title="left reprojection residuals (x100 px per px)")
    axes[1, 1].hist(result.epipolar_errors, bins=40)
    axes[1, 1].set(xlabel="px", title="epipolar error of the corner pairs")
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=80)
    plt.close(fig)
    return report


def _stereo(args: argparse.Namespace) -> int:
    try:
        board = _board(args)
    except BoardError as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_USAGE
    try:
        files = _image_pairs(args)
        images = []
        for k, (left, right) in enumerate(files):
            try:
                images.append((read_image(left), read_image(right)))
            except ImageError as err:
                raise StereoCalibrationError(str(err)) from None
            print(f"\rcyl-calibrate: reading {k + 1}/{len(files)}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        fixed = None
        if args.fix_intrinsics:
            fixed_rig = load_camera_info_pair(*args.fix_intrinsics)
            fixed = (fixed_rig.left, fixed_rig.right)
        result = calibrate(images, board, args.model, fixed, args.drop_outliers)
    except (StereoCalibrationError, CalibrationError) as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_FAILED
    args.out.mkdir(parents=True, exist_ok=True)
    names = [left.name for left, _ in files]
    save_stereo_yaml(result.rig, args.out / "stereo.yaml",
                     meta={"method": f"cyl-calibrate stereo ({args.model}, {board.describe()}, {len(result.used)} "
                           "views)", "rms_px": result.rms})
    save_camera_info_pair(result.rig, args.out / "left.yaml", args.out / "right.yaml")
    report = _stereo_report(args.out, result, names)
    _emit({"ok": True, "pairs_used": len(result.used), "pairs_skipped": report["skipped"],
           "pairs_repeated": report["repeated"], "outlier_views": report["outliers"], "rms": result.rms,
           "rms_left": result.rms_left, "rms_right": result.rms_right,
           "epipolar_error": report["epipolar_error_px"]["median"], "baseline": report["baseline_m"],
           "out": str(args.out)})
    return EXIT_OK


def _laser(args: argparse.Namespace) -> int:
    try:
        rig = load_stereo_yaml(args.calib)
        files = _image_pairs(args)
        views, skipped = [], []
        for k, (left, right) in enumerate(files):
            try:
                images = read_image(left), read_image(right)
            except ImageError as err:
                raise LaserCalibrationError(str(err)) from None
            try:
                views.append(view_lines(rig, *images))
            except LocateFailure as err:  # no cross on a flat surface in this pair: said, not fatal
                skipped.append({"pair": left.name, "reason": str(err)})
            print(f"\rcyl-calibrate: view {k + 1}/{len(files)}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
        planes = fit_laser_planes(views)
    except (LaserCalibrationError, StereoCalibrationError, CalibrationError) as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_FAILED
    args.out.mkdir(parents=True, exist_ok=True)
    depths = [v.depth for v in views]
    save_stereo_yaml(replace(rig, laser_planes=planes), args.out / "stereo.yaml",
                     meta={"laser_planes_method": f"cyl-calibrate laser ({len(views)} views of a flat surface, "
                           f"{min(depths):.3f}-{max(depths):.3f} m)"})
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(planes[0].normal @ planes[1].normal))))))
    _emit({"ok": True, "pairs_used": len(views), "pairs_skipped": skipped,
           "depth_range_m": [min(depths), max(depths)], "laser_planes": [p.to_dict() for p in planes],
           "plane_angle_deg": angle, "out": str(args.out)})
    return EXIT_OK


def _workspace(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """The workspace box (lower, upper corner; base, m) from --workspace or the grasp node's parameter file.

    ValueError (or YamlError) naming what is wrong.
    """
    if args.workspace is not None:
        low, high = np.array(args.workspace[:3]), np.array(args.workspace[3:])
    elif args.grasp_params is not None:
        params = parameter_values(args.grasp_params)
        if "workspace_min" not in params or "workspace_max" not in params:
            raise ValueError(f"{args.grasp_params}: sets no workspace_min and workspace_max")
        low, high = (np.array(params[k], dtype=float) for k in ("workspace_min", "workspace_max"))
    else:
        raise ValueError("collect needs the workspace box: --workspace or --grasp-params")
    if low.shape != (3,) or high.shape != (3,) or not np.all(np.isfinite([*low, *high])) or np.any(low >= high):
        raise ValueError(f"workspace box {low.tolist()} .. {high.tolist()}: needs three finite lower values "
                               "below three upper ones")
    return low, high


def _interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _collect(args: argparse.Namespace) -> int:
    from sensor_msgs.msg import Image  # noqa: PLC0415 (ROS only for this subcommand)
    from std_srvs.srv import Trigger  # noqa: PLC0415

    from cyl_locator.nodes.messages import stamp_ns  # noqa: PLC0415
    from cyl_locator.nodes.ros_client import RosClient  # noqa: PLC0415
    from cyl_locator.robot.arm_supervisor import ArmSupervisor, CycleError, Motion, MotionRefused  # noqa: PLC0415
    from cyl_locator.robot.pick import PickSettings  # noqa: PLC0415
    from cyl_locator.robot.ur_client import URClient, URError  # noqa: PLC0415
    from cyl_locator.robot.ur_kinematics import Arm  # noqa: PLC0415

    if not args.allow_motion:
        _emit({"ok": False, "error": "collect moves the arm: pass --allow-motion once the cell is clear "
               "(nothing was moved)", "views": 0})
        return EXIT_USAGE
    try:
        low, high = _workspace(args)
    except (ValueError, YamlError) as err:
        _emit({"ok": False, "error": str(err), "views": 0})
        return EXIT_USAGE
    guess, _ = load_handeye(args.handeye_guess or config_file("handeye.yaml"))
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(config_file("fastdds_large_images.xml")))
    arm = Arm(tool0_T_tcp=from_pose_vector(args.tcp))
    robot = URClient(args.robot_host, timeout=10.0, watchdog_hz=args.watchdog_hz)
    supervisor = ArmSupervisor(robot, arm, allow_power_on=args.power_on)
    board = from_pose_vector(args.board_centre)
    limits = PickSettings(expected_position=board[:3, 3], expected_normal=board[:3, 2],
                          workspace_min=tuple(low), workspace_max=tuple(high))
    motion = Motion(args.speed, args.acceleration, timeout_margin_s=5.0)
    ros = RosClient("cyl_calibrate_collect")
    previous = {signum: signal.signal(signum, _interrupt) for signum in (signal.SIGINT, signal.SIGTERM)}
    args.out.mkdir(parents=True, exist_ok=True)
    poses = []
    try:
        if args.power_on:
            supervisor.power_on("robot")
        supervisor.ready(list(args.tcp))
        targets = view_poses(board, guess, arm, np.array(supervisor.state("robot").q), args.views,
                             args.distance, args.max_tilt)
        route = [(f"view {k}", target) for k, target in enumerate(targets)]
        supervisor.check(route, limits)  # every view and the straight path to it, before anything moves
        images = {side: ros.subscribe(Image, f"{args.namespace}/{side}/image_raw") for side in ("left", "right")}
        for k, (name, target) in enumerate(route):
            supervisor.move(name, target, motion)
            time.sleep(args.settle)
            pose = robot.tcp_pose()
            counts = {side: len(images[side]) for side in images}
            answer = ros.call(Trigger, f"{args.namespace}/camera_driver/capture", Trigger.Request(), timeout=30.0)
            if not answer.success:
                raise CycleError(name, f"capture failed: {answer.message}")
            ros.spin_until(lambda c=counts: all(len(images[side]) > c[side] for side in images), 30.0,
                           f"view {k}'s stereo pair")
            if stamp_ns(images["left"][-1].header.stamp) != stamp_ns(images["right"][-1].header.stamp):
                raise CycleError(name, "left and right images of different captures")
            for side in ("left", "right"):
                cv2.imwrite(str(args.out / f"{side}_{k:02d}.png"), to_bgr_or_mono(images[side][-1]))
            poses.append(list(pose))
            print(f"\rcyl-calibrate: view {k + 1}/{len(targets)}", end="", file=sys.stderr, flush=True)
        print(file=sys.stderr)
    except KeyboardInterrupt as stop:
        problems = supervisor.stop()
        _emit({"ok": False, "error": f"interrupted ({stop or 'SIGINT'}): the arm was stopped (stopL)"
               + "".join(f"; {p}" for p in problems), "views": len(poses)})
        return EXIT_FAILED
    except (CycleError, URError, TimeoutError, CalibrationError) as err:
        problems = supervisor.stop() if not isinstance(err, MotionRefused) else []
        _emit({"ok": False, "error": str(err) + "".join(f"; {p}" for p in problems), "views": len(poses)})
        return EXIT_FAILED
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        ros.close()
        robot.close()
    (args.out / "poses.yaml").write_text(yaml.safe_dump({"tcp": list(args.tcp), "poses": poses}))
    _emit({"ok": True, "views": len(poses), "out": str(args.out)})
    return EXIT_OK


MAX_BOARD_PIXELS = 2.0e8  # a printed board image (200 MP: 1.4 m x 1.4 m at 600 dpi)


def _print_board(args: argparse.Namespace) -> int:
    try:
        board = _board(args)
    except BoardError as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_USAGE
    px_per_m = args.dpi / 0.0254
    side_px = board.square * px_per_m
    if (board.cols + 2) * (board.rows + 2) * side_px**2 > MAX_BOARD_PIXELS:
        _emit({"ok": False, "error": f"the board would be over {MAX_BOARD_PIXELS / 1e6:.0f} megapixels at "
               f"{args.dpi} dpi ({side_px:.0f} px per square): lower --dpi, --square-size or --pattern"})
        return EXIT_USAGE
    image = board_image(board, px_per_m)
    if not cv2.imwrite(str(args.out), image):
        _emit({"ok": False, "error": f"{args.out}: cannot write the image"})
        return EXIT_FAILED
    h, w = image.shape
    _emit({"ok": True, "board": board.describe(), "out": str(args.out), "pixels": [w, h],
           "size_m": [w / px_per_m, h / px_per_m], "square_px": board.square * px_per_m})
    return EXIT_OK


def _unwritable(out: Path, folder: bool) -> str:
    """Why ``out`` (a folder to fill, or a file to write) cannot be written, or ''; checked before any work."""
    where = out if folder else out.parent
    created = [d for d in (where, *where.parents) if not d.exists()]  # made for the probe, removed after it
    try:
        where.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as err:
        return f"--out {out}: cannot write there ({err.strerror or err})"
    finally:
        for d in created:
            with contextlib.suppress(OSError):
                d.rmdir()
    return ""


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-calibrate``."""
    args = build_parser().parse_args(argv)
    problem = _unwritable(args.out, folder=args.command != "board")
    if problem:
        _emit({"ok": False, "error": problem})
        return EXIT_USAGE
    return {"stereo": _stereo, "laser": _laser, "handeye": _handeye, "collect": _collect,
            "board": _print_board}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
