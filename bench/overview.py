"""Coarse search from the grasp node's overview pose: how far off nominal the recognizer still finds a part.

The simulated cell's camera (the locator's renderer, laser off) at the grasp node's default overview poses
(the expected face seen from 0.5 m, tilted 35° toward the robot; then a quarter turn about it), tried in
turn as the node does until one sees a part in the search range; each part standing on the table 50-110 mm
from its expected spot in six directions. A part counts as found when the object the node would take has
the right class and lies within 5 mm; it is in reach of the fine measurement when that object, whatever
its class, lies inside the detection range (35 mm, 10°) around the truth. One core. Writes
bench/results/overview.md, overview.json (the rows under ``"placements"``) and overview.png.

``make bench`` tries three of the six directions (36 placements, about 3 minutes); ``--full`` all six.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
from pathlib import Path

import cv2
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.recognition.part_views import part_recognizer
from cyl_locator.robot.pick import overview_direction, target_frame, tcp_seeing
from cyl_locator.robot.poses import from_pose_vector
from cyl_locator.sim.camera import SimCamera, SimSettings, settings_in_world
from cyl_locator.sim.scene import load_sim_config

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/overview.py", "cyl_locator/compiled.py",
            "cyl_locator/recognition/", "cyl_locator/robot/pick.py", "cyl_locator/robot/poses.py",
            "cyl_locator/robot/ur_kinematics.py", "cyl_locator/nodes/grasp.py", "cyl_locator/calibration/",
            "cyl_locator/parts.py", "cyl_locator/sim/__init__.py", "cyl_locator/sim/camera.py",
            "cyl_locator/sim/render.py", "cyl_locator/sim/scene.py", "cyl_locator/sim/laser.py",
            "cyl_locator/sim/geometry.py", "cyl_locator/sim/texture.py", "cyl_locator/sim/truth.py",
            "config/handeye.yaml", "config/parts.yaml", "config/sim.yaml", "config/stereo.yaml")
RESULTS = Path(__file__).parent / "results"
EXPECTED_XY = np.array([-0.45, -0.25])  # the grasp node's default expected face position (base, m)
OFFSETS_M = (0.05, 0.07, 0.09, 0.11)
DIRECTIONS_DEG = (0, 60, 120, 180, 240, 300)  # from base +x; the robot stands at about 30°
DISTANCE, TILT_DEG = 0.5, 35.0  # the grasp node's overview_distance and overview_tilt_deg defaults
AZIMUTHS_DEG = (0.0, 90.0)  # and its overview_azimuths_deg: tried in turn
SEARCH_RADIUS_M = 0.15  # search_radius_m
FOUND_WITHIN_M = 0.005
DETECTION_RANGE = (0.035, 10.0)  # m, deg: the grasp node's max_offset_m and max_tilt_deg defaults


def run(directions: tuple[int, ...]) -> list[dict]:
    """One row per part, offset and direction: the grasp node's search over its overview poses in turn."""
    cv2.setNumThreads(1)
    config = load_sim_config()
    tcp_T_camera, _ = load_handeye(config_file("handeye.yaml"))
    recognizer = part_recognizer(config.rig, config.parts)
    rows = []
    for name, part in config.parts.items():
        expected = np.array([*EXPECTED_XY, part.length])  # standing on the table at z = 0
        cameras = [tcp_seeing(config.rig, tcp_T_camera, target_frame(expected, overview_direction(
            expected, np.array([0.0, 0.0, 1.0]), TILT_DEG, azimuth)), DISTANCE) @ tcp_T_camera
            for azimuth in AZIMUTHS_DEG]
        for offset in OFFSETS_M:
            for direction in directions:
                a = np.radians(direction)
                xy = EXPECTED_XY + offset * np.array([np.cos(a), np.sin(a)])
                base_T_face = from_pose_vector([*xy, part.length, 0.0, 0.0, 0.3])
                for k, base_T_camera in enumerate(cameras, start=1):
                    row = _recognise(recognizer, config, name, part, base_T_camera, base_T_face, expected)
                    row["overview"] = k
                    if row["recognised"] is not None:  # the grasp node stops at the first overview finding a part
                        break
                row.update(offset_m=offset, direction_deg=direction)
                rows.append(row)
                print(f"{name:15s} {1000 * offset:4.0f} mm {direction:3d}°  overview {row['overview']}  "
                      f"{row['recognised'] or '-':15s} {row['error_mm']:7.2f} mm", flush=True)
    return rows


def _recognise(recognizer, config, name: str, part, base_T_camera: np.ndarray, base_T_face: np.ndarray,
               expected: np.ndarray) -> dict:
    """Render the part from one overview and recognise: the object nearest the expected spot, in the search range."""
    camera = SimCamera(config, settings_in_world(SimSettings(), base_T_camera, name, base_T_face, part.length))
    capture = camera.capture(laser_on=False)
    result = recognizer.recognize(capture.left, capture.right)
    camera_T_face = np.linalg.inv(base_T_camera) @ base_T_face
    camera_expected = (np.linalg.inv(base_T_camera) @ np.append(expected, 1.0))[:3]
    near = [o for o in result.objects if np.linalg.norm(o.fused.centre - camera_expected) < SEARCH_RADIUS_M]
    row = {"part": name, "recognised": None, "error_mm": float("nan"), "error_deg": float("nan"), "found": False,
           "in_reach": False, "time_ms": sum(result.timings_ms.values())}
    if near:
        o = min(near, key=lambda o: float(np.linalg.norm(o.fused.centre - camera_expected)))
        error = float(np.linalg.norm(o.fused.centre - camera_T_face[:3, 3]))
        tilt = float(np.degrees(np.arccos(np.clip(o.fused.normal @ camera_T_face[:3, 2], -1.0, 1.0))))
        row.update(recognised=o.name, error_mm=1000 * error, error_deg=tilt,
                   found=o.name == name and error < FOUND_WITHIN_M,
                   in_reach=error < DETECTION_RANGE[0] and tilt < DETECTION_RANGE[1])
    return row


def report(rows: list[dict], prov: dict) -> None:
    """Table by part and offset, the position errors of the finds, and a plot of the found share."""
    provenance.write_json(RESULTS / "overview.json", {"placements": rows, "provenance": prov})
    directions = sorted({r["direction_deg"] for r in rows})
    parts = sorted({r["part"] for r in rows})
    lines = ["# Coarse search from the overview pose", "", *provenance.markdown(prov), "",
             f"The cell's camera at the grasp node's default overviews ({DISTANCE} m, tilted {TILT_DEG:.0f}° "
             f"toward the robot, then turned by {AZIMUTHS_DEG[1]:.0f}°, tried in turn), the part standing "
             f"{', '.join(f'{1000 * o:.0f}' for o in OFFSETS_M)} mm off its expected "
             f"spot in {len(directions)} directions ({', '.join(f'{d}°' for d in directions)} from base +x). "
             f"Cells: found (right class within {1000 * FOUND_WITHIN_M:.0f} "
             "mm) and, in brackets, in reach of the fine measurement (nearest object inside the detection range, "
             f"{1000 * DETECTION_RANGE[0]:.0f} mm / {DETECTION_RANGE[1]:.0f}°). `python bench/overview.py`.", "",
             "| part | " + " | ".join(f"{1000 * o:.0f} mm" for o in OFFSETS_M) + " | error mm (median / max) |",
             "|---|" + "---|" * (len(OFFSETS_M) + 1)]
    for name in parts:
        cells = []
        for offset in OFFSETS_M:
            subset = [r for r in rows if r["part"] == name and r["offset_m"] == offset]
            cells.append(f"{sum(r['found'] for r in subset)} ({sum(r['in_reach'] for r in subset)})/{len(subset)}")
        errors = [r["error_mm"] for r in rows if r["part"] == name and r["found"]]
        stats = f"{np.median(errors):.2f} / {max(errors):.2f}" if errors else "–"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {stats} |")
    misses = [r for r in rows if not r["found"]]
    lines += ["", "Misses (part, offset, direction from base +x: what was recognised, error):", ""]
    lines += [f"- {r['part']} {1000 * r['offset_m']:.0f} mm at {r['direction_deg']}° (overview {r['overview']}): "
              f"{r['recognised'] or 'nothing'}" + (f", {r['error_mm']:.1f} mm" if r["recognised"] else "")
              for r in misses] or ["- none"]
    second = [r for r in rows if r["overview"] > 1]
    lines += ["", f"The second overview was needed {len(second)} times and found {sum(r['found'] for r in second)} "
              f"of those parts. Time per recognition: {np.median([r['time_ms'] for r in rows]):.0f} ms median."]
    (RESULTS / "overview.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(figsize=(6, 4))
    for name in parts:
        share = [np.mean([r["found"] for r in rows if r["part"] == name and r["offset_m"] == o]) for o in OFFSETS_M]
        ax.plot([1000 * o for o in OFFSETS_M], share, marker="o", label=name)
    ax.set(xlabel="offset from the expected spot (mm)", ylabel="found", ylim=(-0.05, 1.05),
           title="coarse search from the default overview pose")
    ax.legend()
    fig.tight_layout()
    fig.savefig(RESULTS / "overview.png", dpi=100)


def main() -> int:
    """Run and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="all six directions (72 placements)")
    full = parser.parse_args().full
    prov = provenance.record(__file__, MEASURES)
    report(run(DIRECTIONS_DEG if full else DIRECTIONS_DEG[::2]), prov)
    print((RESULTS / "overview.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
