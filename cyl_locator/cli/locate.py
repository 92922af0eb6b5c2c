"""cyl-locate: measure the end-face centre and normal in stereo pairs, one JSON object per pair."""

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from cyl_locator.calibration import CalibrationError, StereoRig, load_rig
from cyl_locator.calibration.files import CameraInfoPair
from cyl_locator.capture.bag import BagError, BagPair, BagPairs
from cyl_locator.capture.image_messages import EncodingError, to_bgr_or_mono
from cyl_locator.cli.arguments import EXIT_FAILED, EXIT_OK, EXIT_USAGE, JsonArgumentParser
from cyl_locator.heap import keep_freed_memory
from cyl_locator.image_io import ImageError, read_image
from cyl_locator.locate.config import LASER_CHANNELS, LocatorConfig, load_part_models
from cyl_locator.locate.overlay import draw
from cyl_locator.locate.pipeline import FRAME_ID, LocateResult, locate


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
    parser.add_argument("--bag", type=Path,
                        help="measure every synchronised pair of a rosbag2 recording (folder, .mcap or .db3; "
                        "needs the rosbags package): one JSON line per pair with its 'stamp' {sec, nanosec}, in "
                        "stamp order; without --calib/--camera-info the camera_info recorded next to each image "
                        "topic (<namespace>/camera_info)")
    parser.add_argument("--left-topic", default="/stereo/left/image_raw",
                        help="with --bag: the left image topic (ending in /compressed: CompressedImage)")
    parser.add_argument("--right-topic", default="/stereo/right/image_raw", help="with --bag: the right image topic")
    parser.add_argument("--debug-image", type=Path,
                        help="write the overlay (stripes, lines, edge points, fitted rim) to this PNG; "
                        "with --dir or --bag a folder that gets one <scene>.png (<sec>_<nanosec>.png) per pair")
    parser.add_argument("--part", help="part-table entry expected (default: the entry nearest the measured radius, "
                        "or none)")
    parser.add_argument("--parts", type=Path, help="part table (default: the package's config/parts.yaml)")
    parser.add_argument("--laser-channel", choices=LASER_CHANNELS, default="gray",
                        help="colour images: measure the stripes on their grey (default) or on the laser's own "
                        "colour channel; mono images as they are")
    return parser


def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _run_pair(rig: StereoRig, cfg: LocatorConfig, left: Path, right: Path, part: str | None,
              debug: Path | None) -> dict:
    """The JSON of one pair; an overlay that cannot be written is reported beside the measurement, never instead."""
    try:
        images = [read_image(path) for path in (left, right)]
    except ImageError as err:
        return LocateResult(ok=False, error=str(err)).to_json()
    return _measure(rig, cfg, images, part, debug)


def _measure(rig: StereoRig, cfg: LocatorConfig, images: list[np.ndarray], part: str | None,
             debug: Path | None) -> dict:
    """The JSON of one decoded pair, with its overlay written to ``debug`` (or the reason it was not)."""
    result = locate(rig, images[0], images[1], cfg, part=part)
    reply = result.to_json()
    if debug is not None:
        try:
            written = cv2.imwrite(str(debug), draw(rig, images[0], images[1], result))
            problem = "" if written else "OpenCV could not write it (folder missing or not writable?)"
        except cv2.error as err:  # e.g. an extension OpenCV has no writer for
            problem = f"OpenCV refused it ({str(err).strip().splitlines()[-1]})"
        if problem:
            reply["debug_image_error"] = f"{debug}: {problem}"
    return reply


def _bag_pair(pair: BagPair, rig: StereoRig | None, recorded: CameraInfoPair | None
              ) -> tuple[StereoRig | None, list | None, str]:
    """(rig, images, '') of one recorded pair, or why it cannot be measured.

    Without a ``rig`` the pair's recorded camera infos give it (``recorded`` rebuilds only on a change).
    """
    if recorded is not None:
        if pair.infos is None:
            return None, None, "no camera_info recorded for this pair (give --calib or --camera-info)"
        recorded.update(*pair.infos)
        if recorded.rig is None:
            return None, None, recorded.error
        rig = recorded.rig
    try:
        return rig, [to_bgr_or_mono(m) for m in pair.images], ""
    except EncodingError as err:
        return rig, None, f"image not decodable: {err}"


def _overlay_folder(folder: Path | None) -> bool:
    """Create the --debug-image folder of a batch (or say why it cannot be); True when usable or not asked for."""
    if folder is None:
        return True
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        _emit({"ok": False, "error": f"--debug-image {folder}: cannot create the folder: {err.strerror}"})
        return False
    return True


def _run_bag(args: argparse.Namespace, rig: StereoRig | None, cfg: LocatorConfig) -> int:
    """Every synchronised pair of the bag, one JSON line each in stamp order."""
    if not _overlay_folder(args.debug_image):
        return EXIT_USAGE
    try:
        pairs = BagPairs(args.bag, args.left_topic, args.right_topic, with_infos=rig is None)
    except BagError as err:
        _emit({"ok": False, "error": str(err)})
        return EXIT_USAGE
    count, all_ok = 0, True
    recorded = CameraInfoPair(pairs.info_topics, "recorded camera_info") if rig is None else None
    try:
        for pair in pairs:
            count += 1
            stamp = {"sec": pair.stamp_ns // 1_000_000_000, "nanosec": pair.stamp_ns % 1_000_000_000}
            pair_rig, images, error = _bag_pair(pair, rig, recorded)
            debug = (args.debug_image / f"{stamp['sec']}_{stamp['nanosec']:09d}.png"
                     if args.debug_image is not None else None)
            reply = LocateResult(ok=False, error=error).to_json() if images is None else \
                _safely(lambda r=pair_rig, i=images, d=debug: _measure(r, cfg, i, args.part, d))
            _emit({"stamp": stamp, **reply})
            all_ok &= reply["ok"]
    finally:
        pairs.close()
    if not count:
        _emit({"ok": False, "error": f"{args.bag}: no synchronised pair of {args.left_topic} and {args.right_topic}"})
        return EXIT_FAILED
    return EXIT_OK if all_ok else EXIT_FAILED


def _safely(run: Callable[[], dict]) -> dict:
    """One pair's JSON, whatever went wrong inside (a batch never stops at one bad scene, nor at a defect)."""
    try:
        return run()
    except (cv2.error, ValueError, MemoryError, np.linalg.LinAlgError) as err:
        return {"ok": False, "error": f"cannot locate: {type(err).__name__}: {err}"}
    except Exception as err:  # a defect in the locator: this pair fails, saying so; the batch goes on
        return {"ok": False, "error": f"cannot locate: internal error: {type(err).__name__}: {err}"}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-locate``."""
    keep_freed_memory()  # each pair's image buffers reused, not faulted in again (cyl_locator.heap)
    parser = build_parser()
    args = parser.parse_args(argv)
    if [args.dir is not None, args.left is not None or args.right is not None, args.bag is not None].count(True) != 1 \
            or (args.left is None) != (args.right is None):
        parser.error("give one of: --left and --right, --dir, --bag")
    try:
        rig = load_rig(args.calib) if args.calib else load_rig(*args.camera_info) if args.camera_info else None
        cfg = LocatorConfig(parts=load_part_models(args.parts), laser_channel=args.laser_channel)
    except (CalibrationError, OSError, KeyError, TypeError, ValueError) as err:
        _emit({"ok": False, "error": f"calibration or part table unusable: {err}"})
        return EXIT_USAGE
    if rig is None and args.dir is None and args.bag is None:
        parser.error("give the calibration: --calib or --camera-info")
    if args.part and args.part not in cfg.parts:
        _emit({"ok": False, "error": f"unknown part {args.part!r}; the table has {', '.join(cfg.parts)}"})
        return EXIT_USAGE
    if args.bag is not None:
        return _run_bag(args, rig, cfg)
    if args.dir is None:
        reply = _safely(lambda: _run_pair(rig, cfg, args.left, args.right, args.part, args.debug_image))
        _emit(reply)
        return EXIT_OK if reply["ok"] else EXIT_FAILED
    scenes = sorted(p for p in args.dir.iterdir() if (p / "left.png").is_file() and (p / "right.png").is_file()) \
        if args.dir.is_dir() else []
    if not scenes:
        _emit({"ok": False, "error": f"no sub-folder of {args.dir} holds left.png and right.png"})
        return EXIT_USAGE
    if not _overlay_folder(args.debug_image):
        return EXIT_USAGE
    all_ok = True
    for scene in scenes:
        debug = args.debug_image / f"{scene.name}.png" if args.debug_image is not None else None
        try:
            scene_rig = load_rig(scene / "stereo.yaml") if (scene / "stereo.yaml").is_file() else rig
        except CalibrationError as err:
            result, scene_rig = LocateResult(ok=False, error=f"calibration unusable: {err}"), None
        if scene_rig is None:
            reply = (result if (scene / "stereo.yaml").is_file() else LocateResult(
                ok=False, error="no calibration: the folder holds no stereo.yaml and no --calib was given")).to_json()
        else:
            reply = _safely(lambda s=scene, r=scene_rig, d=debug: _run_pair(r, cfg, s / "left.png", s / "right.png",
                                                                            args.part, d))
        _emit({"scene": scene.name, **reply})
        all_ok &= reply["ok"]
    return EXIT_OK if all_ok else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
