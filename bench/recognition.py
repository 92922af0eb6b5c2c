"""Coarse-recognition benchmark: which part, where and how turned, per branch, on simulated tabletop scenes.

60 scenes (2-4 parts of the part table, 0-3 clutter balls, parts at least 3 cm apart, tilted up to 15°,
seen from 25° off the table normal; occlusion where it happens). For each scene: the stereo pair (laser off)
through the full recogniser (2-D, 3-D and fused results), and the 3-D branch alone on an RGB-D-like depth
cloud of the same scene. One core. Writes bench/results/recognition.md, recognition.json and
recognition_errors.png. ``make bench`` runs the first 30 scenes (about 2 minutes), ``--full`` all 60.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import platform
import sys
import time
from pathlib import Path

import cv2
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.calibration import load_rig
from cyl_locator.parts import load_parts
from cyl_locator.paths import config_file
from cyl_locator.recognition.part_views import DepthCamera, part_recognizer
from cyl_locator.recognition.recognize import recognize
from cyl_locator.sim.tabletop import depth_cloud, random_scene
from cyl_locator.sim.tabletop_render import render_tabletop

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/recognition.py", "cyl_locator/compiled.py",
            "cyl_locator/recognition/", "cyl_locator/robot/poses.py",
            "cyl_locator/calibration/", "cyl_locator/parts.py", "cyl_locator/sim/__init__.py",
            "cyl_locator/sim/tabletop.py", "cyl_locator/sim/tabletop_render.py", "cyl_locator/sim/sensor.py",
            "cyl_locator/sim/texture.py", "cyl_locator/sim/scene.py", "config/parts.yaml", "config/stereo.yaml")
RESULTS = Path(__file__).parent / "results"
SCENES, QUICK_SCENES = 60, 30
MATCH_RADIUS = 0.03  # m: a result within this of a part's face centre is about that part
BRANCHES = ("2d", "3d", "fused", "rgbd")


def pose_error(centre: np.ndarray, normal: np.ndarray, placed) -> dict:
    """Face-centre error (mm) and axis error (deg) against a placed part."""
    return {"position_mm": 1000 * float(np.linalg.norm(centre - placed.pose.centre)),
            "orientation_deg": float(np.degrees(np.arccos(np.clip(normal @ placed.pose.normal, -1, 1))))}


def nearest(placed_parts: list, centre: np.ndarray) -> int | None:
    """Index of the part whose face centre is within MATCH_RADIUS of ``centre``, if any."""
    d = [np.linalg.norm(p.pose.centre - centre) for p in placed_parts]
    k = int(np.argmin(d)) if d else -1
    return k if k >= 0 and d[k] < MATCH_RADIUS else None


def in_view(rig, placed, margin_px: float = 5.0) -> bool:
    """Whether the whole part (both end circles) projects inside both images."""
    frame = placed.pose.frame()
    ring = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    circle = placed.part.radius * (np.cos(ring)[:, None] * frame[0] + np.sin(ring)[:, None] * frame[1])
    ends = np.concatenate([placed.pose.centre + circle, placed.pose.centre - placed.part.length * frame[2] + circle])
    for side in ("left", "right"):
        px = rig.project(side, ends)
        cam = rig.camera(side)
        if not (np.all(px >= margin_px) and np.all(px[:, 0] <= cam.width - 1 - margin_px)
                and np.all(px[:, 1] <= cam.height - 1 - margin_px)):
            return False
    return True


def main() -> int:
    """Render, recognise, score and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help=f"all {SCENES} scenes")
    scenes = SCENES if parser.parse_args().full else QUICK_SCENES
    prov = provenance.record(__file__, MEASURES)
    cv2.setNumThreads(1)
    rig = load_rig(config_file("stereo.yaml"))
    parts = load_parts()
    recognizer = part_recognizer(rig, parts)
    camera = DepthCamera()
    rng = np.random.default_rng(20261212)
    records = []
    for k in range(scenes):
        scene, names = random_scene(parts, rng, n_parts=int(rng.integers(2, 5)), n_clutter=int(rng.integers(0, 4)),
                                    spread=0.14)
        left, right = render_tabletop(rig, scene, rng)
        result = recognizer.recognize(left, right)
        cloud, _ = depth_cloud(scene, camera, rng)
        start = time.perf_counter()
        _, rgbd = recognize(cloud, recognizer.database)
        rgbd_ms = 1000 * (time.perf_counter() - start)
        rec = {"scene": k, "parts": names, "in_view": [in_view(rig, p) for p in scene.parts],
               "clutter": len(scene.clutter), "time_ms": sum(result.timings_ms.values()),
               "stage_ms": result.timings_ms, "rgbd_ms": rgbd_ms, "found": [], "false": 0, "rgbd_found": [],
               "rgbd_false": 0}
        for obj in result.objects:
            i = nearest(scene.parts, obj.branch_3d.centre)
            if i is None:
                rec["false"] += 1
                continue
            entry = {"index": i, "part": names[i], "name": obj.name, "name_2d": obj.name_2d,
                     "3d": pose_error(obj.branch_3d.centre, obj.branch_3d.normal, scene.parts[i]),
                     "fused": pose_error(obj.fused.centre, obj.fused.normal, scene.parts[i])}
            if obj.branch_2d is not None:
                entry["2d"] = pose_error(obj.branch_2d.centre, obj.branch_2d.normal, scene.parts[i])
            rec["found"].append(entry)
        for match in rgbd:
            i = nearest(scene.parts, match.scene_T_part[:3, 3])
            if i is None:
                rec["rgbd_false"] += 1
                continue
            rec["rgbd_found"].append({"index": i, "part": names[i], "name": match.name,
                                      "rgbd": pose_error(match.scene_T_part[:3, 3], match.scene_T_part[:3, 2],
                                                         scene.parts[i])})
        records.append(rec)
        print(f"[{k + 1:2d}/{scenes}] {len(names)} parts, {len(rec['found'])} found, {rec['false']} false, "
              f"{rec['time_ms']:.0f} ms", file=sys.stderr)
    provenance.write_json(RESULTS / "recognition.json", {"scenes": records, "provenance": prov})
    write_table(records, prov)
    write_plot(records)
    return 0


def stats(values: list[float]) -> str:
    """Median / 95th percentile / max, or a dash."""
    if not values:
        return "–"
    v = np.asarray(values)
    return f"{np.median(v):.2f} / {np.percentile(v, 95):.2f} / {v.max():.2f}"


def write_table(records: list[dict], prov: dict) -> None:
    """bench/results/recognition.md."""
    total = sum(len(r["parts"]) for r in records)
    found = [f for r in records for f in r["found"]]
    rgbd = [f for r in records for f in r["rgbd_found"]]
    correct = sum(f["name"] == f["part"] for f in found)
    correct_2d = sum(f["name_2d"] == f["part"] for f in found)
    correct_rgbd = sum(f["name"] == f["part"] for f in rgbd)
    whole = sum(sum(r["in_view"]) for r in records)

    def whole_ok(key: str, name_key: str = "name") -> int:
        return sum(f[name_key] == f["part"] and r["in_view"][f["index"]] for r in records for f in r[key])

    lines = [
        "# Coarse recognition benchmark", "", *provenance.markdown(prov), "",
        f"{len(records)} simulated tabletop scenes, {total} parts (2-4 per scene of {{unwinding_disk, cloth_roll, "
        f"bobbin}}, {sum(r['clutter'] for r in records)} clutter balls), 25° oblique view at ~0.75 m; "
        f"{platform.processor() or platform.machine()}, one core. `python bench/recognition.py`.", "",
        f"{whole} of the parts are wholly inside both images; the others are cut by the image border.", "",
        "| | recognised (right class) | of the parts wholly in view | false detections | position error mm "
        "(median / p95 / max) | orientation error ° (median / p95 / max) |",
        "|---|---|---|---|---|---|",
    ]
    for label, key, items, ok, ok_whole, false in (
            ("2-D only (left image: silhouette, face ellipse, Hu moments)", "2d", found, correct_2d,
             whole_ok("found", "name_2d"), None),
            ("3-D only (stereo cloud: VFH + ICP)", "3d", found, correct, whole_ok("found"),
             sum(r["false"] for r in records)),
            ("fused (face plane from the pair, position from the silhouette)", "fused", found, correct,
             whole_ok("found"), sum(r["false"] for r in records)),
            ("3-D only on a depth camera cloud (RGB-D / PointCloud2 path)", "rgbd", rgbd, correct_rgbd,
             whole_ok("rgbd_found"), sum(r["rgbd_false"] for r in records))):
        pos = [f[key]["position_mm"] for f in items if key in f]
        ang = [f[key]["orientation_deg"] for f in items if key in f]
        lines.append(f"| {label} | {ok}/{total} ({100 * ok / total:.1f} %) | {ok_whole}/{whole} "
                     f"({100 * ok_whole / max(whole, 1):.1f} %) | {'–' if false is None else false} | "
                     f"{stats(pos)} | {stats(ang)} |")
    times = [r["time_ms"] for r in records]
    stages = {s: [r["stage_ms"][s] for r in records] for s in records[0]["stage_ms"]}
    lines += ["", f"Time per scene (stereo pair, all branches): {stats(times)} ms (median / p95 / max); by stage "
              "(median ms): " + ", ".join(f"{s} {np.median(v):.0f}" for s, v in stages.items())
              + f". Depth-cloud path: {stats([r['rgbd_ms'] for r in records])} ms.", ""]
    lines += ["Reference method (paper): fused 0.94 mm / 4.8°, 2-D only 1.3 mm / 9.7°, 3-D only 2.1 mm / 5.0°. "
              "Targets: recognition ≥ 98 %, fused position ≤ 0.5 mm median, orientation ≤ 2° median, ≤ 300 ms "
              "per scene.", ""]
    lines.append("ICP against Open3D's: [icp_open3d.md](icp_open3d.md) (`bench/icp_open3d.py`, needs Open3D).")
    (RESULTS / "recognition.md").write_text("\n".join(lines) + "\n")


def write_plot(records: list[dict]) -> None:
    """Histograms of the position and orientation errors per branch."""
    found = [f for r in records for f in r["found"]]
    rgbd = [f for r in records for f in r["rgbd_found"]]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for key in BRANCHES:
        items = rgbd if key == "rgbd" else found
        pos = [min(f[key]["position_mm"], 20) for f in items if key in f]
        ang = [min(f[key]["orientation_deg"], 20) for f in items if key in f]
        axes[0].hist(pos, bins=40, range=(0, 20), histtype="step", label=key)
        axes[1].hist(ang, bins=40, range=(0, 20), histtype="step", label=key)
    axes[0].set(xlabel="face centre error (mm, clipped at 20)", ylabel="parts", title="position")
    axes[1].set(xlabel="axis error (°, clipped at 20)", title="orientation")
    axes[0].legend()
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    fig.tight_layout()
    fig.savefig(RESULTS / "recognition_errors.png", dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
