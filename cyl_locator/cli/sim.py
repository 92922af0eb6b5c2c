"""cyl-sim: render simulated stereo cross-laser scenes with ground truth."""

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from cyl_locator.calibration import CalibrationError, StereoRig, load_rig, save_camera_info_pair, save_stereo_yaml
from cyl_locator.cli.arguments import JsonArgumentParser, number
from cyl_locator.sim.family import conditions, randomized_scene
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scenarios import BAD_CASES, bad_scene, random_scene
from cyl_locator.sim.scene import load_sim_config
from cyl_locator.sim.truth import ground_truth


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (kept separate so the options are documented in one place)."""
    parser = JsonArgumentParser(
        prog="cyl-sim",
        description="Render stereo pairs of cylindrical parts lit by the cross laser, with ground truth. "
        "Writes DIR/stereo.yaml, DIR/left.yaml, DIR/right.yaml (the rig, both calibration formats; with "
        "--family randomized one rig per scene, in its folder) and one folder per scene holding left.png, "
        "right.png (8-bit, or 16-bit holding a 12-bit sensor's values) and truth.json (left camera optical "
        "frame, metres).",
    )
    parser.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    parser.add_argument("--n", type=number(int, at_least=1, at_most=100_000), default=5,
                        help="number of scenes to render (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives the same files")
    parser.add_argument("--family", choices=("default", "randomized"), default="default",
                        help="default: the configured cell with random poses and light; randomized: every scene "
                        "its own rig, projector, part (radius 25-90 mm, any fillet and bore), light, background and "
                        "sensor (8 or 12 bit), with that scene's rig in its folder (stereo.yaml, left.yaml, "
                        "right.yaml) and what was drawn in truth.json")
    parser.add_argument("--bad", action="store_true",
                        help=f"render bad cases instead of nominal scenes, cycling through: {', '.join(BAD_CASES)}")
    parser.add_argument("--part", default=None,
                        help="part name from the part table (default: a random part per scene)")
    parser.add_argument("--max-offset", type=number(at_least=0.0), default=0.035,
                        help="largest face-centre offset from the nominal pose per axis, metres (default 0.035)")
    parser.add_argument("--max-tilt", type=number(at_least=0.0, at_most=80.0), default=10.0,
                        help="largest tilt of the face normal from the nominal viewing axis, degrees (default 10)")
    parser.add_argument("--calib", type=Path, default=None,
                        help="render with this stereo.yaml rig instead of the simulator's default rig")
    parser.add_argument("--config", type=Path, default=None,
                        help="simulator configuration (default: the package's config/sim.yaml)")
    parser.add_argument("--parts", type=Path, default=None,
                        help="part table (default: parts.yaml next to the simulator configuration)")
    parser.add_argument("--supersample", type=number(int, at_least=1, at_most=8), default=None,
                        help="anti-aliasing samples per pixel side at surface edges (default from the config)")
    return parser


def _save_rig(rig: StereoRig, folder: Path) -> None:
    """The rendering rig in both calibration formats (stereo.yaml, left.yaml + right.yaml)."""
    save_stereo_yaml(rig, folder / "stereo.yaml", meta={"method": "cyl-sim rig (exact, simulated)"})
    save_camera_info_pair(rig, folder / "left.yaml", folder / "right.yaml")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``cyl-sim``."""
    args = build_parser().parse_args(argv)
    if args.n < 1:
        print("cyl-sim: --n must be at least 1", file=sys.stderr)
        return 2
    try:
        rig = load_rig(args.calib) if args.calib else None
        config = load_sim_config(args.config, rig=rig, parts=args.parts)
    except (CalibrationError, OSError, KeyError, TypeError, ValueError) as err:
        print(f"cyl-sim: cannot load the simulator configuration: {err}", file=sys.stderr)
        return 2
    if args.part and args.part not in config.parts:
        print(f"cyl-sim: unknown part {args.part!r}; the table has {', '.join(config.parts)}", file=sys.stderr)
        return 2
    randomized = args.family == "randomized"
    if randomized and (args.bad or args.part or args.calib):
        print("cyl-sim: --family randomized draws its own rigs and parts: it takes no --bad, --part or --calib",
              file=sys.stderr)
        return 2
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not randomized:
            _save_rig(config.rig, out)
    except OSError as err:
        print(f"cyl-sim: cannot write to {out}: {err.strerror or err}", file=sys.stderr)
        return 2
    renderer = Renderer(config.rig, args.supersample or config.template.sensor.supersample)
    rng = np.random.default_rng(args.seed)
    written = []
    for i in range(args.n):
        seed = args.seed * 100_003 + i
        start = time.perf_counter()
        rig, extra = config.rig, {}
        try:
            if randomized:
                drawn = randomized_scene(rng, seed, max_offset=args.max_offset, max_tilt_deg=args.max_tilt,
                                         table=config.parts)
                scene, rig = drawn.scene, drawn.rig
                renderer = Renderer(rig, args.supersample or scene.sensor.supersample)
                extra = {"family": "randomized", "conditions": conditions(drawn), "drawn": drawn.drawn}
                name = f"scene_{i:03d}"
            elif args.bad:
                case = BAD_CASES[i % len(BAD_CASES)]
                scene = bad_scene(config, case, rng, seed)
                name = f"scene_{i:03d}_{case}"
            else:
                scene = random_scene(config, rng, seed, part=args.part, max_offset=args.max_offset,
                                     max_tilt_deg=args.max_tilt)
                name = f"scene_{i:03d}"
        except RuntimeError as err:
            print(f"cyl-sim: {err}", file=sys.stderr)
            return 1
        left, right = expose_pair(renderer.render(scene), scene)
        folder = out / name
        folder.mkdir(exist_ok=True)
        if randomized:
            _save_rig(rig, folder)
        cv2.imwrite(str(folder / "left.png"), left)
        cv2.imwrite(str(folder / "right.png"), right)
        truth = {**ground_truth(scene, rig), **extra}
        (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
        written.append(name)
        part = scene.part.name if scene.part else "no part"
        print(f"cyl-sim: {name} ({part}, {scene.case}) in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    print(json.dumps({"out": str(out), "scenes": written}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
