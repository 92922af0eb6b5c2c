"""cyl-locate: measure the end-face centre and normal in stereo pairs, one JSON object per pair."""

import argparse
import json
import sys
from pathlib import Path

import cv2

from cyl_locator.calibration import CalibrationError, StereoRig, load_rig
from cyl_locator.cli.arguments import JsonArgumentParser
from cyl_locator.locate.config import LocatorConfig, load_part_models
from cyl_locator.locate.overlay import draw
from cyl_locator.locate.pipeline import FRAME_ID, LocateResult, locate

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    """Options of ``cyl-locate``."""
    parser = JsonArgumentParser(
        prog="cyl-locate",
        description="Locate a cylindrical part's end face from a stereo pair lit by the cross laser. Prints one "
        "JSON object per pair: position (face circle centre) and normal (unit, outward toward the cameras) in "
        f"the {FRAME_ID} in metres, radius, edge_points, quality and time_ms; or ok=false with the reason.",
    )
    calib = parser.add_mutually_exclusive_group()
    calib.add_argument("--calib", type=Path, help="the project's stereo.yaml (with --dir: for the scene folders "
                       "that hold no stereo.yaml of their own)")
    calib.add_argument("--camera-info", type=Path, nargs=2, metavar=("LEFT_YAML", "RIGHT_YAML"),
                       help="a ROS camera_info pair (left.yaml right.yaml) from the stereo calibrator")
    parser.add_argument("--left", type=Path, help="left image (PNG, 8 or 16 bit, mono or colour)")
    parser.add_argument("--right", type=Path, help="right image")
    parser.add_argument("--dir", type=Path,
                        help="process every sub-folder holding left.png and right.png; one JSON line each, "
                        "with a 'scene' key; a folder's own stereo.yaml (a rig per scene) takes precedence")
    parser.add_argument("--debug-image", type=Path,
                        help="write the overlay (stripes, lines, edge points, fitted rim) to this PNG; "
                        "with --dir a folder that gets one <scene>.png per pair")
    parser.add_argument("--part", help="part-table entry expected (default: the entry nearest the measured radius, "
                        "or none)")
    parser.add_argument("--parts", type=Path, help="part table (default: the package's config/parts.yaml)")
    return parser


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _run_pair(rig: StereoRig, cfg: LocatorConfig, left: Path, right: Path, part: str | None,
              debug: Path | None) -> LocateResult:
    images = []
    for path in (left, right):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            return LocateResult(ok=False, error=f"cannot read image {path}")
        images.append(image)
    result = locate(rig, images[0], images[1], cfg, part=part)
    if debug is not None:
        cv2.imwrite(str(debug), draw(rig, images[0], images[1], result))
    return result


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-locate``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if (args.dir is None) == (args.left is None or args.right is None):
        parser.print_usage(sys.stderr)
        print("cyl-locate: give either --left and --right, or --dir", file=sys.stderr)
        return EXIT_USAGE
    try:
        rig = load_rig(args.calib) if args.calib else load_rig(*args.camera_info) if args.camera_info else None
        cfg = LocatorConfig(parts=load_part_models(args.parts)) if args.parts else LocatorConfig()
    except (CalibrationError, OSError, KeyError, TypeError, ValueError) as err:
        _emit({"ok": False, "error": f"calibration or part table unusable: {err}"})
        return EXIT_USAGE
    if rig is None and args.dir is None:
        parser.print_usage(sys.stderr)
        print("cyl-locate: give the calibration: --calib or --camera-info", file=sys.stderr)
        return EXIT_USAGE
    if args.part and args.part not in cfg.parts:
        _emit({"ok": False, "error": f"unknown part {args.part!r}; the table has {', '.join(cfg.parts)}"})
        return EXIT_USAGE
    if args.dir is None:
        result = _run_pair(rig, cfg, args.left, args.right, args.part, args.debug_image)
        _emit(result.to_json())
        return EXIT_OK if result.ok else EXIT_FAILED
    scenes = sorted(p for p in args.dir.iterdir() if (p / "left.png").is_file() and (p / "right.png").is_file()) \
        if args.dir.is_dir() else []
    if not scenes:
        _emit({"ok": False, "error": f"no sub-folder of {args.dir} holds left.png and right.png"})
        return EXIT_USAGE
    if args.debug_image is not None:
        args.debug_image.mkdir(parents=True, exist_ok=True)
    all_ok = True
    for scene in scenes:
        debug = args.debug_image / f"{scene.name}.png" if args.debug_image is not None else None
        try:
            scene_rig = load_rig(scene / "stereo.yaml") if (scene / "stereo.yaml").is_file() else rig
        except CalibrationError as err:
            result, scene_rig = LocateResult(ok=False, error=f"calibration unusable: {err}"), None
        if scene_rig is None:
            result = result if (scene / "stereo.yaml").is_file() else LocateResult(
                ok=False, error="no calibration: the folder holds no stereo.yaml and no --calib was given")
        else:
            result = _run_pair(scene_rig, cfg, scene / "left.png", scene / "right.png", args.part, debug)
        _emit({"scene": scene.name, **result.to_json()})
        all_ok &= result.ok
    return EXIT_OK if all_ok else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
