"""The part's shape from its part-table entry: ray casting and surface normals in the part frame.

The part frame has its origin at the face centre, z along the outward face normal; the face is the annulus
z = 0 between the bore and the rounded edge, the body lies at z < 0 down to -length (metres). Used to
render the views the coarse recogniser's templates and outlines are built from, and by the simulator.
"""

import numpy as np

from cyl_locator.parts import Part

NONE, FACE, FILLET, SIDE, BORE = -1, 1, 2, 3, 4  # surface ids of a hit
_TRACE_ITERATIONS = 80
_HIT_EPS = 1e-10


def _cylinder_roots(o: np.ndarray, d: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit ray parameters of the infinite cylinder x² + y² = r² (NaN where missed)."""
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2.0 * (o[0] * d[:, 0] + o[1] * d[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        return (-b - root) / (2.0 * a), (-b + root) / (2.0 * a)


def _trace_fillet(o: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray, part: Part) -> np.ndarray:
    """Sphere-trace the quarter torus of the rounded edge between t0 and t1; NaN where missed."""
    major, minor = part.flat_radius, part.fillet_radius
    t = t0.copy()
    result = np.full(len(t), np.nan)
    active = np.arange(len(t))
    for _ in range(_TRACE_ITERATIONS):
        if not len(active):
            break
        p = o + t[active, None] * d[active]
        rho = np.hypot(p[:, 0], p[:, 1])
        dist = np.hypot(rho - major, p[:, 2] + minor) - minor
        hit = dist < _HIT_EPS
        result[active[hit]] = t[active[hit]]
        t[active] += np.maximum(dist, 0.0)
        active = active[~hit & (t[active] <= t1[active])]
    if len(active):  # grazing rays that converge slowly: accept when within 0.1 µm
        p = o + t[active, None] * d[active]
        dist = np.hypot(np.hypot(p[:, 0], p[:, 1]) - major, p[:, 2] + minor) - minor
        close = dist < 1e-7
        result[active[close]] = t[active[close]]
    return result


def cast_part(o: np.ndarray, d: np.ndarray, part: Part) -> tuple[np.ndarray, np.ndarray]:
    """Nearest part hit (t, surface id) for rays o + t d in the part frame."""
    n = len(d)
    t_best = np.full(n, np.inf)
    surface = np.full(n, NONE, dtype=np.int8)

    def take(t: np.ndarray, sid: int) -> None:
        better = np.isfinite(t) & (t > 0) & (t < t_best)
        t_best[better] = t[better]
        surface[better] = sid

    with np.errstate(invalid="ignore", divide="ignore"):
        t_plane = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.nan)
        rho2 = (o[0] + t_plane * d[:, 0]) ** 2 + (o[1] + t_plane * d[:, 1]) ** 2
    on_face = (rho2 <= part.flat_radius**2) & (rho2 >= part.bore_radius**2) & (o[2] > 0)
    take(np.where(on_face, t_plane, np.nan), FACE)

    t_in, t_out = _cylinder_roots(o, d, part.radius)
    z_in = o[2] + t_in * d[:, 2]
    take(np.where((z_in <= -part.fillet_radius) & (z_in >= -part.length), t_in, np.nan), SIDE)

    if part.bore_radius > 0:
        into_bore = (rho2 < part.bore_radius**2) & (o[2] > 0)
        _, t_wall = _cylinder_roots(o, d, part.bore_radius)
        z_wall = o[2] + t_wall * d[:, 2]
        take(np.where(into_bore & (z_wall >= -part.length) & (t_wall > t_plane), t_wall, np.nan), BORE)

    if part.fillet_radius > 0:
        with np.errstate(invalid="ignore", divide="ignore"):
            za = np.where(d[:, 2] != 0, (0.0 - o[2]) / d[:, 2], -np.inf)
            zb = np.where(d[:, 2] != 0, (-part.fillet_radius - o[2]) / d[:, 2], np.inf)
        lo = np.fmax(np.fmax(np.minimum(za, zb), t_in), 0.0)
        hi = np.fmin(np.maximum(za, zb), t_out)
        candidates = np.flatnonzero(np.isfinite(t_in) & (lo < hi) & (surface != FACE))
        if len(candidates):
            t_f = np.full(n, np.nan)
            t_f[candidates] = _trace_fillet(o, d[candidates], lo[candidates], hi[candidates], part)
            take(t_f, FILLET)
    return t_best, surface


def part_normals(local: np.ndarray, surface: np.ndarray, part: Part) -> np.ndarray:
    """Outward unit normals in the part frame at hit points."""
    normal = np.zeros_like(local)
    rho = np.hypot(local[:, 0], local[:, 1])
    safe = np.where(rho > 0, rho, 1.0)
    radial = np.stack([local[:, 0] / safe, local[:, 1] / safe, np.zeros(len(rho))], axis=1)
    normal[surface == FACE] = (0.0, 0.0, 1.0)
    normal[surface == SIDE] = radial[surface == SIDE]
    normal[surface == BORE] = -radial[surface == BORE]
    f = surface == FILLET
    if np.any(f):
        q = np.stack([rho[f] - part.flat_radius, local[f, 2] + part.fillet_radius], axis=1)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        normal[f] = radial[f] * q[:, :1] + np.array([0.0, 0.0, 1.0]) * q[:, 1:]
    return normal
