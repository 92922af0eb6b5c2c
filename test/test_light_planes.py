"""Light planes: the online refinement from measurements' face lines, and this frame's planes against the truth."""

import numpy as np

from cyl_locator.calibration.laser_planes import plane_from_normal
from cyl_locator.locate.config import LocatorConfig
from cyl_locator.locate.light_planes import OnlineLightPlanes
from cyl_locator.locate.pipeline import locate
from cyl_locator.sim.render import expose_pair
from cyl_locator.sim.scenarios import random_scene
from cyl_locator.sim.truth import ground_truth

TRUE = (plane_from_normal(np.array([0.70, -0.71, -0.06]), np.array([0.06, 0.0, 0.0])),
        plane_from_normal(np.array([0.71, 0.70, 0.08]), np.array([0.06, 0.0, 0.0])))


def face_lines(distance: float, tilt: np.ndarray, shift: float = 0.0) -> list[np.ndarray]:
    """The two face lines (each two points, (2, 3)) where a face plane at ``distance`` meets the light planes."""
    normal = np.array([tilt[0], tilt[1], -1.0]) / np.linalg.norm([tilt[0], tilt[1], -1.0])
    out = []
    for plane in TRUE:
        direction = np.cross(normal, plane.normal)
        direction /= np.linalg.norm(direction)
        A = np.stack([normal, plane.normal, direction])
        point = np.linalg.solve(A, [normal @ [0, 0, distance], plane.distance, 0.0])
        point = point + shift * np.cross(direction, normal)
        out.append(np.stack([point - 0.03 * direction, point + 0.03 * direction]))
    return out


def test_the_online_planes_converge_once_the_lines_span_depth():
    online = OnlineLightPlanes()
    rng = np.random.default_rng(3)
    assert online.add(face_lines(0.35, np.zeros(2))) and online.add(face_lines(0.352, np.zeros(2)))
    assert online.planes() == ()  # 2 mm of depth: not enough spread
    for _ in range(8):
        lines = face_lines(rng.uniform(0.3, 0.42), rng.uniform(-0.15, 0.15, 2))
        assert online.add(lines[::-1] if rng.random() < 0.5 else lines)  # either order goes to the right plane
    planes = online.planes()
    assert len(planes) == 2 and online.state()["ready"] == 2
    for got, want in zip(planes, TRUE, strict=True):
        assert abs(got.normal @ want.normal) > np.cos(np.radians(1e-4)) and abs(got.distance - want.distance) < 1e-7
    assert not online.add(face_lines(0.36, np.zeros(2), shift=0.005))  # 5 mm off both planes: the laser moved
    assert online.state()["rejected"] == 1
    online.reset()
    assert online.planes() == () and online.state() == {"lines": [0, 0], "ready": 0, "residual_m": [None, None],
                                                         "rejected": 0}


def test_this_frames_planes_are_the_lasers(sim_config, renderer):
    """The face lines and their continuation on the background give each stripe's light plane."""
    scene = random_scene(sim_config, np.random.default_rng(5), seed=600, part="unwinding_disk")
    left, right = expose_pair(renderer.render(scene), scene)
    truth = ground_truth(scene, sim_config.rig)
    result = locate(sim_config.rig, left, right, LocatorConfig())
    assert result.ok and result.quality["light_planes"] == ["frame", "frame"], result.quality
    normals = np.array(truth["laser"]["plane_normals"])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    position = np.array(truth["laser"]["position"])
    for light in result.debug["laser"].light:
        assert np.degrees(np.arccos(np.abs(normals @ light.plane.normal).max())) < 0.1
        assert abs(light.plane.signed_distance(position[None])[0]) < 2e-4
