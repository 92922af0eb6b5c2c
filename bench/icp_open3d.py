"""Our ICP against Open3D's on the same clusters, templates and starts (benchmark only; needs Open3D).

Open3D is not a dependency of the package. Run in a separate venv that has it::

    python3.11 -m venv /tmp/o3d && /tmp/o3d/bin/pip install open3d numpy==1.26.4 scipy opencv-python-headless pyyaml
    PYTHONPATH=. /tmp/o3d/bin/python bench/icp_open3d.py

Clusters: the parts recognised in 15 simulated tabletop scenes (depth camera), each with its template and
the coarse alignment of ``recognize.coarse_align``; both ICPs run point-to-plane with 8 mm correspondences
and 30 iterations from that start. One core. Writes bench/results/icp_open3d.md.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from cyl_locator.parts import load_parts
from cyl_locator.recognition.cloud_filters import estimate_normals
from cyl_locator.recognition.icp import icp
from cyl_locator.recognition.part_views import DepthCamera, part_templates
from cyl_locator.recognition.recognize import Settings, coarse_align, recognize
from cyl_locator.sim.tabletop import depth_cloud, random_scene

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/icp_open3d.py", "cyl_locator/recognition/", "cyl_locator/robot/poses.py", "cyl_locator/parts.py",
            "cyl_locator/sim/tabletop.py", "config/parts.yaml")
RESULTS = Path(__file__).parent / "results"
SCENES = 15
MAX_CORR, ITERATIONS = 0.008, 30


def errors(transform: np.ndarray, sensor_T_part: np.ndarray, placed) -> tuple[float, float]:
    """Part position (mm) and axis (deg) errors of template_T_cluster."""
    part = np.linalg.inv(transform) @ sensor_T_part
    return (1000 * float(np.linalg.norm(part[:3, 3] - placed.pose.centre)),
            float(np.degrees(np.arccos(np.clip(part[:3, 2] @ placed.pose.normal, -1, 1)))))


def main() -> int:
    """Build the cases, run both ICPs, write the table."""
    prov = provenance.record(__file__, MEASURES)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    parts = load_parts()
    camera = DepthCamera()
    database = part_templates(parts, camera, 0.003)
    rng = np.random.default_rng(7)
    rows = {"cyl_locator icp": [], f"Open3D {o3d.__version__} registration_icp": []}
    for _ in range(SCENES):
        scene, names = random_scene(parts, rng, n_parts=3, n_clutter=2)
        cloud, _ = depth_cloud(scene, camera, rng)
        seg, matches = recognize(cloud, database)
        for match in matches:
            d = [np.linalg.norm(p.pose.centre - match.scene_T_part[:3, 3]) for p in scene.parts]
            if min(d) > 0.03 or names[int(np.argmin(d))] != match.name:
                continue
            placed = scene.parts[int(np.argmin(d))]
            pts = seg.points[match.cluster.index]
            template = database.templates[match.template]
            start = coarse_align(pts, estimate_normals(pts, 16), template.points, template.normals,
                                 cKDTree(template.points), Settings(), np.random.default_rng(0)).transform
            t0 = time.perf_counter()
            ours = icp(pts, template.points, start, MAX_CORR, ITERATIONS, "plane", template.normals)
            t1 = time.perf_counter()
            target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template.points))
            target.normals = o3d.utility.Vector3dVector(template.normals)
            theirs = o3d.pipelines.registration.registration_icp(
                o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)), target, MAX_CORR, start,
                o3d.pipelines.registration.TransformationEstimationPointToPlane(),
                o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=ITERATIONS))
            t2 = time.perf_counter()
            for key, transform, fitness, rmse, ms in (
                    ("cyl_locator icp", ours.transform, ours.fitness, ours.rmse, 1000 * (t1 - t0)),
                    (f"Open3D {o3d.__version__} registration_icp", np.asarray(theirs.transformation),
                     theirs.fitness, theirs.inlier_rmse, 1000 * (t2 - t1))):
                rows[key].append((fitness, 1000 * rmse, *errors(transform, template.sensor_T_part, placed), ms))
    lines = ["# ICP: ours against Open3D's", "", *provenance.markdown(prov), "",
             f"{len(next(iter(rows.values())))} clusters (parts recognised in {SCENES} simulated tabletop scenes, "
             f"depth camera), each from the same coarse start, point-to-plane, {1000 * MAX_CORR:.0f} mm "
             f"correspondences, {ITERATIONS} iterations, one core. `PYTHONPATH=. python bench/icp_open3d.py` "
             "(needs Open3D).", "",
             "| | fitness (median) | RMSE mm (median) | part position mm (median / p95 / max) | "
             "part axis ° (median / p95 / max) | time ms (median / p95 / max) |", "|---|---|---|---|---|---|"]
    for key, values in rows.items():
        v = np.array(values)

        def stats(col: int, v: np.ndarray = v) -> str:
            return f"{np.median(v[:, col]):.3f} / {np.percentile(v[:, col], 95):.3f} / {v[:, col].max():.3f}"

        lines.append(f"| {key} | {np.median(v[:, 0]):.3f} | {np.median(v[:, 1]):.3f} | {stats(2)} | {stats(3)} | "
                     f"{stats(4)} |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "icp_open3d.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
