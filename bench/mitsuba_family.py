"""Stereo pairs rendered by Mitsuba 3, a renderer we did not write, to check the locator off our own simulator.

Each scene draws its own rig, part, materials, background, cross laser and light from a seeded generator, renders
the laser-only and the ambient-only image of each camera with Mitsuba (``scalar_rgb``, pinhole cameras with a
margin), applies the lens distortion by resampling, then adds speckle, blur, noise and 8-bit quantisation. A scene
is a folder ``scene_NNN/`` holding ``left.png``, ``right.png``, ``stereo.yaml`` and ``truth.json`` (cyl-sim's keys,
plus ``laser_planes`` [{normal, distance}], n·X = distance); folders already rendered for the same seed, sample
count and FAMILY_VERSION are kept (a cache).

The part is a mesh: a cylinder with a filleted edge and, in some scenes, a bore; the cross laser a ``projector``
emitter whose texture holds the two lines, so its light planes are exact. Rendering is bounded (10-30 s a scene
at 16 spp on two cores): the laser image is direct light only, rendered at ``spp`` in the tile runs near a
stripe alone (found from a one-sample render of the surface points), the ambient image (a constant environment
and an area light, path length 3) at ``spp / 4``.

Frames: every 3-D quantity is in the left camera's optical frame (z forward, x right, y down; metres), which is
Mitsuba's world frame here. A Mitsuba camera or projector looks along +z of its ``to_world`` frame with x to the
left and y up, so its ``to_world`` is the OpenCV pose times diag(-1, -1, 1).

    .venv/bin/pip install -r bench/requirements-mitsuba.txt
    .venv/bin/python bench/mitsuba_family.py --out bench/cache/mitsuba --n 12 --seed 0 --spp 16 --locate table.md
    # the shipped set, test/data/mitsuba:
    .venv/bin/python bench/mitsuba_family.py --out test/data/mitsuba --seed 0 --spp 16 \
        --each bore small_part bright_ambient periodic_background sharp_edge cross_30
"""

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import mitsuba as mi
import numpy as np
from scipy import fft
from scipy.ndimage import map_coordinates

from cyl_locator.calibration import CameraModel, StereoRig, save_stereo_yaml
from cyl_locator.sim.family import random_camera, rotation
from cyl_locator.sim.scene import unit
from cyl_locator.sim.truth import circle_crossings

sys.path.insert(0, str(Path(__file__).parent))
import provenance

mi.set_variant("scalar_rgb")
MEASURES = ("bench/mitsuba_family.py", "cyl_locator/compiled.py",
            "cyl_locator/sim/family.py", "cyl_locator/sim/scene.py",
            "cyl_locator/sim/truth.py", "cyl_locator/cli/locate.py", "cyl_locator/locate/", "cyl_locator/calibration/",
            "cyl_locator/parts.py", "config/parts.yaml")  # the --locate table: the locator on the family

CACHE = Path(__file__).parent / "cache" / "mitsuba"
DEPTH_RANGE = (0.29, 0.44)  # face centre depth, left optical z (m; the locator's range is 0.25-0.48 m)
RIM_MARGIN_PX = 5.0
LASER_TEXELS = 4096
FACE_TEXELS = 2048  # over the face's bounding square: <= 0.09 mm a texel, finer than a pixel's 0.15-0.3 mm
BACKGROUND_TEXELS = 2048
SIDE_TEXELS = 2048
BACKGROUND_TILE_M = 0.4  # one background texture tile (m), repeated over the plane
BACKGROUND_HALF_M = 0.8  # half the side of the square background plane (m)
SIDE_TILE_M = 0.2  # one side-wall texture tile (m)
AREA_HALF_M = 0.25  # half the side of the square area light (m)
AROUND = 720  # segments around the axis
FILLET_SEGMENTS = 24
MAX_DEPTH = 3  # ambient path length: direct light and one interreflection
REMAP_MARGIN_PX = 3
TILE_PX = 16  # the laser render covers only the tiles where a stripe can fall
LASER_BAND_SIGMAS = 6.0  # a pixel is near a stripe within this many line sigmas (plus its own footprint)
AMBIENT_SPP_DIVISOR = 4  # the ambient render (smooth, its noise under the sensor's) takes spp / 4 samples
FAMILY_VERSION = 2  # bumped when a seed's scene or its rendering changes (the cache is keyed on it)
_FLIP = np.diag([-1.0, -1.0, 1.0])  # OpenCV optical frame -> Mitsuba camera frame (x left, y up)


def frame(z_axis: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns (x, y, z) are a right-handed frame with z along ``z_axis``, x toward ``x_hint``."""
    z = unit(z_axis)
    x = unit(x_hint - (x_hint @ z) * z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def tilted(direction: np.ndarray, angle: float, azimuth: float) -> np.ndarray:
    """``direction`` turned by ``angle`` (rad) toward the azimuth ``azimuth`` (rad) around it."""
    basis = frame(direction, np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
    return unit(basis @ np.array([math.sin(angle) * math.cos(azimuth), math.sin(angle) * math.sin(azimuth),
                                  math.cos(angle)]))


def transform(rot: np.ndarray, origin: np.ndarray, scale: tuple[float, float, float] = (1.0, 1.0, 1.0),
              ) -> mi.ScalarTransform4f:
    """Mitsuba transform of local points: scaled, rotated by ``rot``, moved to ``origin`` (left frame)."""
    m = np.eye(4)
    m[:3, :3] = rot @ np.diag(scale)
    m[:3, 3] = origin
    return mi.ScalarTransform4f(m)


# --- the rig ------------------------------------------------------------------------------------------------


def random_rig(rng: np.random.Generator) -> tuple[StereoRig, dict]:
    """Two 1280 x 960 pinhole cameras with plumb_bob distortion, the right one toed in toward the left."""
    focal = rng.uniform(1400.0, 1900.0)
    k1 = rng.uniform(-0.19, 0.04)

    baseline = rng.uniform(0.080, 0.150)
    toe_in = rng.uniform(0.0, 15.0)
    misalignment = rng.uniform(0.0, 0.9)
    R = rotation(np.array([0.0, 1.0, 0.0]), math.radians(toe_in)) @ rotation(rng.normal(size=3),
                                                                             math.radians(misalignment))
    T = -R @ np.array([baseline, 0.0, 0.0])
    left, right = (random_camera(rng, focal, k1, tangential=5e-4) for _ in range(2))
    rig = StereoRig(left, right, R, T, source="mitsuba family rig")
    return rig, {"baseline_m": baseline, "focal_px": focal, "toe_in_deg": toe_in, "misalignment_deg": misalignment,
                 "k1": k1}


@dataclass(frozen=True)
class PinholeView:
    """The pinhole image Mitsuba renders for one camera, wide enough for every distorted pixel.

    Square pixels of focal length ``focal`` (px); principal point (cx, cy) in OpenCV pixel coordinates (pixel
    centres at integers).
    """

    focal: float
    width: int
    height: int
    cx: float
    cy: float

    @property
    def principal_point_offset(self) -> tuple[float, float]:
        """Mitsuba's ``principal_point_offset_x/y`` (fractions of the image, positive moves the point up-left)."""
        return (self.width / 2 - 0.5 - self.cx) / self.width, (self.height / 2 - 0.5 - self.cy) / self.height

    @property
    def fov_x_deg(self) -> float:
        """Horizontal field of view (degrees)."""
        return math.degrees(2 * math.atan(self.width / (2 * self.focal)))


def pinhole_view(cam: CameraModel) -> PinholeView:
    """The smallest pinhole view at the camera's focal length holding every distorted pixel, plus a margin."""
    u = np.arange(-0.5, cam.width, 2.0)
    v = np.arange(-0.5, cam.height, 2.0)
    w, h = cam.width - 0.5, cam.height - 0.5
    border = np.concatenate([np.stack([u, np.full_like(u, -0.5)], 1), np.stack([u, np.full_like(u, h)], 1),
                             np.stack([np.full_like(v, -0.5), v], 1), np.stack([np.full_like(v, w), v], 1)])
    xy = cam.normalised(border)
    focal = float(cam.K[0, 0])
    lo, hi = xy.min(axis=0) * focal - REMAP_MARGIN_PX, xy.max(axis=0) * focal + REMAP_MARGIN_PX
    return PinholeView(focal=focal, width=math.ceil(hi[0] - lo[0]), height=math.ceil(hi[1] - lo[1]),
                       cx=-float(lo[0]), cy=-float(lo[1]))


def sensor(rig: StereoRig, side: str, view: PinholeView, spp: int, seed: int,
           crop: tuple[int, int, int, int] | None = None) -> dict:
    """Mitsuba perspective sensor of one camera: its pose in the left frame, the pinhole view, a box pixel filter.

    ``crop`` (x, y, width, height; pixels of the pinhole view) renders that window of the film alone.
    """
    ppx, ppy = view.principal_point_offset
    film = {"type": "hdrfilm", "width": view.width, "height": view.height, "pixel_format": "luminance",
            "rfilter": {"type": "box"}}
    if crop is not None:
        film.update(crop_offset_x=crop[0], crop_offset_y=crop[1], crop_width=crop[2], crop_height=crop[3])
    return {"type": "perspective", "fov": view.fov_x_deg, "fov_axis": "x",
            "principal_point_offset_x": ppx, "principal_point_offset_y": ppy,
            "to_world": transform(rig.rotation_to_left(side) @ _FLIP, rig.camera_centre(side)),
            "film": film, "sampler": {"type": "stratified", "sample_count": spp, "seed": seed}}


def distort_image(pinhole: np.ndarray, view: PinholeView, cam: CameraModel) -> np.ndarray:
    """The camera's distorted image: each pixel samples the pinhole render at its undistorted position (bilinear)."""
    uu, vv = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    xy = cam.normalised(np.stack([uu.ravel(), vv.ravel()], axis=1))
    map_x = (view.focal * xy[:, 0] + view.cx).reshape(cam.height, cam.width).astype(np.float32)
    map_y = (view.focal * xy[:, 1] + view.cy).reshape(cam.height, cam.width).astype(np.float32)
    return cv2.remap(pinhole.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def pinhole_views(rig: StereoRig) -> dict[str, PinholeView]:
    """Both cameras' pinhole views."""
    return {side: pinhole_view(rig.camera(side)) for side in ("left", "right")}


def render_pinhole(scene_dict: dict, rig: StereoRig, spp: int, seed: int) -> dict[str, np.ndarray]:
    """Both cameras' whole pinhole renders (float, one channel) of a scene dict without sensors."""
    views = pinhole_views(rig)
    scene = mi.load_dict({**scene_dict, **{f"sensor_{side}": sensor(rig, side, view, spp, seed + k)
                                            for k, (side, view) in enumerate(views.items())}})
    out = {}
    for k, (side, view) in enumerate(views.items()):
        image = np.array(mi.render(scene, sensor=k, spp=spp), dtype=np.float32)
        out[side] = image.reshape(view.height, view.width, -1)[..., 0]
    return out


def tile_runs(mask: np.ndarray, tile: int = TILE_PX) -> list[tuple[int, int, int, int]]:
    """Crop windows (x, y, width, height) covering every true pixel of ``mask``.

    Per row of tiles, one window for each run of consecutive tiles holding one.
    """
    height, width = mask.shape
    runs = []
    for y in range(0, height, tile):
        rows = mask[y:y + tile]
        cols = np.add.reduceat(rows.any(axis=0), np.arange(0, width, tile)) > 0
        k = 0
        while k < len(cols):
            if not cols[k]:
                k += 1
                continue
            start = k
            while k < len(cols) and cols[k]:
                k += 1
            x0, x1 = start * tile, min(k * tile, width)
            runs.append((x0, y, x1 - x0, min(tile, height - y)))
    return runs


def render_windows(scene_dict: dict, rig: StereoRig, spp: int, seed: int,
                   masks: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Both cameras' pinhole renders where ``masks`` (pinhole-view pixels) hold, zero elsewhere.

    The windows are the tile runs over each mask, rendered as cropped films of the same sensor (the same rays
    as the whole render's).
    """
    views = pinhole_views(rig)
    windows = {side: tile_runs(masks[side]) for side in views}
    sensors, order = {}, []
    for k, (side, view) in enumerate(views.items()):
        for j, crop in enumerate(windows[side]):
            sensors[f"sensor_{side}_{j:04d}"] = sensor(rig, side, view, spp, seed + 7919 * k + j, crop)
            order.append((side, crop))
    out = {side: np.zeros((view.height, view.width), np.float32) for side, view in views.items()}
    if not order:
        return out
    scene = mi.load_dict({**scene_dict, **sensors})
    for k, (side, (x, y, w, h)) in enumerate(order):
        out[side][y:y + h, x:x + w] = np.array(mi.render(scene, sensor=k, spp=spp), dtype=np.float32).reshape(h, w)
    return out


def surface_points(scene_dict: dict, rig: StereoRig, step: int = 2) -> dict[str, np.ndarray]:
    """Both cameras' pinhole views of the surface point each pixel sees.

    Left frame; one sample per ``step`` x ``step`` block of pixels (the aov integrator is slow), each block's
    pixels given its point; NaN where the ray hits nothing.
    """
    views = pinhole_views(rig)
    sensors = {}
    for k, (side, view) in enumerate(views.items()):
        coarse = sensor(rig, side, view, 1, k)
        coarse["film"].update(width=math.ceil(view.width / step), height=math.ceil(view.height / step))
        sensors[f"sensor_{side}"] = coarse
    scene = mi.load_dict({**scene_dict, "integrator": {"type": "aov", "aovs": "p:position,d:depth"}, **sensors})
    out = {}
    for k, (side, view) in enumerate(views.items()):
        film = sensors[f"sensor_{side}"]["film"]
        image = np.array(mi.render(scene, sensor=k, spp=1), dtype=np.float64).reshape(film["height"], film["width"],
                                                                                     -1)
        points = image[..., :3].copy()
        points[image[..., 3] <= 0] = np.nan
        out[side] = np.repeat(np.repeat(points, step, axis=0), step, axis=1)[:view.height, :view.width]
    return out


def render_views(scene_dict: dict, rig: StereoRig, spp: int, seed: int) -> dict[str, np.ndarray]:
    """Both cameras' distorted float images of a scene dict (without sensors), rendered by Mitsuba."""
    return {side: distort_image(image, pinhole_view(rig.camera(side)), rig.camera(side))
            for side, image in render_pinhole(scene_dict, rig, spp, seed).items()}


# --- what a scene is ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Material:
    """A surface: ``diffuse`` or ``roughplastic`` (GGX roughness ``alpha``) of mean albedo ``albedo``."""

    kind: str
    albedo: float
    alpha: float = 0.0


@dataclass(frozen=True)
class Part:
    """The cylinder: sizes (m) and pose: face centre, outward unit normal (left frame), roll about it (rad)."""

    radius: float
    fillet_radius: float
    bore_radius: float
    bore_fillet_radius: float
    length: float
    centre: np.ndarray
    normal: np.ndarray
    roll: float
    face: Material
    side: Material
    ring_period: float
    ring_contrast: float

    @property
    def flat_radius(self) -> float:
        """Radius of the flat part of the face (m)."""
        return self.radius - self.fillet_radius

    @property
    def rotation(self) -> np.ndarray:
        """Part frame -> left frame; the part frame's z is the outward normal, the body at z < 0."""
        return frame(self.normal, np.array([1.0, 0.0, 0.0])) @ rotation(np.array([0.0, 0.0, 1.0]), self.roll)


@dataclass(frozen=True)
class Laser:
    """The cross-line projector.

    Centre (left frame, m); rotation of its OpenCV-like frame (z along the aim, x along the baseline) into the
    left frame; full field of view (deg); angle of the first line to the baseline (deg; the second is 90°
    further); line profile sigma (texels) on a square texture of ``texels`` a side.
    """

    position: np.ndarray
    rotation: np.ndarray
    fov_deg: float
    cross_deg: float
    sigma_texels: float
    texels: int = LASER_TEXELS

    @property
    def focal_texels(self) -> float:
        """Focal length of the projector's image (texels)."""
        return self.texels / (2 * math.tan(math.radians(self.fov_deg) / 2))

    def line_angles(self) -> tuple[float, float]:
        """Directions of the two lines in the texture (rad from its +x, rows down)."""
        first = math.radians(self.cross_deg)
        return first, first + math.pi / 2

    @property
    def direction(self) -> np.ndarray:
        """The projector's aim (unit, left frame): the ray through the texture centre, where the lines cross."""
        return self.rotation[:, 2]

    def line_directions(self) -> np.ndarray:
        """(2, 3) unit fan directions of line 1 and line 2 (left frame, normal to the aim), as cyl-sim's."""
        return np.stack([self.rotation @ [math.cos(a), math.sin(a), 0.0] for a in self.line_angles()])

    def planes(self) -> list[tuple[np.ndarray, float]]:
        """The two light planes as (unit normal n, d) with n·X = d, left frame.

        Each holds the projector's centre, its aim (the ray through the texture centre, where the lines cross)
        and the line's direction in the texture; n = line direction x aim, cyl-sim's sign.
        """
        out = []
        for u in self.line_directions():
            normal = unit(np.cross(u, self.direction))
            out.append((normal, float(normal @ self.position)))
        return out

    def band(self, points: np.ndarray) -> np.ndarray:
        """Whether each point of an image of surface points (H, W, 3; NaN: none) can be lit by a line.

        Near a line in texture space: within LASER_BAND_SIGMAS line sigmas plus twice the pixel's footprint in
        texels (the largest step to a neighbouring pixel: large across depth edges, so those pixels are kept).
        """
        local = (points - self.position) @ self.rotation
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.where(local[..., 2] > 1e-3, local[..., 2], np.nan)
            texel = self.focal_texels * local[..., :2] / z[..., None]
        padded = np.pad(texel, ((1, 1), (1, 1), (0, 0)), mode="edge")
        height, width = points.shape[:2]
        footprint = np.zeros((height, width))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                step = np.linalg.norm(padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width] - texel, axis=-1)
                footprint = np.fmax(footprint, step)
        near = np.zeros((height, width), bool)
        for angle in self.line_angles():
            across = np.abs(-texel[..., 0] * math.sin(angle) + texel[..., 1] * math.cos(angle))
            with np.errstate(invalid="ignore"):
                near |= across < LASER_BAND_SIGMAS * self.sigma_texels + 2 * footprint + 1.0
        return cv2.dilate(near.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0


@dataclass(frozen=True)
class Background:
    """The plane behind the part.

    A point on it and its unit normal toward the cameras (left frame, m); its texture: ``uniform``, ``mottled``,
    ``checker`` or ``gratings`` (period in m), mean albedo and contrast.
    """

    point: np.ndarray
    normal: np.ndarray
    kind: str
    albedo: float
    contrast: float
    period: float


@dataclass(frozen=True)
class Light:
    """The room light and the camera.

    Ambient light on the face at ``ratio`` of the laser stripe's brightness (0: none), from a constant environment
    and an area light (``area_fraction`` of it) at ``area_position`` (left frame, m); speckle contrast and grain
    (px), blur sigma (px), the stripe's peak (DN), full well and read noise (electrons).
    """

    ratio: float
    area_fraction: float
    area_position: np.ndarray
    speckle_contrast: float
    speckle_grain_px: float
    blur_px: float
    stripe_peak_dn: float
    full_well_e: float
    read_noise_e: float


@dataclass(frozen=True)
class Design:
    """Everything drawn for one scene."""

    seed: int
    rig: StereoRig
    rig_drawn: dict
    part: Part
    laser: Laser
    background: Background
    light: Light
    min_chord_fraction: float


# --- drawing a scene ----------------------------------------------------------------------------------------


def _material(rng: np.random.Generator, kind: str, albedo: float) -> Material:
    return Material(kind=kind, albedo=albedo, alpha=rng.uniform(0.1, 0.4) if kind == "roughplastic" else 0.0)


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def draw_part(rng: np.random.Generator, centre: np.ndarray, normal: np.ndarray, max_length: float) -> Part:
    """A part of radius 20-90 mm, fillet 0.2-4 mm, a bore in 35 %, length up to ``max_length``.

    The fillet is 0.2-0.5 mm (sharp-ish) in 20 % of the parts.
    """
    radius = rng.uniform(0.020, 0.090)
    fillet = rng.uniform(0.0002, 0.0005) if rng.uniform() < 0.2 else rng.uniform(0.0005, min(0.004, 0.12 * radius))
    bore = rng.uniform(0.006, 0.45 * radius) if rng.uniform() < 0.35 else 0.0
    kind = "roughplastic" if rng.uniform() < 0.4 else "diffuse"
    albedo = _log_uniform(rng, 0.06, 0.9)
    return Part(radius=radius, fillet_radius=fillet, bore_radius=bore,
                bore_fillet_radius=rng.uniform(0.0, 0.001) if bore else 0.0,
                length=rng.uniform(0.015, max(0.016, max_length)), centre=centre, normal=normal,
                roll=rng.uniform(0, 2 * math.pi), face=_material(rng, kind, albedo),
                side=_material(rng, kind, min(0.9, albedo * rng.uniform(0.6, 1.1))),
                ring_period=rng.uniform(0.0003, 0.003), ring_contrast=rng.uniform(0.0, 0.4))


def draw_laser(rng: np.random.Generator, rig: StereoRig, aim: np.ndarray) -> Laser:
    """A cross projector between the cameras, 20-60 mm above or below them, aimed at ``aim``."""
    baseline = rig.camera_centre("right") - rig.camera_centre("left")
    position = rng.uniform(0.3, 0.7) * baseline + np.array([0.0, rng.choice([-1.0, 1.0]) * rng.uniform(0.02, 0.06),
                                                            0.0])
    # the first line 45° to the baseline (an X) in half the scenes, else 25-35° or its mirror image 55-65°
    cross = 45.0 if rng.uniform() < 0.5 else rng.uniform(25.0, 35.0) + (30.0 if rng.uniform() < 0.5 else 0.0)
    return Laser(position=position, rotation=frame(aim - position, baseline), fov_deg=rng.uniform(36.0, 50.0),
                 cross_deg=cross, sigma_texels=rng.uniform(1.0, 2.5))


def draw_background(rng: np.random.Generator, rig: StereoRig, centre: np.ndarray) -> Background:
    """A textured plane 4-40 cm behind the face along the viewing axis, tilted up to 15°."""
    axis = rig.viewing_axis()
    kind = str(rng.choice(["uniform", "mottled", "checker", "gratings"], p=[0.25, 0.35, 0.2, 0.2]))
    contrast = {"uniform": 0.0, "mottled": rng.uniform(0.2, 0.8)}.get(kind, rng.uniform(0.6, 0.95))
    return Background(point=centre + rng.uniform(0.04, 0.40) * axis,
                      normal=tilted(-axis, math.radians(rng.uniform(0, 15)), rng.uniform(0, 2 * math.pi)), kind=kind,
                      albedo=_log_uniform(rng, 0.03, 0.9), contrast=contrast, period=rng.uniform(0.003, 0.020))


def draw_light(rng: np.random.Generator, centre: np.ndarray) -> Light:
    """No ambient light in 15 % (a band-pass filter), else 0.05-0.8 of the stripe; the camera's numbers."""
    ratio = 0.0 if rng.uniform() < 0.15 else _log_uniform(rng, 0.05, 0.8)
    towards = unit(np.array([rng.uniform(-0.6, 0.6), -rng.uniform(0.2, 0.8), -1.0]))
    return Light(ratio=ratio, area_fraction=rng.uniform(0.2, 0.8), area_position=centre + rng.uniform(0.8, 1.2) *
                 towards, speckle_contrast=rng.uniform(0.1, 0.5), speckle_grain_px=rng.uniform(0.6, 1.6),
                 blur_px=rng.uniform(0.4, 1.0), stripe_peak_dn=rng.uniform(60.0, 300.0),
                 full_well_e=rng.uniform(5000.0, 20000.0), read_noise_e=rng.uniform(2.0, 12.0))


def stripe_line(part: Part, plane: tuple[np.ndarray, float]) -> tuple[np.ndarray, np.ndarray, float]:
    """A laser plane's trace on the face plane: point nearest the face centre, unit direction, that distance (m)."""
    n, d = plane
    inplane = n - (n @ part.normal) * part.normal
    point = part.centre + (d - n @ part.centre) / (inplane @ inplane) * inplane
    return point, unit(np.cross(part.normal, n)), float(np.linalg.norm(point - part.centre))


def chord_fractions(part: Part, laser: Laser) -> list[float]:
    """Length of each laser line across the flat face over the flat face's diameter."""
    out = []
    for plane in laser.planes():
        h = stripe_line(part, plane)[2]
        out.append(math.sqrt(max(part.flat_radius**2 - h * h, 0.0)) / part.flat_radius)
    return out


def rim_points(part: Part, depth: float = 0.0, count: int = 180) -> np.ndarray:
    """Points (count, 3) of the outer circle ``depth`` (m) behind the face, left frame."""
    t = np.linspace(0, 2 * math.pi, count, endpoint=False)
    local = np.stack([part.radius * np.cos(t), part.radius * np.sin(t), np.full_like(t, -depth)], axis=1)
    return part.centre + local @ part.rotation.T


def rim_in_view(rig: StereoRig, part: Part) -> bool:
    """Whether the outer rim lies inside both images with RIM_MARGIN_PX to spare."""
    for side in ("left", "right"):
        cam = rig.camera(side)
        px = rig.project(side, rim_points(part, part.fillet_radius))
        if not np.all((px >= RIM_MARGIN_PX) & (px <= [cam.width - 1 - RIM_MARGIN_PX, cam.height - 1 - RIM_MARGIN_PX])):
            return False
    return True


def draw_design(seed: int) -> Design:
    """One scene of the family, drawn from ``seed`` alone.

    Drawn again until the rim is in view of both cameras, both lines cross the flat face and the part stands
    clear of the background.
    """
    rng = np.random.default_rng(seed)
    for _ in range(500):
        rig, rig_drawn = random_rig(rng)
        axis = rig.viewing_axis()
        nominal = 0.5 * rig.camera_centre("right") + rng.uniform(*DEPTH_RANGE) * axis
        laser = draw_laser(rng, rig, nominal)
        centre = nominal + rng.uniform(-0.035, 0.035, 3)
        if not DEPTH_RANGE[0] <= centre[2] <= DEPTH_RANGE[1]:  # the locator's range is on the left optical z
            continue
        normal = tilted(-axis, math.radians(10.0) * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi))
        background = draw_background(rng, rig, centre)
        gap = float(background.normal @ (centre - background.point))
        part = draw_part(rng, centre, normal, max_length=min(0.25, gap - 0.01))
        light = draw_light(rng, centre)
        if part.bore_radius and part.flat_radius - part.bore_radius - part.bore_fillet_radius < 0.3 * part.radius:
            continue
        small = part.radius < 0.035 and rng.uniform() < 0.5  # one line may pass near the edge of a small part
        chords = sorted(chord_fractions(part, laser))
        min_chord = 0.3 if small else 0.6
        if chords[0] < min_chord or chords[1] < 0.6 or not rim_in_view(rig, part):
            continue
        back = (rim_points(part, part.length) - background.point) @ background.normal
        if back.min() < 0.002:
            continue
        return Design(seed=seed, rig=rig, rig_drawn=rig_drawn, part=part, laser=laser, background=background,
                      light=light, min_chord_fraction=min_chord)
    raise RuntimeError(f"seed {seed}: no scene in range")


def conditions(design: Design) -> list[str]:
    """Tags of what makes a scene hard (recorded in truth.json)."""
    part, bg, light, laser = design.part, design.background, design.light, design.laser
    tags = {
        "no_ambient": light.ratio == 0,
        "bright_ambient": light.ratio >= 0.4,
        "textured_background": bg.kind != "uniform",
        "periodic_background": bg.kind in ("checker", "gratings"),
        "rough_plastic": part.face.kind == "roughplastic",
        "bore": part.bore_radius > 0,
        "sharp_edge": part.fillet_radius <= 0.0005,
        "small_part": part.radius < 0.030,
        "edge_chord": min(chord_fractions(part, laser)) < 0.6,
        "shallow_cross": min(laser.cross_deg, 90 - laser.cross_deg) <= 35,
        "cross_30": abs(min(laser.cross_deg, 90 - laser.cross_deg) - 30) <= 2.5,
        "dark_face": part.face.albedo < 0.15,
        "face_darker_than_background": part.face.albedo < bg.albedo,
        "strong_distortion": design.rig_drawn["k1"] < -0.15,
        "strong_speckle": light.speckle_contrast > 0.4,
        "saturated_stripe": light.stripe_peak_dn > 255,
    }
    return [name for name, on in tags.items() if on]


# --- the part's mesh ----------------------------------------------------------------------------------------


def _arc(centre: tuple[float, float], radius: float, start: float, stop: float, segments: int,
         ) -> tuple[np.ndarray, np.ndarray]:
    """Profile points (r, z) and outward normals of a circular arc, angles from +z toward +r (rad)."""
    t = np.linspace(start, stop, segments + 1)
    normals = np.stack([np.sin(t), np.cos(t)], axis=1)
    return np.asarray(centre) + radius * normals, normals


def _segment(a: tuple[float, float], b: tuple[float, float], normal: tuple[float, float],
             ) -> tuple[np.ndarray, np.ndarray]:
    return np.array([a, b], dtype=float), np.array([normal, normal], dtype=float)


def profiles(part: Part) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """The surface of revolution as profile pieces (r, z) with outward normals, z along the axis (face at 0).

    ``face``: bore fillet, flat face, fillet; ``side``: side wall, back cap, bore wall.
    """
    R, rho, rb, rhob, L = part.radius, part.fillet_radius, part.bore_radius, part.bore_fillet_radius, part.length
    face = [_segment((rb + rhob, 0.0), (R - rho, 0.0), (0.0, 1.0))]
    if rho > 0:
        face.append(_arc((R - rho, -rho), rho, 0.0, math.pi / 2, FILLET_SEGMENTS))
    if rb and rhob > 0:
        face.insert(0, _arc((rb + rhob, -rhob), rhob, -math.pi / 2, 0.0, FILLET_SEGMENTS))
    side = [_segment((R, -rho), (R, -L), (1.0, 0.0)), _segment((R, -L), (rb, -L), (0.0, -1.0))]
    if rb:
        side.append(_segment((rb, -L), (rb, -rhob), (-1.0, 0.0)))
    return {"face": face, "side": side}


def revolve(pieces: list[tuple[np.ndarray, np.ndarray]], uv_of: str, part: Part,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, normals, uvs (float32) and triangles (int32) of profile pieces turned AROUND times about z.

    ``uv_of`` ``planar``: u, v over the face's bounding square; ``cylindrical``: u around, v along the axis.
    """
    theta = np.linspace(0.0, 2 * math.pi, AROUND + 1)
    cos, sin = np.cos(theta)[None, :], np.sin(theta)[None, :]
    verts, norms, uvs, tris, base = [], [], [], [], 0
    for points, normals in pieces:
        r, z = points[:, :1], points[:, 1:]
        xyz = np.stack([r * cos, r * sin, np.broadcast_to(z, (len(r), AROUND + 1))], axis=-1)
        nrm = np.stack([normals[:, :1] * cos, normals[:, :1] * sin,
                        np.broadcast_to(normals[:, 1:], (len(r), AROUND + 1))], axis=-1)
        if uv_of == "planar":
            uv = 0.5 + xyz[..., :2] / (2 * part.radius)
        else:
            uv = np.stack(np.broadcast_arrays(theta[None, :] / (2 * math.pi), -z / part.length), axis=-1)
        idx = base + np.arange(len(r) * (AROUND + 1)).reshape(len(r), AROUND + 1)
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        first, second = np.stack([a, b, c], -1), np.stack([a, c, d], -1)
        keep_first, keep_second = r[1:, 0] > 0, r[:-1, 0] > 0  # no zero-area triangle at the axis
        tris += [first[keep_first].reshape(-1, 3), second[keep_second].reshape(-1, 3)]
        verts.append(xyz.reshape(-1, 3))
        norms.append(nrm.reshape(-1, 3))
        uvs.append(uv.reshape(-1, 2))
        base += xyz.shape[0] * xyz.shape[1]
    v, n, f = np.concatenate(verts), np.concatenate(norms), np.concatenate(tris)
    face_normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", face_normal, n[f].sum(axis=1)) < 0  # winding agrees with the outward normals
    f[flip] = f[flip][:, ::-1]
    return v.astype(np.float32), n.astype(np.float32), np.concatenate(uvs).astype(np.float32), f.astype(np.int32)


def write_ply(path: Path, mesh: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> None:
    """Binary little-endian PLY with positions, normals, uvs and triangles."""
    v, n, uv, f = mesh
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
              + "".join(f"property float {p}\n" for p in ("x", "y", "z", "nx", "ny", "nz", "u", "v"))
              + f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
    faces["n"], faces["i"] = 3, f
    with path.open("wb") as out:
        out.write(header.encode("ascii"))
        out.write(np.concatenate([v, n, uv], axis=1).astype("<f4").tobytes())
        out.write(faces.tobytes())


# --- textures -----------------------------------------------------------------------------------------------


def smooth_noise(rng: np.random.Generator, size: int, sigma: tuple[float, float]) -> np.ndarray:
    """Periodic Gaussian noise (size x size, zero mean, unit std) low-passed by sigma (texels) along (x, y)."""
    spectrum = fft.rfft2(rng.standard_normal((size, size)).astype(np.float32))
    fy = fft.fftfreq(size)[:, None]
    fx = fft.rfftfreq(size)[None, :]
    spectrum *= np.exp(-2 * math.pi**2 * (sigma[0] ** 2 * fx**2 + sigma[1] ** 2 * fy**2)).astype(np.float32)
    noise = fft.irfft2(spectrum, s=(size, size))
    return ((noise - noise.mean()) / noise.std()).astype(np.float32)


def face_texture(rng: np.random.Generator, part: Part) -> np.ndarray:
    """Albedo over the face's bounding square: wound rings (concentric sinusoids) times fibre noise."""
    half = (np.arange(FACE_TEXELS, dtype=np.float32) + 0.5) / FACE_TEXELS * 2 - 1
    x, y = np.meshgrid(half * part.radius, half * part.radius)
    rings = np.sin(2 * math.pi * np.hypot(x, y) / part.ring_period + rng.uniform(0, 2 * math.pi))
    fibres = smooth_noise(rng, FACE_TEXELS, (rng.uniform(1.0, 3.0),) * 2)
    albedo = part.face.albedo * (1 + part.ring_contrast * rings) * (1 + rng.uniform(0.03, 0.12) * fibres)
    return np.clip(albedo, 0.005, 0.95).astype(np.float32)


def side_texture(rng: np.random.Generator, part: Part) -> np.ndarray:
    """Albedo of the side wall: fibres streaked around the axis."""
    fibres = smooth_noise(rng, SIDE_TEXELS, (rng.uniform(8.0, 30.0), rng.uniform(0.8, 2.0)))
    return np.clip(part.side.albedo * (1 + rng.uniform(0.05, 0.2) * fibres), 0.005, 0.95).astype(np.float32)


def background_texture(rng: np.random.Generator, bg: Background) -> np.ndarray:
    """One tile (BACKGROUND_TILE_M square) of the background's albedo; periodic patterns repeat exactly."""
    texel = BACKGROUND_TILE_M / BACKGROUND_TEXELS
    coords = (np.arange(BACKGROUND_TEXELS, dtype=np.float32) + 0.5) * texel
    x, y = np.meshgrid(coords, coords)
    period = BACKGROUND_TILE_M / max(1, round(BACKGROUND_TILE_M / bg.period))
    phase = 2 * math.pi / period
    if bg.kind == "checker":
        pattern = np.sign(np.sin(phase * x) * np.sin(phase * y))
    elif bg.kind == "gratings":
        pattern = 0.5 * (np.sin(phase * x) + np.sin(phase * y))
    elif bg.kind == "mottled":
        fine, coarse = (smooth_noise(rng, BACKGROUND_TEXELS, (s, s)) for s in rng.uniform([5, 40], [20, 200]))
        pattern = np.clip((0.4 * fine + 0.6 * coarse) / 1.4, -1, 1)
    else:
        pattern = 0.02 * smooth_noise(rng, BACKGROUND_TEXELS, (4.0, 4.0))
    return np.clip(bg.albedo * (1 + bg.contrast * pattern), 0.005, 0.95).astype(np.float32)


def laser_pattern(laser: Laser) -> np.ndarray:
    """The projector's image: two Gaussian lines (peak 1) through its centre at the laser's line angles.

    The outermost texels are dark, so the lines end at the edge of the projector's field (no light from a
    lookup across the border).
    """
    c = (np.arange(laser.texels, dtype=np.float32) + 0.5) - laser.texels / 2
    x, y = np.meshgrid(c, c)
    image = np.zeros((laser.texels, laser.texels), np.float32)
    for angle in laser.line_angles():
        across = -x * math.sin(angle) + y * math.cos(angle)
        image += np.exp(-0.5 * (across / laser.sigma_texels) ** 2)
    image[:2], image[-2:], image[:, :2], image[:, -2:] = 0.0, 0.0, 0.0, 0.0
    return image


def bitmap(image: np.ndarray, **extra: object) -> dict:
    """A Mitsuba bitmap texture of a float32 greyscale image (linear values, bilinear lookup)."""
    return {"type": "bitmap", "bitmap": mi.Bitmap(image[..., None]), "raw": True, **extra}


# --- the Mitsuba scenes -------------------------------------------------------------------------------------


def bsdf(material: Material, texture: dict) -> dict:
    """Mitsuba BSDF of a material with an albedo texture."""
    if material.kind == "roughplastic":
        return {"type": "roughplastic", "distribution": "ggx", "alpha": material.alpha, "diffuse_reflectance": texture}
    return {"type": "diffuse", "reflectance": texture}


def shapes(design: Design, mesh_dir: Path) -> dict:
    """The part (face and side meshes, written to ``mesh_dir``) and the background plane, with materials."""
    part, bg = design.part, design.background
    rng = np.random.default_rng([design.seed, 1])
    meshes = profiles(part)
    out = {}
    for name, uv_of, material, texture in (
            ("face", "planar", part.face, bitmap(face_texture(rng, part))),
            ("side", "cylindrical", part.side, bitmap(side_texture(rng, part), to_uv=mi.ScalarTransform4f().scale(
                [max(1, round(2 * math.pi * part.radius / SIDE_TILE_M)), max(1, round(part.length / SIDE_TILE_M)),
                 1]))),
    ):
        path = mesh_dir / f"{name}.ply"
        write_ply(path, revolve(meshes[name], uv_of, part))
        out[name] = {"type": "ply", "filename": str(path), "to_world": transform(part.rotation, part.centre),
                     "bsdf": bsdf(material, texture)}
    repeat = 2 * BACKGROUND_HALF_M / BACKGROUND_TILE_M
    out["background"] = {
        "type": "rectangle",
        "to_world": transform(frame(bg.normal, np.array([1.0, 0.0, 0.0])), bg.point,
                              (BACKGROUND_HALF_M, BACKGROUND_HALF_M, 1.0)),
        "bsdf": {"type": "diffuse", "reflectance": bitmap(background_texture(rng, bg),
                                                          to_uv=mi.ScalarTransform4f().scale([repeat, repeat, 1]))}}
    return out


def projector(laser: Laser, scale: float) -> dict:
    """The cross laser as a Mitsuba projector emitter; ``scale`` multiplies its image (irradiance at 1 m)."""
    return {"type": "projector", "fov": laser.fov_deg, "fov_axis": "x", "scale": scale,
            "to_world": transform(laser.rotation @ _FLIP, laser.position),
            "irradiance": bitmap(laser_pattern(laser), wrap_mode="clamp")}


def laser_emitters(design: Design) -> dict:
    """The design's laser, scaled to about unit radiance off a white face at the part's distance."""
    return {"laser": projector(design.laser, float(np.sum((design.part.centre - design.laser.position) ** 2)))}


def ambient_emitters(design: Design) -> dict:
    """Room light: a constant environment (radiance 1) and a square area light facing the part.

    The area light gives ``area_fraction`` of the face's irradiance (small-source estimate).
    """
    light, part = design.light, design.part
    towards = part.centre - light.area_position
    distance = float(np.linalg.norm(towards))
    area = (2 * AREA_HALF_M) ** 2
    radiance = light.area_fraction / (1 - light.area_fraction) * math.pi * distance**2 / area
    return {"environment": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
            "area_light": {"type": "rectangle",
                           "to_world": transform(frame(towards, np.array([1.0, 0.0, 0.0])), light.area_position,
                                                 (AREA_HALF_M, AREA_HALF_M, 1.0)),
                           "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance}}}}


LASER_INTEGRATOR = {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0}  # the projector is a delta light
AMBIENT_INTEGRATOR = {"type": "path", "max_depth": MAX_DEPTH}


def scene_dict(design: Design, mesh_dir: Path, emitters: dict, integrator: dict | None = None,
               shape_dicts: dict | None = None) -> dict:
    """A Mitsuba scene of the design's shapes under ``emitters`` (sensors are added by :func:`render_views`).

    ``shape_dicts``: the design's :func:`shapes`, already built (their textures take a few seconds).
    """
    return {"type": "scene", "integrator": integrator or AMBIENT_INTEGRATOR,
            **(shape_dicts or shapes(design, mesh_dir)), **emitters}


def render_laser(design: Design, shape_dicts: dict, spp: int) -> tuple[dict[str, np.ndarray], dict]:
    """Both cameras' distorted laser-only images, and what the render covered.

    Direct light only (the laser's interreflections, a fraction of a per cent of the stripe, are left out), so
    the laser lights only pixels whose surface point lies near a light plane: those are found from a one-sample
    render of the surface points, and only the tile runs over them are rendered at ``spp``.
    """
    rig = design.rig
    points = surface_points(scene_dict(design, Path(), {}, LASER_INTEGRATOR, shape_dicts), rig)
    masks = {side: design.laser.band(p) for side, p in points.items()}
    pinhole = render_windows(scene_dict(design, Path(), laser_emitters(design), LASER_INTEGRATOR, shape_dicts), rig,
                             spp, design.seed, masks)
    images = {side: distort_image(image, pinhole_view(rig.camera(side)), rig.camera(side))
              for side, image in pinhole.items()}
    covered = {side: float(np.mean(tile_mask(mask))) for side, mask in masks.items()}
    return images, {"laser_tiles_fraction": covered}


def tile_mask(mask: np.ndarray) -> np.ndarray:
    """The pixels the tile runs over ``mask`` cover."""
    out = np.zeros(mask.shape, bool)
    for x, y, w, h in tile_runs(mask):
        out[y:y + h, x:x + w] = True
    return out


# --- from renders to camera images --------------------------------------------------------------------------


def speckle(shape: tuple[int, int], contrast: float, grain_px: float, rng: np.random.Generator) -> np.ndarray:
    """Multiplicative laser speckle, mean 1, std ≈ ``contrast``: gamma-distributed.

    The sum of 1/contrast² looks, each the intensity of a complex Gaussian field blurred to ``grain_px``.
    """
    looks = max(1, round(1 / contrast**2))
    total = np.zeros(shape)
    for _ in range(looks):
        re, im = (cv2.GaussianBlur(rng.standard_normal(shape), (0, 0), grain_px) for _ in range(2))
        total += re * re + im * im
    return total / total.mean()


def face_samples(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """Points (left frame) on the two stripes across the flat face, and points spread over the face.

    Clear of the bore and the rim; the stripe points also 4 mm off the crossing.
    """
    part = design.part
    inner = part.bore_radius + part.bore_fillet_radius + 0.002
    outer = 0.85 * part.flat_radius
    planes = design.laser.planes()
    crossing = np.linalg.solve(np.stack([part.normal, planes[0][0], planes[1][0]]),
                               [part.normal @ part.centre, planes[0][1], planes[1][1]])
    stripes = []
    for plane in planes:
        point, direction, _ = stripe_line(part, plane)
        pts = point + np.linspace(-outer, outer, 101)[:, None] * direction
        radius = np.linalg.norm(pts - part.centre, axis=1)
        stripes.append(pts[(radius > inner) & (radius < outer) & (np.linalg.norm(pts - crossing, axis=1) > 0.004)])
    grid = np.stack(np.meshgrid(np.linspace(-outer, outer, 25), np.linspace(-outer, outer, 25)), -1).reshape(-1, 2)
    grid = grid[(np.hypot(*grid.T) < outer) & (np.hypot(*grid.T) > inner)]
    face = part.centre + np.concatenate([grid, np.zeros((len(grid), 1))], axis=1) @ part.rotation.T
    return np.concatenate(stripes), face


def sample(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear image values at pixel positions (N, 2)."""
    return map_coordinates(image, [pixels[:, 1], pixels[:, 0]], order=1, mode="nearest")


def stripe_peak(image: np.ndarray, pixels: np.ndarray, half: int = 3) -> float:
    """Median over stripe points of the image's maximum within ±``half`` px of each point's pixel."""
    peaks = []
    for u, v in np.rint(pixels).astype(int):
        window = image[max(v - half, 0):v + half + 1, max(u - half, 0):u + half + 1]
        if window.size:
            peaks.append(float(window.max()))
    return float(np.median(peaks))


def expose(design: Design, laser: dict[str, np.ndarray], ambient: dict[str, np.ndarray] | None,
           ) -> tuple[dict[str, np.ndarray], dict]:
    """The 8-bit images of the laser and ambient renders, and the numbers applied.

    Ambient scaled to its ratio of the stripe on the face, laser times each camera's own speckle, blur, exposure
    to the stripe's peak on the face (in the left camera), shot and read noise, quantisation, clipping at 255.
    """
    light, rig = design.light, design.rig
    sigma = light.blur_px
    blurred = {side: cv2.GaussianBlur(img, (0, 0), sigma) for side, img in laser.items()}
    stripes, face = face_samples(design)
    peak = stripe_peak(blurred["left"], rig.project("left", stripes))
    scale = 0.0
    if ambient is not None:
        face_ambient = float(np.median(sample(cv2.GaussianBlur(ambient["left"], (0, 0), sigma),
                                              rig.project("left", face))))
        scale = light.ratio * peak / face_ambient
    gain = light.stripe_peak_dn / (peak * (1 + light.ratio))
    e_per_dn = light.full_well_e / 255.0
    images = {}
    for k, side in enumerate(("left", "right")):
        grain = speckle(laser[side].shape, light.speckle_contrast, light.speckle_grain_px,
                        np.random.default_rng([design.seed, 2, k]))
        signal = laser[side] * grain + (scale * ambient[side] if ambient is not None else 0.0)
        electrons = gain * e_per_dn * np.maximum(cv2.GaussianBlur(signal, (0, 0), sigma), 0.0)
        noise = np.random.default_rng([design.seed, 3, k]).standard_normal(electrons.shape)
        codes = np.rint((electrons + noise * np.sqrt(electrons + light.read_noise_e**2)) / e_per_dn)
        images[side] = np.clip(codes, 0, 255).astype(np.uint8)
    return images, {"laser_peak_render": peak, "ambient_scale": scale, "gain_dn": gain}


# --- truth and files ----------------------------------------------------------------------------------------


FRAME_ID = "left_camera_optical_frame"


def truth(design: Design) -> dict:
    """The truth.json record (left optical frame, metres): cyl-sim's keys (cyl_locator/sim/truth.py) and more."""
    part, laser, bg, light, rig = design.part, design.laser, design.background, design.light, design.rig
    planes = laser.planes()
    lines, edges = [], []
    for k, plane in enumerate(planes):
        point, direction, _ = stripe_line(part, plane)
        flat = circle_crossings(point, direction, part.centre, part.flat_radius)
        lines.append({"line": k + 1, "on": True, "point": point.tolist(), "direction": direction.tolist(),
                      "flat_end_points": flat.tolist(),
                      "rim_points": circle_crossings(point, direction, part.centre, part.radius).tolist()})
        edges += flat.tolist()
    view = {}
    for side in ("left", "right"):
        cam = rig.camera(side)
        px = rig.project(side, rim_points(part, 0.0, 360))
        view[side] = bool(np.all((px >= RIM_MARGIN_PX) & (px <= [cam.width - 1 - RIM_MARGIN_PX,
                                                                  cam.height - 1 - RIM_MARGIN_PX])))
    return {
        "frame_id": FRAME_ID,
        "case": "mitsuba",
        "renderer": "mitsuba3",
        "seed": design.seed,
        "part": "random",
        "laser_on": True,
        "laser_lines": [True, True],
        "laser": {"position": laser.position.tolist(), "direction": laser.direction.tolist(),
                  "plane_normals": [n.tolist() for n, _ in planes], "cross_angle_deg": laser.cross_deg,
                  "fan_angle_deg": laser.fov_deg},
        "laser_planes": [{"normal": n.tolist(), "distance": d} for n, d in planes],
        "ambient": light.ratio,  # the room light on the face over the laser stripe's peak (0: none)
        "background_distance": float(bg.normal @ bg.point / bg.normal[2]),  # where the left optical axis meets it
        "sensor_bits": 8,
        "centre": part.centre.tolist(),
        "normal": part.normal.tolist(),
        "radius": part.radius,
        "fillet_radius": part.fillet_radius,
        "flat_radius": part.flat_radius,
        "bore_radius": part.bore_radius,
        "length": part.length,
        "tilt_deg": math.degrees(math.acos(np.clip(-part.normal @ rig.viewing_axis(), -1.0, 1.0))),
        "in_view": view,
        "lines": lines,
        "edge_points": edges,
        "conditions": conditions(design),
        "drawn": {
            "rig": design.rig_drawn,
            "ambient_ratio": light.ratio,
            "area_light_fraction": light.area_fraction,
            "face": vars(part.face), "side": vars(part.side),
            "bore_fillet_radius": part.bore_fillet_radius,
            "ring_period_m": part.ring_period, "ring_contrast": part.ring_contrast,
            "roll_rad": part.roll,
            "background": {"kind": bg.kind, "albedo": bg.albedo, "contrast": bg.contrast, "period_m": bg.period,
                           "point": bg.point.tolist(), "normal": bg.normal.tolist()},
            "laser": {"direction": laser.rotation[:, 2].tolist(), "fov_deg": laser.fov_deg,
                      "cross_deg": laser.cross_deg, "sigma_texels": laser.sigma_texels, "texels": laser.texels},
            "chord_fractions": chord_fractions(part, laser),
            "min_chord_fraction": design.min_chord_fraction,
            "speckle_contrast": light.speckle_contrast, "speckle_grain_px": light.speckle_grain_px,
            "blur_px": light.blur_px, "stripe_peak_dn": light.stripe_peak_dn,
            "full_well_e": light.full_well_e, "read_noise_e": light.read_noise_e,
        },
    }


FILES = ("left.png", "right.png", "stereo.yaml", "truth.json")


def is_rendered(folder: Path, seed: int, spp: int) -> bool:
    """Whether ``folder`` holds a complete scene of this seed at this sample count."""
    if not all((folder / name).is_file() for name in FILES):
        return False
    record = json.loads((folder / "truth.json").read_text())
    render = record.get("render", {})
    return record.get("seed") == seed and render.get("spp") == spp and render.get("family_version") == FAMILY_VERSION


def render_scene(design: Design, folder: Path, spp: int) -> float:
    """Render one design into ``folder``; returns the render time (s)."""
    start = time.perf_counter()
    ambient_spp = max(1, spp // AMBIENT_SPP_DIVISOR)
    with tempfile.TemporaryDirectory() as tmp:
        shape_dicts = shapes(design, Path(tmp))
        laser, covered = render_laser(design, shape_dicts, spp)
        ambient = None
        if design.light.ratio > 0:
            ambient = render_views(scene_dict(design, Path(tmp), ambient_emitters(design), AMBIENT_INTEGRATOR,
                                              shape_dicts), design.rig, ambient_spp, design.seed + 7)
    images, exposure = expose(design, laser, ambient)
    seconds = time.perf_counter() - start
    folder.mkdir(parents=True, exist_ok=True)
    for side, image in images.items():
        cv2.imwrite(str(folder / f"{side}.png"), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    save_stereo_yaml(design.rig, folder / "stereo.yaml", {"method": "mitsuba family (drawn, exact)"})
    record = truth(design)
    record["render"] = {"family_version": FAMILY_VERSION, "spp": spp, "ambient_spp": ambient_spp if ambient else 0,
                        "mitsuba": mi.__version__, "variant": mi.variant(), "seconds": seconds, **covered,
                        **exposure}
    (folder / "truth.json").write_text(json.dumps(record, indent=1) + "\n")
    return seconds


def pick_seeds(first: int, count: int, wanted: list[set[str]]) -> list[int]:
    """``count`` seeds from ``first`` on; with ``wanted``, for each tag set the next seed whose scene has them."""
    if not wanted:
        return list(range(first, first + count))
    seeds, seed = [], first
    for tags in wanted:
        while not tags <= set(conditions(draw_design(seed))) or seed in seeds:
            seed += 1
        seeds.append(seed)
        seed = first
    return seeds


def render_family(out: Path, seeds: list[int], spp: int) -> list[Path]:
    """Render ``scene_NNN/`` for each seed into ``out`` (kept if already rendered); returns the folders."""
    folders = []
    for k, seed in enumerate(seeds):
        folder = out / f"scene_{k:03d}"
        folders.append(folder)
        if is_rendered(folder, seed, spp):
            print(f"{folder}: cached", file=sys.stderr)
            continue
        design = draw_design(seed)
        seconds = render_scene(design, folder, spp)
        print(f"{folder}: seed {seed}, {', '.join(conditions(design))}; {seconds:.1f} s", file=sys.stderr)
    return folders


# --- the locator on the family ------------------------------------------------------------------------------


def locate_errors(folder: Path) -> dict:
    """Run ``cyl-locate`` on a scene; its answer's errors against truth.json (mm, degrees)."""
    exe = Path(sys.executable).parent / "cyl-locate"
    result = subprocess.run([str(exe), "--calib", str(folder / "stereo.yaml"), "--left", str(folder / "left.png"),
                             "--right", str(folder / "right.png")], capture_output=True, text=True, timeout=300,
                            check=False)
    record = json.loads(result.stdout.strip().splitlines()[-1]) if result.stdout.strip() else {}
    t = json.loads((folder / "truth.json").read_text())
    row = {"scene": folder.name, "conditions": t["conditions"], "radius_mm": 1000 * t["radius"], "ok": False,
           "error": record.get("error") or result.stderr.strip()[-200:]}
    if "position" in record:
        c, n = np.array(t["centre"]), np.array(t["normal"])
        e = np.array(record["position"]) - c
        along = float(e @ n)
        row.update(ok=True, plane_mm=1000 * along, radial_mm=1000 * float(np.linalg.norm(e - along * n)),
                   normal_deg=math.degrees(math.acos(np.clip(np.array(record["normal"]) @ n, -1, 1))),
                   radius_err_mm=1000 * (record["radius"] - t["radius"]), method=record["quality"]["method"],
                   score=record["quality"]["score"])
    return row


def error_table(rows: list[dict]) -> str:
    """Markdown table of the locator's errors per scene, and their median / max over the located scenes."""
    lines = ["| scene | R (mm) | conditions | method | score | plane (mm) | radial (mm) | normal (deg) | "
             "radius err (mm) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        head = f"| {r['scene']} | {r['radius_mm']:.1f} | {', '.join(r['conditions'])} |"
        if r["ok"]:
            lines.append(f"{head} {r['method']} | {r['score']:.2f} | {r['plane_mm']:+.3f} | {r['radial_mm']:.3f} | "
                         f"{r['normal_deg']:.3f} | {r['radius_err_mm']:+.3f} |")
        else:
            lines.append(f"{head} failed: {r['error']} | | | | | |")
    ok = [r for r in rows if r["ok"]]
    if ok:
        cells = [np.abs([r[key] for r in ok]) for key in ("plane_mm", "radial_mm", "normal_deg", "radius_err_mm")]
        lines.append(f"| **median / max of \\|error\\|** | | {len(ok)} of {len(rows)} located | | | "
                     + " | ".join(f"{np.median(c):.3f} / {c.max():.3f}" for c in cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command line: render the family (cached) and optionally run the locator on it."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=CACHE, help="folder of the scene_NNN/ folders")
    parser.add_argument("--n", type=int, default=12, help="number of scenes (seeds S, S+1, ...)")
    parser.add_argument("--seed", type=int, default=0, help="first seed S")
    parser.add_argument("--spp", type=int, default=16, help="Mitsuba samples per pixel")
    parser.add_argument("--each", nargs="+", default=[], metavar="TAG[+TAG]",
                        help="instead of --n: one scene per tag set, the first seed from S on with those conditions")
    parser.add_argument("--locate", type=Path, metavar="TABLE.md",
                        help="run cyl-locate on every scene and write the error table (with its provenance) here")
    args = parser.parse_args(argv)
    prov = provenance.record(__file__, MEASURES)
    seeds = pick_seeds(args.seed, args.n, [set(tags.split("+")) for tags in args.each])
    folders = render_family(args.out, seeds, args.spp)
    if args.locate:
        table = error_table([locate_errors(folder) for folder in folders])
        args.locate.write_text("\n".join(provenance.markdown(prov)) + "\n\n" + table)
        print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
