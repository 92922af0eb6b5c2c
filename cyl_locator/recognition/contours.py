"""2-D branch, image stage: object silhouettes, shape matching (Hu moments) and the end face's ellipse.

Works on the left image with the laser off (8-bit mono; pixels as OpenCV numbers them). Objects are
brighter than the table: a blurred Otsu threshold gives the silhouettes. The end face's outline is the
most complete ellipse among the edge pixels of a silhouette (RANSAC over Canny edges), refined to sub-pixel
edge positions along the ellipse's normals.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from cyl_locator.recognition.image_window import smoothed_window

MIN_AREA_PX = 1500
COVERAGE_BINS = 36
EDGE_BLUR_PX = 1.5
_REFINE_REACH_PX = 4


@dataclass(frozen=True)
class Ellipse:
    """Centre (px), semi-axes a >= b (px), angle of the major axis (rad, image x towards y); its edge points."""

    centre: np.ndarray
    a: float
    b: float
    angle: float
    points: np.ndarray

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Approximate distances (px) of points from the ellipse (algebraic distance scaled to pixels)."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        d = points - self.centre
        x, y = d @ np.array([c, s]), d @ np.array([-s, c])
        rho = np.hypot(x / self.a, y / self.b)
        return (rho - 1.0) * np.sqrt(self.a * self.b)

    def sample(self, n: int = 180) -> tuple[np.ndarray, np.ndarray]:
        """N points on the ellipse and their unit outward normals."""
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        c, s = np.cos(self.angle), np.sin(self.angle)
        rot = np.array([[c, -s], [s, c]])
        pts = np.stack([self.a * np.cos(t), self.b * np.sin(t)], axis=1) @ rot.T + self.centre
        nrm = np.stack([self.b * np.cos(t), self.a * np.sin(t)], axis=1) @ rot.T
        return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def _ellipse_from_cv(box: tuple, points: np.ndarray) -> Ellipse:
    (cx, cy), (w, h), deg = box
    a, b, angle = w / 2, h / 2, np.deg2rad(deg)
    if b > a:
        a, b, angle = b, a, angle + np.pi / 2
    return Ellipse(np.array([cx, cy]), float(a), float(b), float(angle), points)


def silhouettes(gray: np.ndarray, min_area: float = MIN_AREA_PX) -> list[np.ndarray]:
    """Outer contours (N, 2) of the bright objects, largest first."""
    blurred = cv2.GaussianBlur(gray, (7, 7), 2.0)
    _, mask = cv2.threshold(blurred, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    kept = [c.reshape(-1, 2) for c in contours if cv2.contourArea(c) >= min_area]
    return sorted(kept, key=lambda c: -cv2.contourArea(c))


def shape_distance(contour: np.ndarray, template: np.ndarray) -> float:
    """Hu-moment distance of two outlines (OpenCV's I1; 0 = same shape, any scale and rotation)."""
    return float(cv2.matchShapes(contour.reshape(-1, 1, 2).astype(np.int32),
                                 template.reshape(-1, 1, 2).astype(np.int32), cv2.CONTOURS_MATCH_I1, 0.0))


def _normal_gradient(gray: np.ndarray, ellipse: Ellipse, n: int) -> np.ndarray:
    """Signed image derivative along the outward normal at n points of the ellipse (grey levels per px)."""
    pts, nrm = ellipse.sample(n)
    smooth, corner = smoothed_window(gray, pts, EDGE_BLUR_PX, 1.5)
    probe = (np.concatenate([pts + 1.5 * nrm, pts - 1.5 * nrm]) - corner).astype(np.float32)
    values = cv2.remap(smooth, probe[:, 0].reshape(1, -1), probe[:, 1].reshape(1, -1), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE).ravel()
    return (values[:n] - values[n:]) / 3.0


def _end_ellipse(outline: np.ndarray, centre: np.ndarray, along: np.ndarray, length: float, width: float,
                 end: float) -> Ellipse | None:
    """The ellipse closing one end of a cylinder's silhouette.

    Its major axis lies across the body (as long as the body is wide), the minor one along the body, sized
    to the outline points of that end's cap.
    """
    across = np.array([-along[1], along[0]])
    a = width / 2
    rel = outline - centre
    cap = outline[end * (rel @ along) > length / 2 - a]
    if len(cap) < 10:
        return None
    b = np.linspace(0.05 * a, a, 60)[:, None]  # candidate minor semi-axes, each with its centre
    centres = centre + end * (length / 2 - b) * along
    d = cap[None, :, :] - centres[:, None, :]
    cost = np.median(np.abs(np.hypot((d @ across) / a, (d @ along) / b) - 1.0), axis=1)
    k = int(np.argmin(cost))
    return Ellipse(centres[k], float(a), float(b[k, 0]), float(np.arctan2(across[1], across[0])), cap)


def face_ellipse(gray: np.ndarray, contour: np.ndarray) -> Ellipse | None:
    """The end face's outline in a cylinder's silhouette, sub-pixel; None when there is none.

    Both ends of the silhouette are closed by an ellipse as wide as the body. Half of the face's ellipse is
    silhouette, the other half crosses the object where the face meets the side, and there the brightness
    steps the same way all along; the far end's hidden half shows only texture (steps of both signs) and
    smooth shading. The end whose inner half has the larger mean step is the face.
    """
    if len(contour) < 20:
        return None
    (cx, cy), (w, h), deg = cv2.minAreaRect(contour.astype(np.float32))
    angle = np.deg2rad(deg) + (np.pi / 2 if h > w else 0.0)
    along = np.array([np.cos(angle), np.sin(angle)])
    length, width = max(w, h), min(w, h)
    best, best_score = None, -1.0
    for end in (1.0, -1.0):
        ellipse = _end_ellipse(contour.astype(float), np.array([cx, cy]), along, length, width, end)
        if ellipse is None:
            continue
        pts, _ = ellipse.sample(COVERAGE_BINS * 2)
        inner = end * ((pts - ellipse.centre) @ along) < -0.3 * ellipse.b  # the half facing the body
        g = _normal_gradient(gray, ellipse, len(pts))[inner]
        score = abs(float(g.mean())) if len(g) else 0.0  # a coherent step, grey levels per pixel
        if score > best_score:
            best, best_score = ellipse, score
    return refine_ellipse(gray, best) if best is not None else None


def _edges_along(gray: np.ndarray, pts: np.ndarray, nrm: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel positions of the strongest step within ``reach`` px along each normal (parabola peak).

    Returns the edge points and the step size there (grey levels per pixel) for the points where one was found.
    """
    smooth, corner = smoothed_window(gray, pts, 1.0, reach)
    steps = np.arange(-reach, reach + 0.25, 0.5)
    probe = pts[:, None, :] + steps[None, :, None] * nrm[:, None, :] - corner
    values = cv2.remap(smooth, probe[..., 0].astype(np.float32), probe[..., 1].astype(np.float32),
                       cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    grad = np.abs(np.diff(values, axis=1)) / 0.5
    k = np.argmax(grad, axis=1)
    rows = np.flatnonzero((k > 0) & (k < grad.shape[1] - 1))
    g0, g1, g2 = grad[rows, k[rows] - 1], grad[rows, k[rows]], grad[rows, k[rows] + 1]
    curvature = g0 - 2 * g1 + g2
    offset = np.clip(0.5 * (g0 - g2) / np.where(np.abs(curvature) > 1e-9, curvature, -1e-9), -0.5, 0.5)
    s = steps[0] + 0.5 * (k[rows] + 0.5 + offset)  # gradient sample j sits between steps j and j + 1
    return pts[rows] + s[:, None] * nrm[rows], g1


def outline_points(gray: np.ndarray, contour: np.ndarray, spacing: int = 3, reach: float = 5.0) -> np.ndarray:
    """Sub-pixel points (N, 2) of a silhouette's outline: every ``spacing``-th contour pixel moved onto the step."""
    c = contour.astype(float)
    tangent = np.roll(c, -3, axis=0) - np.roll(c, 3, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    edge, strength = _edges_along(gray, c[::spacing], normal[::spacing], reach)
    return edge[strength > 0.5 * np.median(strength)]


def refine_ellipse(gray: np.ndarray, ellipse: Ellipse, n: int = 240) -> Ellipse | None:
    """Sub-pixel edge points along the ellipse's normals and the ellipse through them, or None."""
    pts, nrm = ellipse.sample(n)
    edge, strength = _edges_along(gray, pts, nrm, _REFINE_REACH_PX)
    edge = edge[strength > 0.5 * np.median(strength)]
    if len(edge) < 20:
        return None
    fitted = _ellipse_from_cv(cv2.fitEllipse(edge.astype(np.float32)), edge)
    keep = np.abs(fitted.residuals(edge)) < 1.0
    if keep.sum() < 20:
        return None
    return _ellipse_from_cv(cv2.fitEllipse(edge[keep].astype(np.float32)), edge[keep])
