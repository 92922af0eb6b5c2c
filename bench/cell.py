"""Calibrated-cell benchmark: simulated cells, each calibrated with cyl-calibrate, then picks; and drift.

Each cell (``cyl-demo --cell-seed S``) deviates from the nominal files by its own hidden amount (rig
intrinsics and extrinsics, camera mount, arm kinematics and repeatability, table and part heights). The
demo calibrates it (collect over RTDE, stereo, hand-eye) and picks 10 parts with only those files, the last
3 placed out of the laser's reach and found coarse to fine. Grasp errors are the gripper's: the true TCP
against the true part axis.

Drift: after calibration the right camera turns by 0.02-0.2° about each of its axes. Pairs rendered with
the turned rig are measured with the calibration made before; the skew gap is what the locator's
``/diagnostics`` monitor sees, the lateral error across the part axis is what the grasp error becomes
(the rest of the chain is unchanged and adds about its calibrated-cell median). One OpenCV thread.

Writes bench/results/cell.md, cell.json and cell_drift.png. ``make bench`` runs one cell of 5 picks (2 coarse
to fine) and the drift study on 2 scenes at 0, 0.05 and 0.2° (about 4 minutes); ``--full`` runs 5 cells of 10
picks (3 coarse to fine) and 4 scenes at every drift angle (about 25 minutes); ``--cells``, ``--picks``,
``--far`` and ``--drift-scenes`` set each. ``--rewrite`` re-renders cell.md and the plot from cell.json without
measuring (the file keeps the measured run's commit and date and is marked re-rendered).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.calibration import StereoRig, load_rig
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate
from cyl_locator.nodes.locator import parameter_table
from cyl_locator.robot.poses import rotation_matrix
from cyl_locator.sim.cell_truth import load_truth
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scenarios import random_scene
from cyl_locator.sim.scene import load_sim_config
from cyl_locator.sim.truth import ground_truth

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/cell.py", "cyl_locator/compiled.py", "cyl_locator/heap.py",
            "cyl_locator/robot/", "cyl_locator/nodes/", "cyl_locator/sim/", "cyl_locator/calibration/",
            "cyl_locator/locate/", "cyl_locator/recognition/", "cyl_locator/capture/", "cyl_locator/cli/demo.py",
            "cyl_locator/cli/calibrate.py", "cyl_locator/cli/ursim.py", "cyl_locator/cli/laser_sim.py",
            "cyl_locator/cli/arguments.py", "cyl_locator/parts.py", "cyl_locator/paths.py",
            "cyl_locator/parameter_spec.py", "cyl_locator/yaml_io.py", "cyl_locator/image_io.py",
            "cyl_locator_interfaces/", "config/")
RESULTS = Path(__file__).parent / "results"
BIN = Path(sys.executable).parent
TARGETS = {"grasp_median_mm": 0.3, "grasp_max_mm": 1.0, "grasp_max_deg": 0.2, "handeye_mm": 0.5,
           "handeye_deg": 0.1}
DRIFT_DEG = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2)
QUICK_DRIFT_DEG = (0.0, 0.05, 0.2)
QUICK = {"cells": 1, "picks": 5, "far": 2, "drift_scenes": 2}  # make bench; --full: 5, 10, 3, 4
FULL = {"cells": 5, "picks": 10, "far": 3, "drift_scenes": 4}
AXES = {"x (pitch: vertical disparity)": (1.0, 0.0, 0.0), "y (vergence: depth)": (0.0, 1.0, 0.0),
        "z (roll about the optical axis)": (0.0, 0.0, 1.0)}


def run_cell(seed: int, picks: int, far: int, work: Path) -> dict:
    """One cell through cyl-demo; its report.json (with the demo's exit code)."""
    out = work / f"cell_{seed}"
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with (work / f"cell_{seed}.log").open("w") as log:
        done = subprocess.run([str(BIN / "cyl-demo"), "--cycles", str(picks), "--far", str(far), "--cell-seed",
                               str(seed), "--seed", str(seed), "--out", str(out), "--domain-id", str(90 + seed),
                               "--robot-host", f"127.0.0.{40 + seed}"], check=False, env=env, stdout=log,
                              stderr=subprocess.STDOUT, timeout=3600)
    report = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return {"seed": seed, "exit": done.returncode, "out": str(out), "picks": picks, "far": far, **report}


def drifted(rig: StereoRig, axis: tuple[float, float, float], angle_deg: float) -> StereoRig:
    """The rig with its right camera turned about its own centre by ``angle_deg`` about ``axis`` (right frame)."""
    turn = rotation_matrix(np.deg2rad(angle_deg) * np.asarray(axis))
    return replace(rig, R=turn @ rig.R, T=turn @ rig.T)


def drift(cell_out: Path, scenes: int, angles: tuple[float, ...]) -> list[dict]:
    """Skew gap and lateral error per drift axis and angle, measured with the cell's own calibration."""
    truth = load_truth(cell_out / "truth" / "cell_truth.json")
    calibrated = load_rig(cell_out / "calibration" / "stereo" / "stereo.yaml")
    config = load_sim_config(rig=truth.rig)
    rng = np.random.default_rng(16)
    chosen = [random_scene(config, rng, seed=k, max_offset=0.025, max_tilt_deg=5.0) for k in range(scenes)]
    cfg = LocatorConfig()
    rows = []
    for axis_name, axis in AXES.items():
        for angle in angles:
            if angle == 0.0 and rows:  # no drift: the same for every axis
                rows.append({**rows[0], "axis": axis_name})
                continue
            rig = drifted(truth.rig, axis, angle)
            renderer = Renderer(rig, config.template.sensor.supersample)
            gaps, lateral, flagged, failed = [], [], 0, 0
            for scene in chosen:
                left, right = expose_pair(renderer.render(scene), scene)
                t = ground_truth(scene, rig)
                result = locate(calibrated, left, right, cfg)
                if not result.ok:
                    failed += 1
                    continue
                e = result.position - np.array(t["centre"])
                n = np.array(t["normal"])
                lateral.append(1000 * float(np.linalg.norm(e - (e @ n) * n)))
                gaps.append(1000 * result.quality["skew_gap_m"])
                flagged += "check_stereo_calibration" in result.quality["flags"]
            rows.append({"axis": axis_name, "angle_deg": angle, "skew_gap_mm_median": _median(gaps),
                         "lateral_mm_median": _median(lateral), "lateral_mm_max": max(lateral, default=float("nan")),
                         "flagged": flagged, "failed": failed, "scenes": scenes})
            print(f"drift {axis_name} {angle}°: gap {rows[-1]['skew_gap_mm_median']:.3f} mm, lateral "
                  f"{rows[-1]['lateral_mm_median']:.3f}/{rows[-1]['lateral_mm_max']:.3f} mm", flush=True)
    return rows


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _first(rows: list[dict], test: object) -> float | None:
    """The smallest drift angle (deg) whose row passes ``test``."""
    hit = [r["angle_deg"] for r in rows if r["angle_deg"] > 0 and test(r)]
    return min(hit) if hit else None


def _from(angle: float | None, happens: str, never: str) -> str:
    return f"{happens} from {angle:.2f}°" if angle is not None else f"{never} up to {DRIFT_DEG[-1]}°"


def write(cells: list[dict], drift_rows: list[dict], warn_m: float, seconds: float, prov: dict) -> None:
    """cell.md, cell.json and cell_drift.png."""
    provenance.write_json(RESULTS / "cell.json", {"cells": cells, "drift": drift_rows, "seconds": seconds,
                                                  "provenance": prov}, indent=2)
    far = {cell.get("far") for cell in cells}
    far_text = f"last {far.pop()} picks" if len(far) == 1 and None not in far else "last picks"
    cycles = [c for cell in cells for c in cell.get("cycles", [])]
    picked = [c for c in cycles if c.get("ok")]
    grasp = [c["grasp_error_mm"] for c in picked]
    grasp_deg = [c["grasp_error_deg"] for c in picked]
    lines = ["# Calibrated cell: calibrate with cyl-calibrate, then pick (bench/cell.py)", "",
             f"{len(cells)} simulated cells, each deviating from the nominal files by its own hidden amount "
             "(focal ±1 %, principal point ±10 px, extrinsic rotation ±0.5°, baseline ±1 mm, camera mount ±5 mm / "
             "±2°, arm DH lengths 0.2 mm and angles 0.01° (1σ) of which the controller's own calibration leaves "
             "30 %, repeatability 0.01 mm per axis, table ±1.5 mm, part lengths ±0.5 mm). Each is calibrated "
             "by `cyl-demo` as the README tells an engineer to (`cyl-calibrate collect` over RTDE, 20 board "
             "views; `stereo`; `handeye --refine`), then picks with only those files; the "
             f"{far_text} of each "
             "are placed 50-80 mm off, out of the laser's reach, and found coarse to fine. Errors are against "
             "the cell's truth; the grasp error is the true TCP's lateral offset from the true part axis.", "",
             *provenance.markdown(prov), "",
             (f"{seconds / 60:.0f} min" if np.isfinite(seconds) else "Duration not recorded") + ", one OpenCV "
             "thread.", "",
             "## Targets", "", "| target | measured | holds |", "|---|---|---|"]
    he = [c["calibration"]["handeye_error"] for c in cells if "calibration" in c]
    checks = [
        ("all picks succeed", f"{len(picked)}/{len(cycles)}", len(picked) == len(cycles) and len(cycles) > 0),
        ("grasp position error median ≤ 0.3 mm", f"{_median(grasp):.3f} mm",
         _median(grasp) <= TARGETS["grasp_median_mm"]),
        ("grasp position error max ≤ 1.0 mm", f"{max(grasp, default=np.nan):.3f} mm",
         max(grasp, default=np.inf) <= TARGETS["grasp_max_mm"]),
        ("grasp orientation error max ≤ 0.2°", f"{max(grasp_deg, default=np.nan):.3f}°",
         max(grasp_deg, default=np.inf) <= TARGETS["grasp_max_deg"]),
        ("hand-eye within 0.5 mm / 0.1° of the truth (every cell)",
         f"{max((h['translation_mm'] for h in he), default=np.nan):.3f} mm / "
         f"{max((h['rotation_deg'] for h in he), default=np.nan):.4f}° (worst cell)",
         bool(he) and all(h["translation_mm"] <= TARGETS["handeye_mm"] and h["rotation_deg"] <= TARGETS["handeye_deg"]
                          for h in he)),
    ]
    lines += [f"| {name} | {value} | {'yes' if ok else '**no**'} |" for name, value, ok in checks]
    lines += ["", "## Per cell", "",
              "| cell | picks | grasp mm median / max | grasp ° max | measurement / calibration / execution mm "
              "(medians) | stereo: focal % / pp px / baseline mm / rotation ° | hand-eye mm / ° | arm's TCP error "
              "mm | cycle s |", "|---|---|---|---|---|---|---|---|---|"]
    for cell in cells:
        cs = cell.get("cycles", [])
        ok = [c for c in cs if c.get("ok")]
        if "calibration" not in cell:
            lines.append(f"| {cell['seed']} | failed (exit {cell['exit']}, see {cell['out']}) | | | | | | | |")
            continue
        s, h = cell["calibration"]["stereo_error"], cell["calibration"]["handeye_error"]
        budget = " / ".join(f"{_median([c[k] for c in ok if k in c]):.3f}" for k in
                            ("measurement_error_mm", "calibration_error_mm", "execution_error_mm"))
        g = [c["grasp_error_mm"] for c in ok]
        lines.append(f"| {cell['seed']} | {len(ok)}/{len(cs)} | {_median(g):.3f} / {max(g, default=np.nan):.3f} | "
                     f"{max((c['grasp_error_deg'] for c in ok), default=np.nan):.3f} | {budget} | "
                     f"{s['focal_pct']:.3f} / {s['principal_point_px']:.2f} / {s['baseline_mm']:.3f} / "
                     f"{s['rotation_deg']:.4f} | {h['translation_mm']:.3f} / {h['rotation_deg']:.4f} | "
                     f"{cell['calibration']['robot_error_mm']:.3f} | "
                     f"{_median([c['cycle_s'] for c in ok]):.1f} |")
    failures = [f"cell {cell['seed']} cycle {c['cycle']}: {c.get('step')}: {c.get('error')}"
                for cell in cells for c in cell.get("cycles", []) if not c.get("ok")]
    lines += ["", "The budget's parts are the lateral vectors of the measurement (the locator with the calibrated "
              "rig), the calibration (where a perfect measurement would put the face: hand-eye and the arm's "
              "absolute error at the view) and the execution (the arm's error at the grasp, the normal's tilt over "
              "the grasp depth); they add as vectors, and the arm's absolute error at the view and at the grasp "
              "largely cancel (the hand-eye was calibrated from the same arm's reported poses).", ""]
    if failures:
        lines += ["Failed picks:", "", *[f"- {f}" for f in failures], ""]
    if drift_rows:
        lines += ["## Calibration drift (cell 1, right camera turned after calibration)", "",
                  f"{drift_rows[0]['scenes']} scenes per angle, measured with the calibration made before the "
                  "turn. Skew gap: the median the locator's `/diagnostics` monitor reports; lateral: the face "
                  "centre's error across the part axis, which the grasp error becomes (plus about the calibrated "
                  "cell's median).", "",
                  "| axis | drift ° | skew gap mm (median) | lateral mm median / max | flagged | refused |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {r['axis']} | {r['angle_deg']:.2f} | {r['skew_gap_mm_median']:.3f} | "
                  f"{r['lateral_mm_median']:.3f} / {r['lateral_mm_max']:.3f} | {r['flagged']}/{r['scenes']} | "
                  f"{r['failed']}/{r['scenes']} |" for r in drift_rows]
        lines += ["", "Refused: the locator refuses the pair (stripe lines more than 2 mm apart cannot be one face), "
                  "so nothing is picked; flagged: `check_stereo_calibration` (a gap over 0.2 mm) on the result.", "",
                  f"With `skew_gap_warn_m` = {warn_m:g} m (the default):", ""]
        for axis_name in AXES:
            rows = [r for r in drift_rows if r["axis"] == axis_name]
            warns = _first(rows, lambda r: r["skew_gap_mm_median"] > 1000 * warn_m)
            refused = _first(rows, lambda r: r["failed"] == r["scenes"])
            over = _first(rows, lambda r: r["lateral_mm_max"] > 1.0)
            lines.append(f"- {axis_name}: the monitor {_from(warns, 'warns', 'never warns')}; the locator "
                         f"{_from(refused, 'refuses every pair', 'keeps measuring')}; the lateral error "
                         f"{_from(over, 'passes 1 mm', 'stays under 1 mm')}.")
        _plot_drift(drift_rows, warn_m)
    (RESULTS / "cell.md").write_text("\n".join(lines) + "\n")


def _plot_drift(rows: list[dict], warn_m: float) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for axis_name in AXES:
        sel = [r for r in rows if r["axis"] == axis_name]
        angles = [r["angle_deg"] for r in sel]
        axes[0].plot(angles, [r["skew_gap_mm_median"] for r in sel], "o-", label=axis_name)
        axes[1].plot(angles, [r["lateral_mm_max"] for r in sel], "o-", label=axis_name)
    axes[0].axhline(1000 * warn_m, color="k", ls="--", label="skew_gap_warn_m")
    axes[0].set(xlabel="right camera drift (°)", ylabel="mm", title="skew gap (median)")
    axes[1].axhline(1.0, color="r", ls="--", label="1 mm")
    axes[1].set(xlabel="right camera drift (°)", ylabel="mm", title="lateral error (max)")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / "cell_drift.png", dpi=90)
    plt.close(fig)


def main() -> int:
    """Entry point: ``python bench/cell.py``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="5 cells of 10 picks, 4 scenes at every drift angle")
    parser.add_argument("--cells", type=int, help=f"cells (default {QUICK['cells']})")
    parser.add_argument("--picks", type=int, help=f"picks per cell (default {QUICK['picks']})")
    parser.add_argument("--far", type=int, help=f"of them coarse to fine (default {QUICK['far']})")
    parser.add_argument("--drift-scenes", type=int, help=f"scenes per drift angle (default {QUICK['drift_scenes']}; "
                        "0: no drift study)")
    parser.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "cyl_bench_cell")
    parser.add_argument("--rewrite", action="store_true", help="only re-render cell.md and the plot from cell.json")
    args = parser.parse_args()
    warn_m = next(p.default for p in parameter_table() if p.name == "skew_gap_warn_m")
    if args.rewrite:
        saved = json.loads((RESULTS / "cell.json").read_text())
        drift_rows = [{k: np.nan if v is None else v for k, v in r.items()} for r in saved["drift"]]  # JSON null
        seconds = saved.get("seconds")
        write(saved["cells"], drift_rows, warn_m, np.nan if seconds is None else seconds,
              provenance.rerendered(saved.get("provenance"), __file__, MEASURES))
        return 0
    sizes = {key: FULL[key] if args.full else QUICK[key] if getattr(args, key) is None else getattr(args, key)
             for key in QUICK}
    prov = provenance.record(__file__, MEASURES)
    cv2.setNumThreads(1)
    args.work.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    cells = []
    for seed in range(1, sizes["cells"] + 1):
        cells.append(run_cell(seed, sizes["picks"], sizes["far"], args.work))
        print(f"cell {seed}: exit {cells[-1]['exit']}", flush=True)
    drift_rows = []
    if sizes["drift_scenes"] and "calibration" in cells[0]:
        drift_rows = drift(Path(cells[0]["out"]), sizes["drift_scenes"], DRIFT_DEG if args.full else QUICK_DRIFT_DEG)
    write(cells, drift_rows, warn_m, time.monotonic() - start, prov)
    print(f"wrote {RESULTS / 'cell.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
