"""The two peers the locator is benchmarked against (benchmark code, not part of the product).

(a) point-wise stereo: stripe centres matched along epipolar lines and triangulated one by one, then a
    plane fit and the same kind of circle stage as the published method (laser edge points only);
(b) dense stereo: OpenCV StereoSGBM on the rectified pair, a RANSAC plane fit of the face and a circle
    fit to the boundary of the plane's inliers.
Both return (position, normal) in the left optical frame, or None, plus their own timing.
"""

import time

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.locate.circle import geometric_fit, hyper_fit, plane_basis
from cyl_locator.locate.pipeline import LocateResult, bit_depth, gray8


def _plane_svd(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2] if vt[2] @ centre < 0 else -vt[2]
    return centre, normal


def _ransac_plane(points: np.ndarray, threshold: float, iterations: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    best = np.zeros(len(points), bool)
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        inl = np.abs((points - a) @ n) < threshold
        if inl.sum() > best.sum():
            best = inl
    return best


def pointwise(rig: StereoRig, ours: LocateResult, radius: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Peer (a) on the stripe samples our extractor found (so only the stereo step differs)."""
    stripes = ours.debug.get("stripes")
    if not stripes or len(stripes["left"]) < 2 or len(stripes["right"]) < 2:
        return None
    E = rig.essential_matrix()
    points, ends = [], []
    for left in stripes["left"]:
        xl = rig.left.normalised(left.pixels)
        # the same laser line in the right image: the stripe with the most similar image direction
        right = max(stripes["right"], key=lambda r: abs(r.line.direction @ left.line.direction))
        xr = rig.right.normalised(right.pixels)
        xr = xr[np.argsort(xr @ right.line.direction)]
        lines = np.concatenate([xl, np.ones((len(xl), 1))], axis=1) @ E.T  # epipolar lines l' = E x
        side = np.concatenate([xr, np.ones((len(xr), 1))], axis=1) @ lines.T  # (Nr, Nl)
        change = np.sign(side[:-1]) != np.sign(side[1:])  # the epipolar line passes between samples k, k+1
        cols = np.flatnonzero(change.any(axis=0))
        k = np.argmax(change, axis=0)[cols]
        t = side[k, cols] / (side[k, cols] - side[k + 1, cols])
        if len(cols) < 20:
            continue
        pl = left.pixels[cols]
        pr = rig.right.pixels(xr[k] + t[:, None] * (xr[k + 1] - xr[k]))
        X = rig.triangulate(pl, pr)
        points.append(X)
        d = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)[2][0]
        s = (X - X.mean(axis=0)) @ d
        ends += [X[np.argmin(s)], X[np.argmax(s)]]
    if len(points) < 2:
        return None
    cloud = np.concatenate(points)
    centre, normal = _plane_svd(cloud)
    basis = plane_basis(normal)
    e2 = (np.array(ends) - centre) @ basis.T
    c0, _ = hyper_fit(e2)
    fit = geometric_fit(e2, c0, radius, fit_radius=False)
    return centre + fit.centre @ basis, normal


def sgbm(rig: StereoRig, left: np.ndarray, right: np.ndarray, depth_range: tuple[float, float], radius: float,
         ) -> tuple[tuple[np.ndarray, np.ndarray] | None, float]:
    """Peer (b): returns the pose (or None) and the rectification + disparity time (ms)."""
    size = (rig.left.width, rig.left.height)
    depth = bit_depth(left, right)
    left, right = gray8(left, "left", depth), gray8(right, "right", depth)  # SGBM takes 8-bit images
    start = time.perf_counter()
    # rectification that may shift the principal points (flags=0): the toed-in rig keeps small disparities
    R1, R2, P1, P2, *_ = cv2.stereoRectify(rig.left.K, rig.left.dist, rig.right.K, rig.right.dist, size, rig.R,
                                           rig.T.reshape(3, 1), flags=0, alpha=0.0)
    maps = [cv2.initUndistortRectifyMap(c.K, c.dist, Rr, P, size, cv2.CV_16SC2)
            for c, Rr, P in ((rig.left, R1, P1), (rig.right, R2, P2))]
    rl = cv2.remap(left, *maps[0], cv2.INTER_LINEAR)
    rr = cv2.remap(right, *maps[1], cv2.INTER_LINEAR)
    f, baseline, shift = P1[0, 0], -P2[0, 3] / P2[0, 0], P1[0, 2] - P2[0, 2]
    d_min = int(np.floor((f * baseline / depth_range[1] + shift) / 16) * 16)
    d_num = int(np.ceil((f * baseline / depth_range[0] + shift - d_min) / 16) * 16)
    matcher = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=d_num, blockSize=5, P1=8 * 25, P2=32 * 25,
                                    uniquenessRatio=5, speckleWindowSize=100, speckleRange=2,
                                    mode=cv2.STEREO_SGBM_MODE_SGBM)
    disparity = matcher.compute(rl, rr).astype(np.float32) / 16.0
    elapsed = 1000 * (time.perf_counter() - start)
    valid = disparity > d_min
    v, u = np.nonzero(valid)
    if len(u) < 1000:
        return None, elapsed
    z = f * baseline / (disparity[v, u] - shift)
    rect = np.stack([(u - P1[0, 2]) * z / f, (v - P1[1, 2]) * z / P1[1, 1], z], axis=1)
    cloud = rect @ R1  # rectified-left frame to the left optical frame
    near = (cloud[:, 2] > depth_range[0]) & (cloud[:, 2] < depth_range[1])
    if near.sum() < 1000:
        return None, elapsed
    pts = cloud[near]
    sample = pts[np.random.default_rng(0).choice(len(pts), min(len(pts), 20000), replace=False)]
    inl = _ransac_plane(sample, 0.0015)
    centre, normal = _plane_svd(sample[inl])
    # the face: the largest connected region of pixels on that plane; its outline gives the circle
    on_plane = np.zeros(disparity.shape, np.uint8)
    on_plane[v, u] = np.abs((cloud - centre) @ normal) < 0.0015
    count, labels, region_stats, _ = cv2.connectedComponentsWithStats(on_plane, connectivity=8)
    if count < 2:
        return None, elapsed
    face = (labels == 1 + int(np.argmax(region_stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    contours, _ = cv2.findContours(face, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=len).reshape(-1, 2)
    no_data = cv2.dilate((~valid).astype(np.uint8), np.ones((7, 7), np.uint8))
    outline = outline[no_data[outline[:, 1], outline[:, 0]] == 0].astype(float)  # face/background borders only
    if len(outline) < 20:
        return None, elapsed
    rays = np.stack([(outline[:, 0] - P1[0, 2]) / f, (outline[:, 1] - P1[1, 2]) / P1[1, 1],
                     np.ones(len(outline))], axis=1) @ R1
    rim = rays * ((centre @ normal) / (rays @ normal))[:, None]
    basis = plane_basis(normal)
    uv = (rim - centre) @ basis.T
    start, _ = hyper_fit(uv)
    fit = geometric_fit(uv, start, radius, fit_radius=False, reject=3.0)
    return (centre + fit.centre @ basis, normal), elapsed
