"""Render a stereo pair of a scene: per-pixel ray casting through the real lens model of each camera.

Rendering is split in two stages so the camera driver can re-expose a static scene cheaply:
``Renderer.render`` ray-casts and shades (radiance maps: room light and each laser line separately,
with lens blur and speckle), ``expose`` adds shot/read noise, quantises to 8 bits and saturates.
Radiance is relative: 255 * exposure DN for a white surface facing the room light at ambient 1.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.rig import SIDES
from cyl_locator.parts import Part
from cyl_locator.sim import laser as laser_model
from cyl_locator.sim.geometry import BACKGROUND, BORE, FACE, FILLET, SIDE, Hits, cast
from cyl_locator.sim.scene import Background, Scene
from cyl_locator.sim.texture import band_limited_rings, fractal_noise, value_noise


@dataclass
class CameraImage:
    """Noise-free radiance of one camera at sensor resolution: room light and each laser line."""

    ambient: np.ndarray
    laser: np.ndarray

    def radiance(self, laser_on: bool, lines: tuple[bool, bool]) -> np.ndarray:
        """Total radiance with the given laser state."""
        total = self.ambient.copy()
        if laser_on:
            for i, enabled in enumerate(lines):
                if enabled:
                    total += self.laser[i]
        return total


def albedo(scene: Scene, hits: Hits, focal_px: float) -> np.ndarray:
    """Diffuse reflectance at hit points: wound rings and fibres on the face, mottled background.

    ``focal_px`` sets the pixel footprint (hit distance / focal length) that band-limits the rings.
    """
    out = np.zeros(len(hits.t))
    loc, s, part = hits.local, hits.surface, scene.part
    seed = scene.seed
    bg = s == BACKGROUND
    if np.any(bg):
        out[bg] = _background_albedo(scene.background, loc[bg], hits.t[bg] / focal_px, seed)
    if part is None:
        return out
    face = s == FACE
    if np.any(face):
        x, y = loc[face, 0], loc[face, 1]
        rho = np.hypot(x, y)
        phase = 2 * np.pi * _hash_phase(seed)
        footprint = hits.t[face] / focal_px
        rings = 1 + part.ring_contrast * band_limited_rings(rho, part.ring_period, phase, footprint)
        fibres = fractal_noise(x / 0.0006, y / 0.0006, seed + 23)
        winding = fractal_noise(x / 0.002, y / 0.002, seed + 29)
        wound = part.albedo * rings * (0.88 + 0.24 * fibres) * (0.8 + 0.4 * winding)
        if part.label_radius > 0:
            on_label = rho < part.label_radius
            wound[on_label] = _label_albedo(part, x[on_label], y[on_label], fibres[on_label], seed)
        out[face] = wound
    curved = (s == FILLET) | (s == SIDE) | (s == BORE)
    if np.any(curved):
        arc = np.arctan2(loc[curved, 1], loc[curved, 0]) * part.radius
        n = fractal_noise(arc / 0.001, loc[curved, 2] / 0.003, seed + 37)
        winding = fractal_noise(arc / 0.002, loc[curved, 2] / 0.002, seed + 41)
        base = np.where(s[curved] == BORE, 0.3, part.side_albedo)
        out[curved] = base * (0.85 + 0.3 * n) * (0.8 + 0.4 * winding)
    return out


def _square_wave(u: np.ndarray, size: float, footprint: np.ndarray) -> np.ndarray:
    """±1 square wave of period 2 ``size`` along u, its edges smoothed over the pixel footprint (m)."""
    return np.clip(np.sin(np.pi * u / size) * size / (np.pi * np.maximum(footprint, 1e-9)), -1.0, 1.0)


def _background_albedo(background: Background, loc: np.ndarray, footprint: np.ndarray, seed: int) -> np.ndarray:
    """Mottled (or checkered) background albedo at background-plane coordinates (m)."""
    scale = background.texture_scale
    n = fractal_noise(loc[:, 0] / scale, loc[:, 1] / scale, seed + 11, octaves=4)
    if background.tile_size > 0:
        tiles = _square_wave(loc[:, 0], background.tile_size, footprint) * _square_wave(
            loc[:, 1], background.tile_size, footprint)
        return background.albedo * np.clip(1 + 0.5 * background.texture_contrast * tiles + 0.2 * (n - 0.5), 0.02, None)
    return background.albedo * np.clip(1 + background.texture_contrast * (n - 0.5), 0.0, None)


def _label_albedo(part: Part, x: np.ndarray, y: np.ndarray, fibres: np.ndarray, seed: int) -> np.ndarray:
    """A printed paper label: rows of glyph blocks (about 2 x 2.4 mm) in ink on paper, face coordinates (m)."""
    pitch, glyph = 0.004, 0.002
    row = np.floor(y / pitch)
    in_row = np.abs(y / pitch - row - 0.5) < 0.3
    ink = np.clip((value_noise(x / glyph, row * 7.31, seed + 53) - 0.5) / 0.04, 0.0, 1.0) * in_row
    paper = part.label_albedo * (0.96 + 0.08 * fibres)
    return paper + (part.ink_albedo - paper) * ink


def _hash_phase(seed: int) -> float:
    return float(np.random.default_rng([seed, 99]).random())


def shade(scene: Scene, hits: Hits, view: np.ndarray, focal_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(ambient (N,), laser (2, N)) radiance toward the camera; ``view`` = unit ray directions."""
    light = scene.lighting
    a = albedo(scene, hits, focal_px)
    hit = hits.surface >= BACKGROUND
    cos_l = np.clip(hits.normal @ light.direction, 0.0, None)
    ambient = np.where(hit, a * light.ambient * (light.diffuse_fraction + (1 - light.diffuse_fraction) * cos_l), 0.0)
    lasers = np.zeros((2, len(a)))
    idx = np.flatnonzero(hit)
    e = laser_model.irradiance(scene.laser, hits.point[idx], hits.normal[idx])
    lit = np.flatnonzero(e.max(axis=0) > 0)
    if len(lit):
        idx, e = idx[lit], e[:, lit]
        rel = hits.point[idx] - scene.laser.position
        dist = np.linalg.norm(rel, axis=1)
        from_laser = cast(scene.laser.position, rel / dist[:, None], scene.part, scene.pose, scene.background)
        visible = from_laser.t >= dist - 1e-5
        e *= visible
        lasers[:, idx] = a[idx] * e
        bg = hits.surface[idx] == BACKGROUND
        if scene.background.specular > 0 and np.any(bg):
            v_in = rel[bg] / dist[bg, None]
            nrm = hits.normal[idx[bg]]
            reflected = v_in - 2 * np.einsum("ij,ij->i", v_in, nrm)[:, None] * nrm
            lobe = np.clip(-np.einsum("ij,ij->i", reflected, view[idx[bg]]), 0.0, None) ** scene.background.shininess
            lasers[:, idx[bg]] += scene.background.specular * e[:, bg] * lobe
    return ambient, lasers


def speckle(shape: tuple[int, int], contrast: float, grain_px: float, rng: np.random.Generator) -> np.ndarray:
    """Multiplicative laser speckle, mean 1 and std ≈ ``contrast``: gamma-distributed sum of fields."""
    if contrast <= 0:
        return np.ones(shape)
    looks = max(1, round(1.0 / contrast**2))
    total = np.zeros(shape)
    for _ in range(looks):
        re = cv2.GaussianBlur(rng.standard_normal(shape), (0, 0), grain_px)
        im = cv2.GaussianBlur(rng.standard_normal(shape), (0, 0), grain_px)
        total += re * re + im * im
    return total / total.mean()


def camera_speckle(scene: Scene, camera_index: int, shape: tuple[int, int]) -> np.ndarray:
    """The speckle pattern one camera (0 left, 1 right) sees: its own draw, fixed by the scene seed."""
    rng = np.random.default_rng([scene.seed, camera_index, 1])
    return speckle(shape, scene.laser.speckle_contrast, scene.laser.speckle_grain_px, rng)


class Renderer:
    """Renders scenes for one rig; caches the viewing rays of both cameras' pixel centres.

    Anti-aliasing is adaptive: pixels whose 3 x 3 neighbourhood sees more than one surface (rims,
    silhouettes, the bore edge) are re-cast with ``supersample`` x ``supersample`` samples and averaged.
    """

    def __init__(self, rig: StereoRig, supersample: int = 2) -> None:
        self.rig = rig
        self.supersample = int(supersample)
        self._rays: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._grain: dict[int, tuple[tuple, np.ndarray]] = {}  # per camera: (what it depends on, speckle)

    def pixel_rays(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(origin, unit directions (H * W, 3)) through every pixel centre, left frame."""
        if side not in self._rays:
            cam = self.rig.camera(side)
            uu, vv = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
            self._rays[side] = self.rig.rays(side, np.stack([uu.ravel(), vv.ravel()], axis=1))
        return self._rays[side]

    def cast_pixels(self, scene: Scene, side: str, pixels: np.ndarray) -> Hits:
        """Ray-cast given pixel positions (N, 2) of one camera (for tests and ground truth)."""
        origin, dirs = self.rig.rays(side, pixels)
        return cast(origin, dirs, scene.part, scene.pose, scene.background)

    def render(self, scene: Scene) -> dict[str, CameraImage]:
        """Noise-free radiance maps of both cameras."""
        return {side: self._render_side(scene, side, k) for k, side in enumerate(SIDES)}

    def _shade_rays(self, scene: Scene, origin: np.ndarray, dirs: np.ndarray,
                    focal_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hits = cast(origin, dirs, scene.part, scene.pose, scene.background)
        ambient, lasers = shade(scene, hits, dirs, focal_px)
        return hits.surface, ambient, lasers

    def _speckle(self, scene: Scene, index: int, shape: tuple[int, int]) -> np.ndarray:
        """:func:`camera_speckle`, drawn again only when the seed or the laser's speckle changed, not per pose."""
        key = (scene.seed, scene.laser.speckle_contrast, scene.laser.speckle_grain_px, shape)
        if index not in self._grain or self._grain[index][0] != key:
            self._grain[index] = (key, camera_speckle(scene, index, shape))
        return self._grain[index][1]

    def _render_side(self, scene: Scene, side: str, index: int) -> CameraImage:
        cam = self.rig.camera(side)
        h, w = cam.height, cam.width
        focal = float(cam.K[0, 0])
        origin, dirs = self.pixel_rays(side)
        surface, ambient, lasers = self._shade_rays(scene, origin, dirs, focal)
        s = self.supersample
        if s > 1:
            surf = (surface.reshape(h, w) + 1).astype(np.uint8)
            edge = cv2.dilate(surf, np.ones((3, 3), np.uint8)) != cv2.erode(surf, np.ones((3, 3), np.uint8))
            flagged = np.flatnonzero(edge.ravel())
            if len(flagged):
                offsets = (np.arange(s) + 0.5) / s - 0.5
                du, dv = (a.ravel() for a in np.meshgrid(offsets, offsets))
                px = np.stack([flagged % w, flagged // w], axis=1).astype(float)
                sub = (px[:, None, :] + np.stack([du, dv], axis=1)[None]).reshape(-1, 2)
                o_sub, d_sub = self.rig.rays(side, sub)
                _, amb_sub, las_sub = self._shade_rays(scene, o_sub, d_sub, focal)
                ambient[flagged] = amb_sub.reshape(-1, s * s).mean(axis=1)
                lasers[:, flagged] = las_sub.reshape(2, -1, s * s).mean(axis=2)

        def to_sensor(values: np.ndarray) -> np.ndarray:
            img = values.reshape(h, w)
            sigma = scene.sensor.blur_sigma_px
            return cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0 else img

        grain = self._speckle(scene, index, (h, w))
        laser = np.stack([to_sensor(lasers[i]) * grain for i in range(2)])
        return CameraImage(ambient=to_sensor(ambient), laser=laser)


def expose(image: CameraImage, scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """The sensor's image: exposure, shot and read noise (electrons), black level, quantisation, saturation.

    8-bit sensors give uint8; 12-bit sensors uint16 holding 0-4095 (or, ``msb_aligned``, those x16).
    ``black_level_dn`` is in 8-bit DN whatever the bit depth.
    """
    sensor = scene.sensor
    top = float(2**sensor.bits - 1)
    signal_dn = top * (sensor.exposure * image.radiance(scene.laser.on, scene.laser.lines)
                       + sensor.black_level_dn / 255.0)
    e_per_dn = sensor.full_well_e / top
    electrons = signal_dn * e_per_dn
    noise = rng.standard_normal(electrons.shape) * np.sqrt(np.maximum(electrons, 0.0) + sensor.read_noise_e**2)
    codes = np.clip(np.rint((electrons + noise) / e_per_dn), 0, top)
    if sensor.bits == 8:
        return codes.astype(np.uint8)
    return (codes * (2 ** (16 - sensor.bits) if sensor.msb_aligned else 1)).astype(np.uint16)


def expose_pair(pair: dict[str, CameraImage], scene: Scene, frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Both 8-bit images of a rendered pair; ``frame`` varies the noise between captures."""
    return tuple(expose(pair[side], scene, np.random.default_rng([scene.seed, k, 2, frame]))
                 for k, side in enumerate(SIDES))
