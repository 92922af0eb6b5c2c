"""The stereo pairs rendered by Mitsuba 3 and shipped in test/data/mitsuba (bench/mitsuba_family.py) are complete
and consistent: both 8-bit 1280 x 960 images, a stereo.yaml the loader reads, a truth.json with cyl-sim's keys
whose laser planes, stripes, edge points, pose and range agree with each other and with the rig, and the laser
stripes bright in the images where truth and rig put them. Needs no mitsuba (checks the files only)."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from cyl_locator.calibration import StereoRig, load_stereo_yaml

DATA = Path(__file__).resolve().parent / "data" / "mitsuba"
SCENES = sorted(p for p in DATA.glob("scene_*") if p.is_dir())
FILES = ("left.png", "right.png", "stereo.yaml", "truth.json")
# what cyl-sim writes for a scene with a part (cyl_locator/sim/truth.py), and the family's own
SIM_KEYS = {"frame_id", "case", "seed", "part", "laser_on", "laser_lines", "laser", "ambient", "background_distance",
            "sensor_bits", "centre", "normal", "radius", "fillet_radius", "flat_radius", "bore_radius", "length",
            "tilt_deg", "in_view", "lines", "edge_points"}
FAMILY_KEYS = {"renderer", "laser_planes", "conditions", "drawn", "render"}
LASER_KEYS = {"position", "direction", "plane_normals", "cross_angle_deg", "fan_angle_deg"}
# the shipped set covers these conditions (one scene at least each)
COVERED = {"bore", "small_part", "bright_ambient", "periodic_background", "sharp_edge", "cross_30"}
MAX_BYTES = 7_000_000


def check_truth(record: dict, rig: StereoRig) -> None:
    """A truth record is consistent in itself and with the rig: the assertions shared with test_mitsuba_family."""
    assert set(record) >= SIM_KEYS | FAMILY_KEYS, (SIM_KEYS | FAMILY_KEYS) - set(record)
    assert set(record["laser"]) >= LASER_KEYS
    assert record["frame_id"] == "left_camera_optical_frame"
    centre, normal = np.array(record["centre"]), np.array(record["normal"])
    position, aim = np.array(record["laser"]["position"]), np.array(record["laser"]["direction"])
    assert abs(np.linalg.norm(normal) - 1) < 1e-9 and abs(np.linalg.norm(aim) - 1) < 1e-9
    planes = record["laser_planes"]
    assert len(planes) == 2 and record["laser_lines"] == [True, True]
    for plane, listed in zip(planes, record["laser"]["plane_normals"], strict=True):
        n = np.array(plane["normal"])
        assert abs(np.linalg.norm(n) - 1) < 1e-9
        assert np.allclose(n, listed, atol=1e-12)
        assert abs(n @ position - plane["distance"]) < 1e-9  # the planes hold the projector's centre ...
        assert abs(n @ aim) < 1e-9  # ... and its aim, where the lines cross
    n1, n2 = (np.array(p["normal"]) for p in planes)
    assert math.degrees(math.acos(abs(n1 @ n2))) == pytest.approx(90.0, abs=1e-6)  # a cross of two lines at 90°
    cross = record["laser"]["cross_angle_deg"]
    assert cross == 45.0 or 25.0 <= cross <= 35.0 or 55.0 <= cross <= 65.0
    # the part: sizes, range and pose as the family draws them
    assert 0.020 <= record["radius"] <= 0.090
    assert record["flat_radius"] == pytest.approx(record["radius"] - record["fillet_radius"], abs=1e-12)
    assert 0.0002 <= record["fillet_radius"] <= 0.004
    assert record["bore_radius"] == 0 or record["bore_radius"] >= 0.006
    assert 0.29 <= centre[2] <= 0.44
    tilt = math.degrees(math.acos(np.clip(-normal @ rig.viewing_axis(), -1, 1)))
    assert tilt == pytest.approx(record["tilt_deg"], abs=1e-6) and tilt <= 10.0 + 1e-9
    assert record["in_view"] == {"left": True, "right": True}
    # each stripe's trace on the face lies in its light plane and in the face plane; its ends on the flat circle
    for line, plane in zip(record["lines"], planes, strict=True):
        n, d = np.array(plane["normal"]), plane["distance"]
        point, direction = np.array(line["point"]), np.array(line["direction"])
        ends, rim = np.array(line["flat_end_points"]), np.array(line["rim_points"])
        assert len(ends) == 2 and len(rim) == 2
        for p in (point, *ends, *rim):
            assert abs(n @ p - d) < 1e-9 and abs(normal @ (p - centre)) < 1e-9
        assert abs(direction @ n) < 1e-9 and abs(direction @ normal) < 1e-9
        assert np.linalg.norm(ends - centre, axis=1) == pytest.approx([record["flat_radius"]] * 2, abs=1e-9)
        assert np.linalg.norm(rim - centre, axis=1) == pytest.approx([record["radius"]] * 2, abs=1e-9)
    edges = np.array(record["edge_points"])
    assert edges.shape == (4, 3)
    assert np.allclose(edges, np.concatenate([line["flat_end_points"] for line in record["lines"]]))
    # the background stands behind the part, its back end clear
    assert record["background_distance"] > centre[2]


def stripe_points(record: dict, count: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Points on the two stripes across the flat face, clear of the bore, the rim and the crossing, and each
    one's direction across its stripe (in the face)."""
    centre, flat, bore = np.array(record["centre"]), record["flat_radius"], record["bore_radius"]
    normal = np.array(record["normal"])
    out, across = [], []
    for line in record["lines"]:
        a, b = np.array(line["flat_end_points"])
        pts = a + np.linspace(0.08, 0.92, count)[:, None] * (b - a)
        pts = pts[np.linalg.norm(pts - centre, axis=1) > bore + 0.003]
        out.append(pts)
        across.append(np.tile(np.cross(normal, line["direction"]), (len(pts), 1)))
    pts, across = np.concatenate(out), np.concatenate(across)
    planes = record["laser_planes"]
    normal = np.array(record["normal"])
    crossing = np.linalg.solve(np.stack([normal, *(np.array(p["normal"]) for p in planes)]),
                               [normal @ centre, *(p["distance"] for p in planes)])
    keep = np.linalg.norm(pts - crossing, axis=1) > 0.004
    assert np.all(np.linalg.norm(pts[keep] - centre, axis=1) < flat)
    return pts[keep], across[keep]


def window_max(image: np.ndarray, pixels: np.ndarray, half: int = 2) -> np.ndarray:
    """The image's maximum within ±``half`` px of each pixel position."""
    out = []
    for u, v in np.rint(pixels).astype(int):
        out.append(image[max(v - half, 0):v + half + 1, max(u - half, 0):u + half + 1].max())
    return np.array(out, dtype=float)


def test_the_shipped_set_is_there_and_covers_its_conditions():
    assert len(SCENES) == 6, SCENES
    conditions = set()
    for folder in SCENES:
        conditions |= set(json.loads((folder / "truth.json").read_text())["conditions"])
    assert conditions >= COVERED, COVERED - conditions
    assert sum(f.stat().st_size for folder in SCENES for f in folder.iterdir()) < MAX_BYTES


@pytest.mark.parametrize("folder", SCENES, ids=[p.name for p in SCENES])
def test_a_shipped_pair_is_complete_and_consistent(folder: Path):
    assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
    rig = load_stereo_yaml(folder / "stereo.yaml")
    record = json.loads((folder / "truth.json").read_text())
    assert record["renderer"] == "mitsuba3" and record["render"]["spp"] >= 1
    check_truth(record, rig)
    images = {}
    for side in ("left", "right"):
        image = cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED)
        cam = rig.camera(side)
        assert image is not None and image.dtype == np.uint8 and image.shape == (cam.height, cam.width)
        assert (cam.width, cam.height) == (1280, 960)
        images[side] = image
    # the stripes are where truth and the rig put them: brighter there than 8 px to either side
    pts, across = stripe_points(record)
    for side, image in images.items():
        px = rig.project(side, pts)
        step = rig.project(side, pts + 1e-4 * across) - px
        step /= np.linalg.norm(step, axis=1, keepdims=True)
        on = window_max(image, px)
        off = np.maximum(window_max(image, px - 8.0 * step), window_max(image, px + 8.0 * step))
        assert np.median(on) > 1.3 * np.median(off) + 3, (side, np.median(on), np.median(off))
