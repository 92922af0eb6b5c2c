"""Simulator benchmark: render time per 1280x960 pair and stripe-position agreement with the analytics.

Writes bench/results/sim_render.md. Run with ``make bench``.
"""

import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import scipy
from scipy.ndimage import map_coordinates

from cyl_locator.sim.laser import plane_trace
from cyl_locator.sim.render import Renderer, expose_pair
from cyl_locator.sim.scenarios import random_scene
from cyl_locator.sim.scene import load_sim_config

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/sim_render.py", "cyl_locator/compiled.py",
            "cyl_locator/sim/__init__.py", "cyl_locator/sim/render.py",
            "cyl_locator/sim/scene.py", "cyl_locator/sim/scenarios.py", "cyl_locator/sim/laser.py",
            "cyl_locator/sim/geometry.py", "cyl_locator/sim/texture.py", "cyl_locator/sim/truth.py",
            "cyl_locator/recognition/part_model.py", "cyl_locator/calibration/rig.py",
            "cyl_locator/calibration/distortion.py", "cyl_locator/calibration/lens_kernels.py",
            "cyl_locator/parts.py", "config/sim.yaml", "config/stereo.yaml", "config/parts.yaml")
OUT = Path(__file__).parent / "results" / "sim_render.md"


def stripe_offsets(image: np.ndarray, rig, side: str, scene, line: int) -> np.ndarray:
    """Centroid offsets (px) of a rendered stripe across its analytic projection on the flat face."""
    point, direction = plane_trace(scene.laser, line, scene.pose.centre, scene.pose.normal)
    point = point + direction * (direction @ (scene.pose.centre - point))
    part = scene.part
    inner = max(0.2 * part.flat_radius, part.bore_radius + 0.003)  # off the junction and the bore edge
    s = np.linspace(inner, 0.85 * part.flat_radius, 20)
    s = np.concatenate([s, -s])
    pts = point + s[:, None] * direction
    # keep samples that are on the face in this view and lit (not outside the fan)
    px = rig.project(side, pts)
    ahead = rig.project(side, pts + 1e-4 * direction)
    t = (ahead - px) / np.linalg.norm(ahead - px, axis=1, keepdims=True)
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    k = np.arange(-6.0, 6.0 + 1e-9, 0.25)
    c = px[:, None, :] + k[None, :, None] * n[:, None, :]
    v = map_coordinates(image, [c[..., 1].ravel(), c[..., 0].ravel()], order=1).reshape(c.shape[:2])
    ok = v.max(axis=1) > 0.2 * v.max()
    return ((v * k).sum(axis=1) / np.maximum(v.sum(axis=1), 1e-12))[ok]


def main() -> int:
    """Run the benchmark and write the table."""
    prov = provenance.record(__file__, MEASURES)
    cv2.setNumThreads(1)
    config = load_sim_config()
    rig = config.rig
    renderer = Renderer(rig, config.template.sensor.supersample)
    start = time.perf_counter()
    renderer.pixel_rays("left")
    renderer.pixel_rays("right")
    ray_time = time.perf_counter() - start
    rng = np.random.default_rng(2026)
    render_times, expose_times, clean, speckled = [], [], [], []
    for i in range(6):
        scene = random_scene(config, rng, seed=1000 + i)
        t0 = time.perf_counter()
        pair = renderer.render(scene)
        t1 = time.perf_counter()
        expose_pair(pair, scene)
        t2 = time.perf_counter()
        render_times.append(t1 - t0)
        expose_times.append(t2 - t1)
        smooth = renderer.render(scene.with_(laser=replace(scene.laser, speckle_contrast=0.0)))
        for side in ("left", "right"):
            for line in (0, 1):
                clean.append(stripe_offsets(smooth[side].laser[line], rig, side, scene, line))
                speckled.append(stripe_offsets(pair[side].laser[line], rig, side, scene, line))
        print(f"scene {i}: {scene.part.name}, render {t1 - t0:.2f} s", file=sys.stderr)
    clean_all, speckled_all = np.abs(np.concatenate(clean)), np.abs(np.concatenate(speckled))
    lines = [
        "# Simulator benchmark",
        "",
        *provenance.markdown(prov),
        "",
        f"{platform.machine()}, NumPy {np.__version__}, OpenCV {cv2.__version__}, SciPy {scipy.__version__}; one "
        "OpenCV thread.",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| pixel-ray cache, both cameras (once per rig) | {ray_time:.2f} s |",
        f"| render (ray cast + shade), 1280x960 pair, median of 6 | {np.median(render_times):.2f} s |",
        f"| render, max of 6 | {np.max(render_times):.2f} s |",
        f"| expose (noise, quantisation), pair, median | {1000 * np.median(expose_times):.0f} ms |",
        f"| stripe centre vs analytic projection, no speckle: median / max | "
        f"{np.median(clean_all):.3f} / {clean_all.max():.3f} px ({clean_all.size} samples) |",
        f"| same with speckle (single samples): median / max | "
        f"{np.median(speckled_all):.3f} / {speckled_all.max():.3f} px |",
        "",
        "Stripe samples: 40 per line and camera on the flat face (20-85 % of the flat radius, 3 mm off a bore),",
        "centroid across the stripe of the rendered laser radiance before sensor noise.",
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
