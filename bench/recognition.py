"""Coarse-recognition benchmark: which part, where and how turned, per branch, on simulated tabletop scenes.

60 scenes (2-4 parts of the part table, 0-3 clutter balls, parts at least 3 cm apart, tilted up to 15°,
seen from 25° off the table normal; occlusion where it happens). For each scene: the stereo pair (laser off)
through the full recogniser (2-D, 3-D and fused results), and the 3-D branch alone on an RGB-D-like depth
cloud of the same scene. One core. With Open3D importable (optional, e.g. ``pip install open3d`` in a
separate venv with PYTHONPATH pointing here), our ICP and Open3D's are compared on the same clusters and
starts. Writes bench/results/recognition.md, recognition.json and recognition_errors.png.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import platform
import sys
import time
from pathlib import Path

import cv2
import matplotlib
import numpy as np
from scipy.spatial import cKDTree

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.calibration import load_rig
from cyl_locator.paths import config_file
from cyl_locator.recognition.cloud_filters import estimate_normals
from cyl_locator.recognition.icp import icp
from cyl_locator.recognition.recognize import Settings, coarse_align, recognize
from cyl_locator.sim.scene import load_parts
from cyl_locator.sim.tabletop import DepthCamera, depth_cloud, random_scene, simulator_recognizer
from cyl_locator.sim.tabletop_render import render_tabletop

RESULTS = Path(__file__).parent / "results"
SCENES = int(os.environ.get("BENCH_SCENES", "60"))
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


def main() -> int:
    """Render, recognise, score and write the results."""
    cv2.setNumThreads(1)
    rig = load_rig(config_file("stereo.yaml"))
    parts = load_parts()
    recognizer = simulator_recognizer(rig, parts)
    camera = DepthCamera()
    rng = np.random.default_rng(20261212)
    records, icp_pairs = [], []
    for k in range(SCENES):
        scene, names = random_scene(parts, rng, n_parts=int(rng.integers(2, 5)), n_clutter=int(rng.integers(0, 4)),
                                    spread=0.14)
        left, right = render_tabletop(rig, scene, rng)
        result = recognizer.recognize(left, right)
        cloud, _ = depth_cloud(scene, camera, rng)
        start = time.perf_counter()
        seg, rgbd = recognize(cloud, recognizer.database)
        rgbd_ms = 1000 * (time.perf_counter() - start)
        rec = {"scene": k, "parts": names, "clutter": len(scene.clutter), "time_ms": sum(result.timings_ms.values()),
               "stage_ms": result.timings_ms, "rgbd_ms": rgbd_ms, "found": [], "false": 0, "rgbd_found": [],
               "rgbd_false": 0}
        for obj in result.objects:
            i = nearest(scene.parts, obj.branch_3d.centre)
            if i is None:
                rec["false"] += 1
                continue
            entry = {"part": names[i], "name": obj.name, "name_2d": obj.name_2d,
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
            rec["rgbd_found"].append({"part": names[i], "name": match.name,
                                      "rgbd": pose_error(match.scene_T_part[:3, 3], match.scene_T_part[:3, 2],
                                                         scene.parts[i])})
        records.append(rec)
        if k < 10:
            icp_pairs += icp_cases(seg, rgbd, scene, names, recognizer.database)
        print(f"[{k + 1:2d}/{SCENES}] {len(names)} parts, {len(rec['found'])} found, {rec['false']} false, "
              f"{rec['time_ms']:.0f} ms", file=sys.stderr)
    comparison = compare_icp(icp_pairs)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "recognition.json").write_text(json.dumps({"scenes": records, "icp": comparison}, indent=1) + "\n")
    write_table(records, comparison)
    write_plot(records)
    return 0


def icp_cases(seg, matches: list, scene, names: list[str], database) -> list[dict]:
    """Per recognised cluster: its points, its template and the coarse start, for the ICP comparison."""
    cases = []
    for match in matches:
        i = nearest(scene.parts, match.scene_T_part[:3, 3])
        if i is None or names[i] != match.name:
            continue
        pts = seg.points[match.cluster.index]
        template = database.templates[match.template]
        coarse = coarse_align(pts, estimate_normals(pts, 16), template.points, template.normals,
                              cKDTree(template.points), Settings(), np.random.default_rng(0))
        cases.append({"source": pts, "target": template.points, "target_normals": template.normals,
                      "init": coarse.transform, "sensor_T_part": template.sensor_T_part, "placed": scene.parts[i]})
    return cases


def compare_icp(cases: list[dict]) -> dict:
    """Our point-to-plane ICP against Open3D's on the same clouds and starts (if Open3D is importable)."""
    try:
        import open3d as o3d  # noqa: PLC0415 (optional, benchmark only)
    except ImportError:
        return {"open3d": None, "cases": len(cases)}
    out = {"open3d": o3d.__version__, "cases": len(cases), "ours": [], "open3d_icp": []}
    for case in cases:
        start = time.perf_counter()
        ours = icp(case["source"], case["target"], case["init"], 0.008, 30, "plane", case["target_normals"])
        ours_ms = 1000 * (time.perf_counter() - start)
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(case["source"]))
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(case["target"]))
        tgt.normals = o3d.utility.Vector3dVector(case["target_normals"])
        start = time.perf_counter()
        theirs = o3d.pipelines.registration.registration_icp(
            src, tgt, 0.008, case["init"], o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30))
        theirs_ms = 1000 * (time.perf_counter() - start)
        for key, transform, fitness, rmse, ms in (
                ("ours", ours.transform, ours.fitness, ours.rmse, ours_ms),
                ("open3d_icp", np.asarray(theirs.transformation), theirs.fitness, theirs.inlier_rmse, theirs_ms)):
            part = np.linalg.inv(transform) @ case["sensor_T_part"]
            out[key].append({"fitness": fitness, "rmse_mm": 1000 * rmse, "time_ms": ms,
                             **pose_error(part[:3, 3], part[:3, 2], case["placed"])})
    return out


def stats(values: list[float]) -> str:
    """Median / 95th percentile / max, or a dash."""
    if not values:
        return "–"
    v = np.asarray(values)
    return f"{np.median(v):.2f} / {np.percentile(v, 95):.2f} / {v.max():.2f}"


def write_table(records: list[dict], comparison: dict) -> None:
    """bench/results/recognition.md."""
    total = sum(len(r["parts"]) for r in records)
    found = [f for r in records for f in r["found"]]
    rgbd = [f for r in records for f in r["rgbd_found"]]
    correct = sum(f["name"] == f["part"] for f in found)
    correct_2d = sum(f["name_2d"] == f["part"] for f in found)
    correct_rgbd = sum(f["name"] == f["part"] for f in rgbd)
    lines = [
        "# Coarse recognition benchmark", "",
        f"{len(records)} simulated tabletop scenes, {total} parts (2-4 per scene of {{unwinding_disk, cloth_roll, "
        f"bobbin}}, {sum(r['clutter'] for r in records)} clutter balls), 25° oblique view at ~0.75 m; "
        f"{platform.processor() or platform.machine()}, one core. `python bench/recognition.py`.", "",
        "| | recognised (right class) | false detections | position error mm (median / p95 / max) | "
        "orientation error ° (median / p95 / max) |",
        "|---|---|---|---|---|",
    ]
    for label, key, items, ok, false in (
            ("2-D only (left image: silhouette, face ellipse, Hu moments)", "2d", found, correct_2d, None),
            ("3-D only (stereo cloud: VFH + ICP)", "3d", found, correct, sum(r["false"] for r in records)),
            ("fused (face plane from the pair, position from the silhouette)", "fused", found, correct,
             sum(r["false"] for r in records)),
            ("3-D only on a depth camera cloud (RGB-D / PointCloud2 path)", "rgbd", rgbd, correct_rgbd,
             sum(r["rgbd_false"] for r in records))):
        pos = [f[key]["position_mm"] for f in items if key in f]
        ang = [f[key]["orientation_deg"] for f in items if key in f]
        lines.append(f"| {label} | {ok}/{total} ({100 * ok / total:.1f} %) | {'–' if false is None else false} | "
                     f"{stats(pos)} | {stats(ang)} |")
    times = [r["time_ms"] for r in records]
    stages = {s: [r["stage_ms"][s] for r in records] for s in records[0]["stage_ms"]}
    lines += ["", f"Time per scene (stereo pair, all branches): {stats(times)} ms (median / p95 / max); by stage "
              "(median ms): " + ", ".join(f"{s} {np.median(v):.0f}" for s, v in stages.items())
              + f". Depth-cloud path: {stats([r['rgbd_ms'] for r in records])} ms.", ""]
    lines += ["Reference method (paper): fused 0.94 mm / 4.8°, 2-D only 1.3 mm / 9.7°, 3-D only 2.1 mm / 5.0°. "
              "Targets: recognition ≥ 98 %, fused position ≤ 0.5 mm median, orientation ≤ 2° median, ≤ 300 ms "
              "per scene.", ""]
    if comparison.get("open3d"):
        lines += [f"ICP against Open3D {comparison['open3d']} (point-to-plane, same {comparison['cases']} "
                  "clusters, templates and coarse starts, 8 mm correspondences, 30 iterations):", "",
                  "| | fitness (median) | RMSE mm (median) | part position mm | part axis ° | time ms |",
                  "|---|---|---|---|---|---|"]
        for key, label in (("ours", "cyl_locator icp"), ("open3d_icp", "Open3D registration_icp")):
            rows = comparison[key]
            lines.append(f"| {label} | {np.median([r['fitness'] for r in rows]):.3f} | "
                         f"{np.median([r['rmse_mm'] for r in rows]):.3f} | {stats([r['position_mm'] for r in rows])} | "
                         f"{stats([r['orientation_deg'] for r in rows])} | {stats([r['time_ms'] for r in rows])} |")
    else:
        lines.append("ICP against Open3D: not run here (Open3D not importable; see the module docstring).")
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
