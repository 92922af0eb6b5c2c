"""3-D recognition on simulated tabletop scenes with ground truth: several parts, clutter, occlusion."""

import numpy as np
import pytest

from cyl_locator.parts import load_parts
from cyl_locator.recognition.part_views import DepthCamera, part_templates
from cyl_locator.recognition.recognize import recognize
from cyl_locator.robot.poses import rotation_matrix
from cyl_locator.sim.tabletop import (
    Placed,
    Tabletop,
    depth_cloud,
    random_scene,
    standing_pose,
)

PARTS = load_parts()
CAMERA = DepthCamera()


@pytest.fixture(scope="module")
def database():
    return part_templates(PARTS, CAMERA, 0.003)


def errors(match, placed) -> tuple[float, float]:
    """Face-centre error (mm) and axis error (deg) of a match against a placed part."""
    position = np.linalg.norm(match.scene_T_part[:3, 3] - placed.pose.centre) * 1000
    axis = np.degrees(np.arccos(np.clip(match.scene_T_part[:3, 2] @ placed.pose.normal, -1, 1)))
    return position, axis


def paired(matches, scene):
    """Each placed part with the match whose face centre is within 2 cm of it (or None)."""
    return [(placed, next((m for m in matches if np.linalg.norm(m.scene_T_part[:3, 3] - placed.pose.centre) < 0.02),
                          None)) for placed in scene.parts]


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_every_part_of_a_cluttered_scene_is_recognised_and_located(database, seed):
    rng = np.random.default_rng(seed)
    scene, names = random_scene(PARTS, rng, n_parts=3, n_clutter=2)
    points, _ = depth_cloud(scene, CAMERA, rng)
    _, matches = recognize(points, database)
    assert len(matches) == 3  # the two clutter balls are not reported
    for (placed, match), name in zip(paired(matches, scene), names, strict=True):
        assert match is not None and match.name == name
        position, axis = errors(match, placed)
        # measured on these scenes: position 0.02-0.3 mm, axis 0.01-0.1°
        assert position < 1.0 and axis < 0.5 and match.fitness > 0.95


def test_a_partly_hidden_part_is_still_recognised(database):
    tilt = np.deg2rad(25.0)
    normal = rotation_matrix([tilt, 0.0, 0.0]) @ np.array([0.0, 0.0, -1.0])
    d = float(normal @ [0.0, 0.0, 0.75])
    ey = np.cross(normal, [1.0, 0.0, 0.0])
    centre = np.array([0.0, 0.0, 0.75])
    bobbin = Placed(PARTS["bobbin"], standing_pose(normal, d, centre, PARTS["bobbin"], np.zeros(3)))
    # a cloth roll 16 cm nearer the camera along the table hides the lower part of the bobbin
    roll = Placed(PARTS["cloth_roll"], standing_pose(normal, d, centre + 0.16 * ey, PARTS["cloth_roll"],
                                                      np.zeros(3)))
    rng = np.random.default_rng(5)
    points, label = depth_cloud(Tabletop([bobbin, roll], [], normal, d), CAMERA, rng)
    _, alone_label = depth_cloud(Tabletop([bobbin], [], normal, d), CAMERA, rng)
    hidden = 1 - np.count_nonzero(label == 0) / np.count_nonzero(alone_label == 0)
    assert 0.25 < hidden < 0.4
    _, matches = recognize(points, database)
    (_, found_bobbin), (_, found_roll) = paired(matches, Tabletop([bobbin, roll], [], normal, d))
    assert found_bobbin is not None and found_bobbin.name == "bobbin"
    assert found_roll is not None and found_roll.name == "cloth_roll"
    position, axis = errors(found_bobbin, bobbin)
    assert position < 2.0 and axis < 1.0


def test_a_scene_without_parts_recognises_nothing(database):
    rng = np.random.default_rng(7)
    scene, _ = random_scene(PARTS, rng, n_parts=0, n_clutter=3)
    points, _ = depth_cloud(scene, CAMERA, rng)
    seg, matches = recognize(points, database)
    assert len(seg.clusters) == 3 and matches == []
