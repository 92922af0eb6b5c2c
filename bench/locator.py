"""Locator benchmark: accuracy and speed on simulated scenes, against two peers. Run by ``make bench``.

Scenes: 60 inside ±35 mm / ±10° and 30 inside ±50 mm / ±15° (random part, pose, lighting, seed; noise,
blur, speckle, distortion as rendered), plus every bad case twice. One OpenCV thread. Writes
bench/results/locator.md, locator.json and PNG plots.
"""

import json
import platform
import sys
import time
from pathlib import Path

import cv2
import matplotlib
import numpy as np
import scipy

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scenarios import BAD_CASES, bad_scene, random_scene
from cyl_locator.sim.scene import load_sim_config
from cyl_locator.sim.truth import ground_truth

sys.path.insert(0, str(Path(__file__).parent))
from peers import pointwise, sgbm

RESULTS = Path(__file__).parent / "results"
SETS = (("in-range ±35 mm / ±10°", 60, 0.035, 10.0), ("wide ±50 mm / ±15°", 30, 0.050, 15.0))
METHODS = ("ours", "pointwise", "sgbm")


def errors(position: np.ndarray, normal: np.ndarray, truth: dict) -> dict:
    """Error components (mm, degrees) of a measured pose against the truth."""
    c, n = np.array(truth["centre"]), np.array(truth["normal"])
    e = position - c
    along = float(e @ n)
    return {"plane_mm": 1000 * abs(along), "radial_mm": 1000 * float(np.linalg.norm(e - along * n)),
            "centre_mm": 1000 * float(np.linalg.norm(e)),
            "normal_deg": float(np.degrees(np.arccos(np.clip(normal @ n, -1, 1))))}


def stats(values: list[float]) -> str:
    """Median / 95th percentile / max, or a dash."""
    if not values:
        return "–"
    v = np.array(values)
    return f"{np.median(v):.3f} / {np.percentile(v, 95):.3f} / {v.max():.3f}"


def main() -> int:
    """Render, measure, score and write the results."""
    cv2.setNumThreads(1)
    config = load_sim_config()
    rig = config.rig
    renderer = Renderer(rig, config.template.sensor.supersample)
    cfg = LocatorConfig()
    records = []
    rng = np.random.default_rng(20261212)
    for set_name, count, offset, tilt in SETS:
        for _ in range(count):
            scene = random_scene(config, rng, seed=len(records) + 1, max_offset=offset, max_tilt_deg=tilt)
            left, right = expose_pair(renderer.render(scene), scene)
            truth = ground_truth(scene, rig)
            locate(rig, left, right, cfg)  # warm caches, then time
            result = locate(rig, left, right, cfg)
            rec = {"set": set_name, "part": scene.part.name, "tilt_deg": truth["tilt_deg"],
                   "offset_mm": 1000 * float(np.linalg.norm(np.array(truth["centre"]) - config.nominal_pose().centre)),
                   "ours": {"ok": result.ok, "time_ms": result.time_ms, "error": result.error,
                            "stage_ms": result.debug.get("stage_ms", {})}}
            if result.ok:
                rec["ours"].update(errors(result.position, result.normal, truth))
                rec["ours"].update(radius_mm=1000 * abs(result.radius - truth["radius"]),
                                   score=result.quality["score"], flags=result.quality["flags"])
            start = time.perf_counter()
            pw = pointwise(rig, result, scene.part.radius) if result.debug.get("stripes") else None
            rec["pointwise"] = {"ok": pw is not None, "time_ms": 1000 * (time.perf_counter() - start)}
            if pw is not None:
                rec["pointwise"].update(errors(pw[0], pw[1], truth))
            z, reach = truth["centre"][2], 0.35 * scene.part.radius + 0.01  # the face's depth span, ±10°+
            sg, sg_ms = sgbm(rig, left, right, (z - reach, z + reach), scene.part.radius)
            rec["sgbm"] = {"ok": sg is not None, "time_ms": sg_ms}
            if sg is not None:
                rec["sgbm"].update(errors(sg[0], sg[1], truth))
            records.append(rec)
            status = f"{rec['ours'].get('radial_mm', float('nan')):.3f} mm" if result.ok else result.error
            print(f"[{len(records):3d}] {set_name}: {scene.part.name}: ours {status}, {result.time_ms:.1f} ms; "
                  f"sgbm {sg_ms:.0f} ms", file=sys.stderr)
    bad = []
    for k, case in enumerate(BAD_CASES * 2):
        scene = bad_scene(config, case, rng, seed=1000 + k)
        left, right = expose_pair(renderer.render(scene), scene)
        result = locate(rig, left, right, cfg)
        entry = {"case": case, "ok": result.ok, "error": result.error}
        if result.ok:
            entry.update(errors(result.position, result.normal, ground_truth(scene, rig)))
        bad.append(entry)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "locator.json").write_text(json.dumps({"scenes": records, "bad": bad}, indent=1) + "\n")
    write_table(records, bad)
    write_plots(records)
    return 0


def write_table(records: list[dict], bad: list[dict]) -> None:
    """bench/results/locator.md."""
    lines = ["# Locator benchmark", "",
             f"Machine: {platform.machine()}, {platform.processor() or 'unknown CPU'}, one core "
             f"(cv2.setNumThreads(1)); Python {platform.python_version()}, NumPy {np.__version__}, "
             f"OpenCV {cv2.__version__}, SciPy {scipy.__version__}.", "",
             "Errors against the simulator's ground truth: median / 95th percentile / max. Plane error = distance "
             "along the true normal, radial = in the face plane, centre = 3-D; times per 1280x960 pair.", ""]
    for set_name, *_ in SETS:
        rows = [r for r in records if r["set"] == set_name]
        lines += [f"## {set_name} ({len(rows)} scenes)", "",
                  "| method | success | plane (mm) | radial centre (mm) | 3-D centre (mm) | normal (deg) | "
                  "time (ms) median / p95 |", "|---|---|---|---|---|---|---|"]
        for m in METHODS:
            ok = [r[m] for r in rows if r[m]["ok"]]
            times = [r[m]["time_ms"] for r in rows]
            label = {"ours": "cyl_locator", "pointwise": "(a) point-wise triangulation",
                     "sgbm": "(b) SGBM + RANSAC plane (rectify + disparity time)"}[m]
            lines.append(f"| {label} | {len(ok)}/{len(rows)} | {stats([e['plane_mm'] for e in ok])} | "
                         f"{stats([e['radial_mm'] for e in ok])} | {stats([e['centre_mm'] for e in ok])} | "
                         f"{stats([e['normal_deg'] for e in ok])} | "
                         f"{np.median(times):.1f} / {np.percentile(times, 95):.1f} |")
        failures = [r["ours"]["error"] for r in rows if not r["ours"]["ok"]]
        ours = [r["ours"] for r in rows if r["ours"]["ok"]]
        low = [o for o in ours if o["score"] < 0.5]
        flags = sorted({f for o in low for f in o["flags"]})
        low_errors = ", ".join(f"{o['radial_mm']:.3f}" for o in low) or "-"
        others = max((o["radial_mm"] for o in ours if o["score"] >= 0.5), default=0.0)
        lines += ["", f"cyl_locator results with a low quality score (< 0.5; flags {flags}): {len(low)}, radial "
                  f"errors {low_errors} mm; largest radial error of the others: {others:.3f} mm"]
        lines += [f"- cyl_locator failure: {f}" for f in failures] + [""]
    stage = {k: np.median([r["ours"]["stage_ms"].get(k, 0.0) for r in records]) for k in
             ("checks", "stripes", "plane", "rim", "rim_check")}
    lines += ["Median stage times of cyl_locator (ms): " + ", ".join(f"{k} {v:.1f}" for k, v in stage.items()), "",
              "## Bad cases", "", "| case | result |", "|---|---|"]
    for b in bad:
        outcome = f"pose, centre error {b['centre_mm']:.3f} mm" if b["ok"] else f"ok=false: {b['error']}"
        lines.append(f"| {b['case']} | {outcome} |")
    (RESULTS / "locator.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def write_plots(records: list[dict]) -> None:
    """Error histograms of all methods; our errors against tilt and offset."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, key, unit in zip(axes, ("plane_mm", "radial_mm", "normal_deg"), ("mm", "mm", "deg"), strict=True):
        for m in METHODS:
            vals = [r[m][key] for r in records if r[m]["ok"]]
            if vals:
                ax.hist(vals, bins=30, alpha=0.5, label=m, log=True)
        ax.set_xlabel(f"{key.split('_')[0]} error ({unit})")
        ax.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "locator_error_histograms.png", dpi=80)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ok = [r for r in records if r["ours"]["ok"]]
    for ax, key in zip(axes, ("tilt_deg", "offset_mm"), strict=True):
        ax.scatter([r[key] for r in ok], [r["ours"]["radial_mm"] for r in ok], s=10, label="radial centre (mm)")
        ax.scatter([r[key] for r in ok], [r["ours"]["normal_deg"] for r in ok], s=10, label="normal (deg)")
        ax.set_xlabel(key)
        ax.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "locator_error_vs_pose.png", dpi=80)


if __name__ == "__main__":
    sys.exit(main())
