"""Random in-range scenes and the bad cases the locator must reject or survive."""

from dataclasses import replace

import numpy as np

from cyl_locator.sim.scene import Pose, Scene, SimConfig, unit
from cyl_locator.sim.truth import in_view, laser_chords

BAD_CASES = ("laser_off", "one_line", "no_part", "overexposed", "too_tilted", "partly_out_of_view",
             "outside_laser_cross")
MIN_CHORD_FRACTION = 0.6  # in-range: each laser line crosses the flat face along >= 60 % of its diameter
_MAX_TRIES = 500


def tilted(normal: np.ndarray, angle: float, azimuth: float) -> np.ndarray:
    """``normal`` tilted by ``angle`` about an axis normal to it at ``azimuth`` (radians)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = unit(np.cross(normal, helper))
    e2 = np.cross(normal, e1)
    axis = np.cos(azimuth) * e1 + np.sin(azimuth) * e2
    return unit(normal * np.cos(angle) + np.cross(axis, normal) * np.sin(angle))


def random_scene(config: SimConfig, rng: np.random.Generator, seed: int, part: str | None = None,
                 max_offset: float = 0.035, max_tilt_deg: float = 10.0, require_in_view: bool = True,
                 require_cross: bool = True) -> Scene:
    """A scene with a random part, pose within ±max_offset (m per axis) / max_tilt_deg, and lighting.

    With ``require_in_view`` poses are drawn until the whole rim is inside both images; with
    ``require_cross`` until both laser lines cross the flat face (chord >= MIN_CHORD_FRACTION of it).
    """
    nominal = config.nominal_pose()
    template = config.template
    for _ in range(_MAX_TRIES):
        name = part or str(rng.choice(list(config.parts)))
        centre = nominal.centre + rng.uniform(-max_offset, max_offset, 3)
        normal = tilted(nominal.normal, np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi))
        scene = template.with_(
            part=config.parts[name],
            pose=Pose(centre=centre, normal=normal, roll=rng.uniform(0, 2 * np.pi)),
            seed=seed,
            lighting=replace(template.lighting, ambient=template.lighting.ambient * rng.uniform(0.7, 1.3)),
            sensor=replace(template.sensor, exposure=template.sensor.exposure * rng.uniform(0.8, 1.2)),
            laser=replace(template.laser, peak_irradiance=template.laser.peak_irradiance * rng.uniform(0.8, 1.2)),
            background=replace(template.background, distance=float(centre[2] + rng.uniform(0.12, 0.3))),
        )
        if require_in_view and not all(in_view(config.rig, scene).values()):
            continue
        if require_cross and min(laser_chords(scene)) < MIN_CHORD_FRACTION * 2 * scene.part.flat_radius:
            continue
        return scene
    raise RuntimeError(f"no in-view pose found within ±{max_offset} m / {max_tilt_deg} deg for part {part!r}")


def bad_scene(config: SimConfig, case: str, rng: np.random.Generator, seed: int) -> Scene:
    """A scene for one of :data:`BAD_CASES`."""
    if case not in BAD_CASES:
        raise ValueError(f"unknown bad case {case!r}; choose from {', '.join(BAD_CASES)}")
    scene = random_scene(config, rng, seed, max_offset=0.01, max_tilt_deg=3.0).with_(case=case)
    if case == "laser_off":
        return scene.with_(laser=replace(scene.laser, on=False))
    if case == "one_line":
        return scene.with_(laser=replace(scene.laser, lines=(True, False)))
    if case == "no_part":
        return scene.with_(part=None)
    if case == "overexposed":
        return scene.with_(sensor=replace(scene.sensor, exposure=scene.sensor.exposure * 5.0))
    if case == "too_tilted":
        normal = tilted(config.nominal_pose().normal, np.deg2rad(rng.uniform(25.0, 35.0)), rng.uniform(0, 2 * np.pi))
        return scene.with_(pose=replace(scene.pose, normal=normal))
    if case == "outside_laser_cross":  # the part's face beside the cross: one line misses it
        part = scene.part
        ex = config.template.laser.line_directions()[0]
        shift = np.cross(scene.pose.normal, ex)
        shift = shift / np.linalg.norm(shift) * (part.radius + 0.004)
        return scene.with_(pose=replace(scene.pose, centre=scene.pose.centre + shift))
    # partly_out_of_view: the largest part, still under the laser cross, pushed past the left image's right border
    largest = max(config.parts.values(), key=lambda p: p.radius)
    centre = scene.pose.centre + np.array([0.65 * largest.radius, 0.0, 0.0])
    return scene.with_(part=largest, pose=replace(scene.pose, centre=centre))
