"""The randomised scene family: every scene its own rig, projector, part, light, background and sensor.

The default family varies the pose and a little light around one cell; this one varies everything the
locator could have been tuned to, so its figures say how the method does on cells we did not model:
ambient light from none (a band-pass filter: only the laser visible) to bright; backgrounds from dark
uniform to high-contrast tiles and glints; the face's albedo (also darker than its background), wound
rings and printed labels; radius 25-90 mm, fillet 0-6 mm, bore 0-20 mm; the rig (baseline 80-150 mm,
focal length 1400-1900 px, toe-in, principal point ±20 px, distortion k1 down to -0.25); the cross at
25-65° to the baseline; laser width, power and speckle; blur, noise, 8- and 12-bit sensors; face
distances across the detection range. Frames: left camera optical frame, metres.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from cyl_locator.calibration import CameraModel, StereoRig
from cyl_locator.parts import Part
from cyl_locator.sim.scenarios import MIN_CHORD_FRACTION, tilted
from cyl_locator.sim.scene import Background, Laser, Lighting, Pose, Scene, Sensor, nominal_pose, unit
from cyl_locator.sim.truth import in_view, laser_chords

IMAGE_SIZE = (1280, 960)
DISTANCE_RANGE = (0.26, 0.47)  # face centre depth of every scene (inside the locator's 0.25-0.48 m)
_MAX_TRIES = 400


@dataclass(frozen=True)
class FamilyScene:
    """A randomised scene with the rig it is rendered for and what was drawn (for truth.json)."""

    rig: StereoRig
    scene: Scene
    drawn: dict = field(default_factory=dict)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about a unit axis (Rodrigues)."""
    k = unit(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def random_camera(rng: np.random.Generator, focal: float, k1: float, tangential: float) -> CameraModel:
    """One 1280 x 960 camera of a random rig, plumb_bob distortion.

    Focal length within 1 % of ``focal`` (px), principal point within 20 px of the centre, k1 within 0.01 of
    ``k1`` (k2 following it), tangential terms within ±``tangential``.
    """
    width, height = IMAGE_SIZE
    fx = focal * rng.uniform(0.99, 1.01)
    K = np.array([[fx, 0.0, (width - 1) / 2 + rng.uniform(-20, 20)],
                  [0.0, fx * rng.uniform(0.998, 1.002), (height - 1) / 2 + rng.uniform(-20, 20)],
                  [0.0, 0.0, 1.0]])
    kk1 = k1 + rng.uniform(-0.01, 0.01)
    dist = np.array([kk1, -0.4 * kk1 + rng.uniform(-0.02, 0.02), rng.uniform(-tangential, tangential),
                     rng.uniform(-tangential, tangential), rng.uniform(-0.01, 0.01)])
    return CameraModel(K=K, dist=dist, width=width, height=height)


def random_rig(rng: np.random.Generator) -> tuple[StereoRig, dict]:
    """A converging stereo rig of two similar 1280 x 960 cameras with its own lens distortion."""
    focal = rng.uniform(1400.0, 1900.0)
    k1 = rng.uniform(-0.25, 0.05)
    baseline = rng.uniform(0.080, 0.150)
    toe_in = np.deg2rad(rng.uniform(0.0, 12.0))
    centre_right = np.array([baseline, rng.uniform(-0.002, 0.002), rng.uniform(-0.004, 0.004)])
    # the right camera turned toward the left one by the toe-in (about its y axis), plus a small misalignment
    R = rotation(np.array([0.0, 1.0, 0.0]), toe_in) @ rotation(rng.normal(size=3), np.deg2rad(rng.uniform(0, 0.8)))
    T = -R @ centre_right
    left, right = (random_camera(rng, focal, k1, tangential=1e-3) for _ in range(2))
    rig = StereoRig(left, right, R, T, source="randomised family rig")
    return rig, {"baseline_m": baseline, "focal_px": focal, "toe_in_deg": float(np.degrees(toe_in)), "k1": k1}


TABLE_PART_SHARE = 0.3  # scenes whose part is a part-table entry as made: its sizes a few per cent off


def random_part(rng: np.random.Generator, table: dict[str, Part] | None = None) -> Part:
    """A part of any size: radius 25-90 mm, fillet 0-6 mm, bore 0-20 mm, any face albedo and print.

    With ``table``, a share of the parts are one of its entries as a real one comes: radius within ±3 %,
    fillet within ±30 % of the entry's, the bore as listed (named ``<entry>~``).
    """
    if table and rng.uniform() < TABLE_PART_SHARE:
        entry = table[str(rng.choice(list(table)))]
        radius = entry.radius * rng.uniform(0.97, 1.03)
        fillet = entry.fillet_radius * rng.uniform(0.7, 1.3)
        bore, name = entry.bore_radius, f"{entry.name}~"
    else:
        radius = rng.uniform(0.025, 0.090)
        fillet = 0.0 if rng.uniform() < 0.15 else rng.uniform(0.0005, min(0.006, 0.12 * radius))
        bore = rng.uniform(0.006, min(0.020, 0.45 * radius)) if rng.uniform() < 0.35 else 0.0
        name = "random"
    albedo = float(np.exp(rng.uniform(np.log(0.06), np.log(0.9))))
    label = 0.0
    if rng.uniform() < 0.3:  # a printed label around the centre, inside the wound face
        label = rng.uniform(max(bore, 0.2 * radius) + 0.004, 0.7 * (radius - fillet))
    return Part(name=name, radius=radius, fillet_radius=fillet, bore_radius=bore,
                length=rng.uniform(0.02, 0.3), albedo=albedo, side_albedo=albedo * rng.uniform(0.6, 1.1),
                ring_period=rng.uniform(0.0003, 0.003), ring_contrast=rng.uniform(0.0, 0.4),
                label_radius=label, label_albedo=rng.uniform(0.6, 0.92), ink_albedo=rng.uniform(0.03, 0.2))


def _laser(rng: np.random.Generator, rig: StereoRig, aim: np.ndarray) -> Laser:
    """A cross-line projector between the cameras, above or below them, aimed at ``aim``."""
    baseline = rig.camera_centre("right") - rig.camera_centre("left")
    b = float(np.linalg.norm(baseline))
    position = np.array([b * rng.uniform(0.3, 0.7), rng.choice([-1.0, 1.0]) * rng.uniform(0.02, 0.06),
                         rng.uniform(-0.01, 0.01)])
    return Laser(position=position, direction=unit(aim - position), baseline_direction=unit(baseline),
                 cross_angle_deg=rng.uniform(25.0, 65.0), fan_angle_deg=rng.uniform(34.0, 50.0),
                 waist_sigma=rng.uniform(0.00006, 0.00025), rayleigh_range=rng.uniform(0.1, 0.5),
                 peak_irradiance=1.0, reference_distance=float(np.linalg.norm(aim - position)),
                 speckle_contrast=rng.uniform(0.1, 0.6), speckle_grain_px=rng.uniform(0.6, 1.6))


def _light_and_exposure(rng: np.random.Generator, part: Part, background: Background,
                        ) -> tuple[Lighting, float, float, dict]:
    """Room light (none to bright), the laser's peak irradiance and an exposure set for the stripe.

    A cell engineer sets the exposure so the stripe on the face is well exposed (its peak between 45 DN
    and 1.3 x full scale: the brightest saturate), but not so that the room light saturates the scene:
    where the background would, the exposure is lowered and the laser made stronger instead (up to 40
    times the room light) to keep the stripe on the face above 45 DN.
    """
    no_ambient = rng.uniform() < 0.2
    ambient = 0.0 if no_ambient else float(np.exp(rng.uniform(np.log(0.05), np.log(2.5))))
    direction = unit(np.array([rng.uniform(-1, 1), rng.uniform(-1, 0.3), -rng.uniform(0.3, 1.0)]))
    lighting = Lighting(ambient=ambient, direction=direction, diffuse_fraction=rng.uniform(0.1, 0.8))
    peak = 1.0 if no_ambient else ambient * float(np.exp(rng.uniform(np.log(1.5), np.log(20.0))))
    target_dn = rng.uniform(45.0, 330.0)
    exposure = target_dn / (255.0 * part.albedo * (peak + ambient))
    lit = ambient * max(part.albedo, background.albedo * (1 + 0.5 * background.texture_contrast))
    if lit > 0 and exposure * lit > 0.9:  # the room light alone would saturate much of the image
        exposure = 0.9 / lit
        peak = min(max(peak, 45.0 / (255.0 * part.albedo * exposure) - ambient), 40.0 * ambient)
        target_dn = 255.0 * exposure * part.albedo * (peak + ambient)
    return lighting, peak, exposure, {"stripe_peak_dn": target_dn, "laser_to_ambient": peak / ambient if ambient
                                      else None}


def _background(rng: np.random.Generator, face_depth: float) -> Background:
    """Dark uniform to high-contrast (mottled or tiled) backgrounds, matte to glossy."""
    kind = rng.choice(["uniform", "mottled", "tiles"], p=[0.25, 0.45, 0.3])
    contrast = {"uniform": rng.uniform(0.0, 0.1), "mottled": rng.uniform(0.3, 1.6), "tiles": rng.uniform(0.8, 1.8)}
    tilt = tilted(np.array([0.0, 0.0, -1.0]), np.deg2rad(rng.uniform(0, 15)), rng.uniform(0, 2 * np.pi))
    return Background(distance=float(face_depth + rng.uniform(0.04, 0.4)), normal=tilt,
                      albedo=float(np.exp(rng.uniform(np.log(0.03), np.log(0.9)))),
                      texture_scale=rng.uniform(0.002, 0.03), specular=rng.uniform(0.0, 1.5),
                      shininess=rng.uniform(10.0, 200.0), texture_contrast=contrast[str(kind)],
                      tile_size=rng.uniform(0.004, 0.03) if kind == "tiles" else 0.0)


def _sensor(rng: np.random.Generator, exposure: float) -> Sensor:
    bits = 12 if rng.uniform() < 0.35 else 8
    return Sensor(exposure=exposure, full_well_e=rng.uniform(4000.0, 20000.0), read_noise_e=rng.uniform(2.0, 15.0),
                  black_level_dn=rng.uniform(0.0, 6.0), blur_sigma_px=rng.uniform(0.35, 1.2), supersample=2,
                  bits=bits, msb_aligned=bool(bits == 12 and rng.uniform() < 0.5))


def randomized_scene(rng: np.random.Generator, seed: int, max_offset: float = 0.035,
                     max_tilt_deg: float = 10.0, table: dict[str, Part] | None = None) -> FamilyScene:
    """One in-range scene of a randomly drawn cell.

    Offset up to ±``max_offset`` per axis and tilted up to ``max_tilt_deg`` from the rig's nominal pose at
    a random working distance; the whole rim in both images, both laser lines across at least 60 % of the
    flat face, the face centre 0.26-0.47 m away.
    """
    for _ in range(_MAX_TRIES):
        rig, rig_drawn = random_rig(rng)
        part = random_part(rng, table)
        distance = rng.uniform(0.29, 0.44)
        nominal = nominal_pose(rig, distance)
        laser = _laser(rng, rig, nominal.centre)
        background = _background(rng, distance)
        lighting, peak, exposure, light_drawn = _light_and_exposure(rng, part, background)
        laser = replace(laser, peak_irradiance=peak)
        sensor = _sensor(rng, exposure)
        for _ in range(20):  # poses for this cell
            centre = nominal.centre + rng.uniform(-max_offset, max_offset, 3)
            if not DISTANCE_RANGE[0] <= centre[2] <= DISTANCE_RANGE[1]:
                continue
            normal = tilted(nominal.normal, np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform()),
                            rng.uniform(0, 2 * np.pi))
            scene = Scene(part=part, pose=Pose(centre=centre, normal=normal, roll=rng.uniform(0, 2 * np.pi)),
                          laser=laser, lighting=lighting, sensor=sensor,
                          background=replace(background, distance=float(centre[2] + background.distance - distance)),
                          seed=seed, case="randomized")
            if not all(in_view(rig, scene).values()):
                continue
            if min(laser_chords(scene)) < MIN_CHORD_FRACTION * 2 * part.flat_radius:
                continue
            drawn = {"rig": rig_drawn, "working_distance_m": distance, **light_drawn,
                     "background_kind": "tiles" if scene.background.tile_size else
                     ("uniform" if scene.background.texture_contrast < 0.2 else "mottled")}
            return FamilyScene(rig=rig, scene=scene, drawn=drawn)
    raise RuntimeError("no in-range randomised scene found")


def conditions(fs: FamilyScene) -> list[str]:
    """Tags of what makes a scene hard, for figures per condition (recorded in truth.json)."""
    sc, drawn = fs.scene, fs.drawn
    part, bg, rig = sc.part, sc.background, drawn["rig"]
    tags = {
        "no_ambient": sc.lighting.ambient == 0,
        "bright_ambient": sc.lighting.ambient > 1.2,
        "dark_face": part.albedo < 0.15,
        "face_darker_than_background": part.albedo < bg.albedo,
        "low_contrast": abs(part.albedo - bg.albedo) < 0.25 * max(part.albedo, bg.albedo),
        "textured_background": bg.tile_size > 0 or bg.texture_contrast > 0.8,
        "glossy_background": bg.specular > 1.0,
        "label": part.label_radius > 0,
        "bore": part.bore_radius > 0,
        "sharp_edge": part.fillet_radius < 0.001,
        "large_fillet": part.fillet_radius > 0.004,
        "small_part": part.radius < 0.04,
        "large_part": part.radius > 0.075,
        "table_part": part.name.endswith("~"),
        "12bit": sc.sensor.bits == 12,
        "narrow_baseline": rig["baseline_m"] < 0.095,
        "wide_baseline": rig["baseline_m"] > 0.13,
        "strong_distortion": rig["k1"] < -0.15,
        "shallow_cross": min(sc.laser.cross_angle_deg, 90 - sc.laser.cross_angle_deg) < 35,
        "near": sc.pose.centre[2] < 0.32,
        "far": sc.pose.centre[2] > 0.42,
        "strong_speckle": sc.laser.speckle_contrast > 0.45,
        "saturated_stripe": drawn["stripe_peak_dn"] > 255,
    }
    return [name for name, on in tags.items() if on]
