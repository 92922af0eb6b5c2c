from dataclasses import replace

import numpy as np
import pytest

from cyl_locator.sim.geometry import BACKGROUND, BORE, FACE, FILLET, SIDE, cast
from cyl_locator.sim.scene import Pose


@pytest.fixture(scope="module")
def tilted(sim_config):
    scene = sim_config.scene("bobbin")
    normal = scene.pose.normal + np.array([0.12, 0.05, 0.0])
    return scene.with_(pose=Pose(centre=scene.pose.centre, normal=normal / np.linalg.norm(normal), roll=0.3))


def face_frame_coords(scene, points):
    return (points - scene.pose.centre) @ scene.pose.frame().T


def rays_at(points):
    d = points
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_face_hits_lie_on_the_face_plane(tilted):
    ex, ey, _ = tilted.pose.frame()
    rng = np.random.default_rng(0)
    r = rng.uniform(tilted.part.bore_radius + 1e-3, tilted.part.flat_radius - 1e-3, 200)
    a = rng.uniform(0, 2 * np.pi, 200)
    targets = tilted.pose.centre + r[:, None] * (np.cos(a)[:, None] * ex + np.sin(a)[:, None] * ey)
    hits = cast(np.zeros(3), rays_at(targets), tilted.part, tilted.pose, tilted.background)
    assert np.all(hits.surface == FACE)
    np.testing.assert_allclose(hits.point, targets, atol=1e-12)
    np.testing.assert_allclose(hits.normal, np.tile(tilted.pose.normal, (200, 1)), atol=1e-12)


def test_rounded_edge_hits_lie_on_the_torus(tilted):
    part = tilted.part
    ex, ey, ez = tilted.pose.frame()
    # points on the quarter torus, seen from the camera only where they face it
    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    phi = np.linspace(0.05, 1.5, 12)
    aa, pp = np.meshgrid(a, phi)
    rho = part.flat_radius + part.fillet_radius * np.sin(pp.ravel())
    z = -part.fillet_radius + part.fillet_radius * np.cos(pp.ravel())
    radial = np.cos(aa.ravel())[:, None] * ex + np.sin(aa.ravel())[:, None] * ey
    targets = tilted.pose.centre + rho[:, None] * radial + z[:, None] * ez
    hits = cast(np.zeros(3), rays_at(targets), part, tilted.pose, tilted.background)
    fillet = hits.surface == FILLET
    assert fillet.mean() > 0.6  # the far side of the edge is hidden behind the face
    loc = face_frame_coords(tilted, hits.point[fillet])
    tube = np.hypot(np.hypot(loc[:, 0], loc[:, 1]) - part.flat_radius, loc[:, 2] + part.fillet_radius)
    np.testing.assert_allclose(tube, part.fillet_radius, atol=1e-7)  # grazing rays: within 0.1 µm
    # visible targets are hit where they are
    visible = np.linalg.norm(hits.point - targets, axis=1) < 1e-7
    assert visible[fillet].mean() > 0.9
    np.testing.assert_allclose(np.linalg.norm(hits.normal[fillet], axis=1), 1.0)


def test_side_and_bore_and_background(tilted):
    part = tilted.part
    ex, _, ez = tilted.pose.frame()
    # a point on the side surface facing the camera (the side tilted toward the camera)
    side_pt = tilted.pose.centre - part.radius * ex - 0.02 * ez
    bore_axis = tilted.pose.centre - 0.001 * ez
    far_background = np.array([0.3, 0.25, 1.0])
    hits = cast(np.zeros(3), rays_at(np.stack([side_pt, bore_axis, far_background])), part, tilted.pose,
                tilted.background)
    assert hits.surface[0] == SIDE
    np.testing.assert_allclose(hits.point[0], side_pt, atol=1e-12)
    assert hits.surface[1] in (BORE, BACKGROUND)
    assert hits.t[1] > np.linalg.norm(bore_axis) - 1e-9
    assert hits.surface[2] == BACKGROUND
    n, d = tilted.background.plane()
    assert hits.point[2] @ n == pytest.approx(d, abs=1e-12)


def test_bore_wall_is_hit_inside_the_bore(sim_config):
    scene = sim_config.scene("bobbin")
    part = scene.part
    ex, _, ez = scene.pose.frame()
    # a wall point deep in the bore, on the side away from the camera's line of sight
    targets = scene.pose.centre + np.array([s * part.bore_radius * ex - 0.004 * ez for s in (-1.0, 1.0)])
    hits = cast(np.zeros(3), rays_at(targets), part, scene.pose, scene.background)
    walls = hits.surface == BORE
    assert walls.any()
    loc = face_frame_coords(scene, hits.point[walls])
    np.testing.assert_allclose(np.hypot(loc[:, 0], loc[:, 1]), part.bore_radius, atol=1e-12)


def test_no_part_sees_only_background(sim_config):
    scene = sim_config.scene("cloth_roll").with_(part=None)
    hits = cast(np.zeros(3), rays_at(np.array([scene.pose.centre])), None, scene.pose, scene.background)
    assert hits.surface[0] == BACKGROUND


def test_part_in_front_of_background_hides_it(sim_config):
    scene = sim_config.scene("cloth_roll")
    moved = replace(scene.background, distance=scene.pose.centre[2] + 0.1)
    hits = cast(np.zeros(3), rays_at(np.array([scene.pose.centre])), scene.part, scene.pose, moved)
    assert hits.surface[0] == FACE
