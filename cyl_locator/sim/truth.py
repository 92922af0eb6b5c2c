"""Ground-truth record of a scene, in the left camera optical frame (metres), as written to truth.json."""

import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.sim.laser import plane_trace
from cyl_locator.sim.scene import Scene, unit

FRAME_ID = "left_camera_optical_frame"
IN_VIEW_MARGIN_PX = 5.0


def circle_crossings(point: np.ndarray, direction: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """The two points where a line in the face plane crosses a circle about the face centre."""
    w = point - centre
    b = direction @ w
    disc = b * b - (w @ w - radius**2)
    if disc < 0:
        return np.zeros((0, 3))
    s = -b + np.array([-1.0, 1.0]) * np.sqrt(disc)
    return point + s[:, None] * direction


def rim_points(scene: Scene, count: int = 360) -> np.ndarray:
    """Points (count, 3) on the outer rim circle of the part's face."""
    ex, ey, _ = scene.pose.frame()
    a = np.linspace(0, 2 * np.pi, count, endpoint=False)
    r = scene.part.radius
    return scene.pose.centre + r * (np.cos(a)[:, None] * ex + np.sin(a)[:, None] * ey)


def laser_chords(scene: Scene) -> list[float]:
    """Length (m) of each laser line's trace across the flat face (0 where it misses the face)."""
    centre, normal = np.asarray(scene.pose.centre, dtype=float), unit(scene.pose.normal)
    out = []
    for i in range(2):
        point, direction = plane_trace(scene.laser, i, centre, normal)
        ends = circle_crossings(point, direction, centre, scene.part.flat_radius)
        out.append(float(np.linalg.norm(ends[1] - ends[0])) if len(ends) else 0.0)
    return out


def in_view(rig: StereoRig, scene: Scene) -> dict[str, bool]:
    """Whether the whole outer rim is inside each image (with a small margin)."""
    out = {}
    for side in ("left", "right"):
        cam = rig.camera(side)
        px = rig.project(side, rim_points(scene))
        out[side] = bool(np.all((px >= IN_VIEW_MARGIN_PX) & (px <= [cam.width - 1 - IN_VIEW_MARGIN_PX,
                                                                     cam.height - 1 - IN_VIEW_MARGIN_PX])))
    return out


def tilt_deg(scene: Scene, rig: StereoRig) -> float:
    """Angle between the face normal and the rig's nominal viewing axis (degrees)."""
    return float(np.degrees(np.arccos(np.clip(-unit(scene.pose.normal) @ rig.viewing_axis(), -1, 1))))


def ground_truth(scene: Scene, rig: StereoRig) -> dict:
    """The truth record: face centre and normal, part geometry, the laser traces and edge points."""
    laser = scene.laser
    record: dict = {
        "frame_id": FRAME_ID,
        "case": scene.case,
        "seed": scene.seed,
        "part": scene.part.name if scene.part else None,
        "laser_on": laser.on,
        "laser_lines": list(laser.lines),
        "laser": {"position": laser.position.tolist(), "direction": unit(laser.direction).tolist(),
                  "plane_normals": laser.plane_normals().tolist(), "cross_angle_deg": laser.cross_angle_deg,
                  "fan_angle_deg": laser.fan_angle_deg},
        "exposure": scene.sensor.exposure,
        "ambient": scene.lighting.ambient,
        "background_distance": scene.background.distance,
        "sensor_bits": scene.sensor.bits,
    }
    if scene.part is None:
        return record
    part, pose = scene.part, scene.pose
    centre, normal = np.asarray(pose.centre, dtype=float), unit(pose.normal)
    lines, edges = [], []
    for i in range(2):
        point, direction = plane_trace(laser, i, centre, normal)
        # the trace point nearest the face centre
        point = point + direction * (direction @ (centre - point))
        flat = circle_crossings(point, direction, centre, part.flat_radius)
        lit = laser.on and laser.lines[i]
        lines.append({"line": i + 1, "on": lit, "point": point.tolist(), "direction": direction.tolist(),
                      "flat_end_points": flat.tolist(),
                      "rim_points": circle_crossings(point, direction, centre, part.radius).tolist()})
        if lit:
            edges += flat.tolist()
    record.update({
        "centre": centre.tolist(),
        "normal": normal.tolist(),
        "radius": part.radius,
        "fillet_radius": part.fillet_radius,
        "flat_radius": part.flat_radius,
        "bore_radius": part.bore_radius,
        "length": part.length,
        "tilt_deg": tilt_deg(scene, rig),
        "in_view": in_view(rig, scene),
        "lines": lines,
        "edge_points": edges,
    })
    return record
