"""Scene description of the simulated cell: part, pose, laser, lighting, sensor, background.

All positions and directions are in the left camera optical frame (metres); angles in radians unless a
name ends in ``_deg``. Defaults come from ``config/sim.yaml`` and ``config/parts.yaml``.
"""

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cyl_locator.calibration import StereoRig, load_rig
from cyl_locator.parts import Part, load_parts
from cyl_locator.paths import config_file
from cyl_locator.yaml_io import read_yaml


def unit(v: np.ndarray) -> np.ndarray:
    """The vector scaled to length 1."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Pose:
    """Face centre and unit outward face normal (pointing toward the cameras); roll turns the texture."""

    centre: np.ndarray
    normal: np.ndarray
    roll: float = 0.0

    def frame(self) -> np.ndarray:
        """Rows ex, ey, ez of the part frame (ez = outward normal) in the left optical frame."""
        ez = unit(self.normal)
        helper = np.array([1.0, 0.0, 0.0]) if abs(ez[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        ex = unit(helper - ez * (helper @ ez))
        ey = np.cross(ez, ex)
        c, s = np.cos(self.roll), np.sin(self.roll)
        return np.stack([c * ex + s * ey, -s * ex + c * ey, ez])


@dataclass(frozen=True)
class Laser:
    """Cross-line laser projector: two light planes through ``position`` containing ``direction``."""

    position: np.ndarray
    direction: np.ndarray
    baseline_direction: np.ndarray
    cross_angle_deg: float
    fan_angle_deg: float
    waist_sigma: float
    rayleigh_range: float
    peak_irradiance: float
    reference_distance: float
    speckle_contrast: float
    speckle_grain_px: float
    on: bool = True
    lines: tuple[bool, bool] = (True, True)

    def axes(self) -> np.ndarray:
        """Rows xp, yp, zp of the projector frame; xp is the baseline projected normal to zp."""
        zp = unit(self.direction)
        b = np.asarray(self.baseline_direction, dtype=float)
        xp = unit(b - zp * (b @ zp))
        return np.stack([xp, np.cross(zp, xp), zp])

    def line_directions(self) -> np.ndarray:
        """(2, 3) unit in-plane fan directions of line 1 and line 2 (normal to the projector axis)."""
        xp, yp, _ = self.axes()
        a = np.deg2rad(self.cross_angle_deg) + np.array([0.0, np.pi / 2])
        return np.cos(a)[:, None] * xp + np.sin(a)[:, None] * yp

    def plane_normals(self) -> np.ndarray:
        """(2, 3) unit normals of the two light planes."""
        zp = self.axes()[2]
        return np.stack([unit(np.cross(u, zp)) for u in self.line_directions()])

    def sigma(self, distance: np.ndarray) -> np.ndarray:
        """Gaussian 1-sigma half-width of a line (m) at a distance from the projector (m)."""
        return self.waist_sigma * np.sqrt(1.0 + (np.asarray(distance) / self.rayleigh_range) ** 2)


@dataclass(frozen=True)
class Lighting:
    """Room light: ``ambient`` irradiance, a share from ``direction`` (toward the light), rest diffuse."""

    ambient: float
    direction: np.ndarray
    diffuse_fraction: float


@dataclass(frozen=True)
class Sensor:
    """Exposure and noise of both cameras (identical sensors)."""

    exposure: float
    full_well_e: float
    read_noise_e: float
    black_level_dn: float
    blur_sigma_px: float
    supersample: int
    bits: int = 8                 # 8: uint8 images; 12: uint16 images holding 12-bit values
    msb_aligned: bool = False     # 12-bit values shifted to the top of the 16-bit word (x16)


@dataclass(frozen=True)
class Background:
    """Textured plane behind the part: n·X = distance·n_z along the left optical axis."""

    distance: float
    normal: np.ndarray
    albedo: float
    texture_scale: float
    specular: float
    shininess: float
    texture_contrast: float = 1.1  # peak-to-peak albedo variation of the mottled texture (relative)
    tile_size: float = 0.0         # > 0: a high-contrast checker of this square size (m) instead

    def plane(self) -> tuple[np.ndarray, float]:
        """(n, d) with n·X = d for points on the plane; n is unit and faces the cameras."""
        n = unit(self.normal)
        return n, float(n @ np.array([0.0, 0.0, self.distance]))


@dataclass(frozen=True)
class Scene:
    """Everything one rendered stereo pair depends on."""

    part: Part | None
    pose: Pose
    laser: Laser
    lighting: Lighting
    sensor: Sensor
    background: Background
    seed: int = 0
    case: str = "nominal"

    def with_(self, **changes: object) -> "Scene":
        """A copy with some fields replaced."""
        return replace(self, **changes)


@dataclass(frozen=True)
class SimConfig:
    """The simulated cell's defaults: rig, part table and a nominal scene template."""

    rig: StereoRig
    parts: dict[str, Part]
    working_distance: float
    template: Scene = field(repr=False)

    def nominal_pose(self, distance: float | None = None) -> Pose:
        """Face centre on the bisector of the two optical axes, facing the rig."""
        return nominal_pose(self.rig, self.working_distance if distance is None else distance)

    def scene(self, part: str | None = None, pose: Pose | None = None, seed: int = 0) -> Scene:
        """The template scene with a part from the table (first one by default) at a pose."""
        chosen = self.parts[part] if part else next(iter(self.parts.values()))
        return self.template.with_(part=chosen, pose=pose or self.nominal_pose(), seed=seed)


def nominal_pose(rig: StereoRig, distance: float) -> Pose:
    """Point at ``distance`` along the bisector of the optical axes, from the baseline midpoint."""
    mid = 0.5 * (rig.camera_centre("left") + rig.camera_centre("right"))
    axis = rig.viewing_axis()
    centre = mid + distance * axis
    return Pose(centre=centre, normal=-axis)


def load_sim_config(path: str | Path | None = None, rig: StereoRig | None = None,
                    parts: str | Path | None = None) -> SimConfig:
    """Load ``config/sim.yaml`` (or ``path``); ``rig`` overrides the rig file it names."""
    path = Path(path or config_file("sim.yaml"))
    doc = read_yaml(path)
    rig = rig or load_rig(path.parent / doc["rig_calibration"])
    table = load_parts(parts or path.parent / "parts.yaml")
    distance = float(doc["working_distance"])
    las = doc["laser"]
    position = np.array(las["position"], dtype=float)
    target = nominal_pose(rig, float(las["aim_distance"])).centre
    baseline = rig.camera_centre("right") - rig.camera_centre("left")
    laser = Laser(
        position=position, direction=unit(target - position), baseline_direction=unit(baseline),
        cross_angle_deg=float(las["cross_angle_deg"]), fan_angle_deg=float(las["fan_angle_deg"]),
        waist_sigma=float(las["waist_sigma"]), rayleigh_range=float(las["rayleigh_range"]),
        peak_irradiance=float(las["peak_irradiance"]), reference_distance=float(np.linalg.norm(target - position)),
        speckle_contrast=float(las["speckle_contrast"]), speckle_grain_px=float(las["speckle_grain_px"]),
    )
    light = doc["lighting"]
    lighting = Lighting(ambient=float(light["ambient"]), direction=unit(light["direction"]),
                        diffuse_fraction=float(light["diffuse_fraction"]))
    sen = doc["sensor"]
    sensor = Sensor(exposure=float(sen["exposure"]), full_well_e=float(sen["full_well_e"]),
                    read_noise_e=float(sen["read_noise_e"]), black_level_dn=float(sen["black_level_dn"]),
                    blur_sigma_px=float(sen["blur_sigma_px"]), supersample=int(sen["supersample"]))
    bg = doc["background"]
    background = Background(distance=float(bg["distance"]), normal=unit(bg["normal"]), albedo=float(bg["albedo"]),
                            texture_scale=float(bg["texture_scale"]), specular=float(bg["specular"]),
                            shininess=float(bg["shininess"]))
    template = Scene(part=next(iter(table.values())), pose=nominal_pose(rig, distance), laser=laser,
                     lighting=lighting, sensor=sensor, background=background)
    return SimConfig(rig=rig, parts=table, working_distance=distance, template=template)
