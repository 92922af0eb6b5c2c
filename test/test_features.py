"""SIFT tracking of a part between two frames of a moving scene."""

import numpy as np
import pytest

from cyl_locator.parts import load_parts
from cyl_locator.recognition.contours import silhouettes
from cyl_locator.recognition.features import FeatureTracker
from cyl_locator.sim.scene import Pose
from cyl_locator.sim.tabletop import Placed, Sphere, Tabletop, random_scene
from cyl_locator.sim.tabletop_render import render_tabletop

PARTS = load_parts()
SHIFT = np.array([0.006, -0.004, 0.003])  # the scene moves 7.8 mm relative to the camera


@pytest.fixture(scope="module")
def frames(sim_config):
    rng = np.random.default_rng(0)
    scene, _ = random_scene(PARTS, rng, spread=0.14)
    first, _ = render_tabletop(sim_config.rig, scene, rng)
    moved = Tabletop([Placed(p.part, Pose(p.pose.centre + SHIFT, p.pose.normal, p.pose.roll)) for p in scene.parts],
                     [Sphere(c.centre + SHIFT, c.radius) for c in scene.clutter], scene.table_normal,
                     scene.table_d + float(scene.table_normal @ SHIFT))
    second, _ = render_tabletop(sim_config.rig, moved, rng)
    empty, _ = render_tabletop(sim_config.rig, Tabletop([], [], scene.table_normal, scene.table_d), rng)
    return scene, first, second, empty


def test_each_part_is_tracked_to_where_it_moved(sim_config, frames):
    scene, first, second, empty = frames
    rig = sim_config.rig
    outlines = silhouettes(first)
    for placed in scene.parts:
        before = rig.project("left", placed.pose.centre[None])[0]
        after = rig.project("left", (placed.pose.centre + SHIFT)[None])[0]
        outline = min(outlines, key=lambda o: np.linalg.norm(o.mean(axis=0) - before))
        tracker = FeatureTracker(first, outline)
        track = tracker.track(second)
        # measured: 0.05-0.5 px for moves of 15-25 px
        assert track is not None and track.inliers > 100
        assert np.linalg.norm(track.map(before[None])[0] - after) < 0.8 < np.linalg.norm(after - before)
        assert tracker.track(empty) is None  # the part is gone: nothing to follow
