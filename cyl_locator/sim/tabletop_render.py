"""Stereo images of tabletop scenes (room light, laser off) for the recogniser's 2-D branch and dense stereo.

Every surface carries a procedural texture on its own coordinates (table plane, part frame, ball), so
both cameras see the same texture and dense matching works; texture cells are a few millimetres, above
the pixel footprint at the working distance, so no anti-aliasing is needed. Lambertian shading from one
light plus ambient light, then the sensor model of ``sim.sensor``. Left optical frame, metres.
"""

from dataclasses import dataclass, field

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.sim.scene import unit
from cyl_locator.sim.sensor import expose_radiance
from cyl_locator.sim.tabletop import CLUTTER, TABLE, Tabletop, cast_scene
from cyl_locator.sim.texture import fractal_noise

TEXTURE_CELL = 0.003  # m


@dataclass(frozen=True)
class RoomLight:
    """Ambient share and a directional light (unit vector towards it, left optical frame)."""

    ambient: float = 0.35
    direction: np.ndarray = field(default_factory=lambda: unit([0.3, -0.6, -1.0]))
    table_albedo: float = 0.35


def _albedo(scene: Tabletop, label: np.ndarray, surface: np.ndarray, light: RoomLight) -> np.ndarray:
    albedo = np.zeros(len(label))
    table = label == TABLE
    albedo[table] = light.table_albedo * (0.6 + 0.8 * fractal_noise(surface[table, 0] / TEXTURE_CELL,
                                                                    surface[table, 1] / TEXTURE_CELL, 11))
    ball = label == CLUTTER
    albedo[ball] = 0.5 * (0.6 + 0.8 * fractal_noise(surface[ball, 0] / TEXTURE_CELL + surface[ball, 2] / 0.01,
                                                    surface[ball, 1] / TEXTURE_CELL, 12))
    for k, placed in enumerate(scene.parts):
        mine = label == k
        local = surface[mine]
        face = local[:, 2] > -1e-9
        rho = np.hypot(local[:, 0], local[:, 1])
        u = np.where(face, local[:, 0], np.arctan2(local[:, 1], local[:, 0]) * rho)
        v = np.where(face, local[:, 1], local[:, 2])
        base = np.where(face, placed.part.albedo, placed.part.side_albedo)
        albedo[mine] = base * (0.7 + 0.6 * fractal_noise(u / TEXTURE_CELL, v / TEXTURE_CELL, 20 + k))
    return albedo


def render_tabletop(rig: StereoRig, scene: Tabletop, rng: np.random.Generator,
                    light: RoomLight = RoomLight()) -> tuple[np.ndarray, np.ndarray]:
    """8-bit left and right images of the scene."""
    images = []
    for side in SIDES:
        cam = rig.camera(side)
        uu, vv = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
        origin, dirs = rig.rays(side, np.stack([uu.ravel(), vv.ravel()], axis=1))
        t, label, normal, surface = cast_scene(scene, dirs, origin)
        seen = np.isfinite(t)
        shading = light.ambient + (1 - light.ambient) * np.clip(normal @ light.direction, 0.0, None)
        radiance = np.where(seen, _albedo(scene, label, surface, light) * shading, 0.0)
        images.append(expose_radiance(radiance.reshape(cam.height, cam.width), rng))
    return images[0], images[1]
