"""Dense stereo point cloud: rectification and OpenCV's semi-global block matching (SGBM), optionally scaled.

The rig is toed in, so the rectification keeps each camera's principal point (no zero-disparity constraint)
and the disparity search covers exactly the depth range. Working at ``scale`` < 1 (area-averaged images)
trades detail for time; SGBM runs in its three-direction mode (a quarter faster than the full eight-path
mode, and on the simulated tabletop no less accurate). Points come back in the left optical frame (metres).
"""

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig


def _scaled(k: np.ndarray, scale: float) -> np.ndarray:
    """A camera matrix for the image resized by ``scale`` (pixel centres stay pixel centres)."""
    s = k.copy()
    s[0, 0] *= scale
    s[1, 1] *= scale
    s[0, 2] = (k[0, 2] + 0.5) * scale - 0.5
    s[1, 2] = (k[1, 2] + 0.5) * scale - 0.5
    return s


class DenseStereo:
    """SGBM on the rectified pair; maps are built once per rig, depth range (m) and scale."""

    def __init__(self, rig: StereoRig, depth_range: tuple[float, float] = (0.4, 1.2), scale: float = 0.5,
                 block: int = 5, uniqueness: int = 5) -> None:
        self.rig, self.depth_range, self.scale = rig, depth_range, scale
        self.size = (round(rig.left.width * scale), round(rig.left.height * scale))
        kl, kr = _scaled(rig.left.K, scale), _scaled(rig.right.K, scale)
        R1, R2, P1, P2, *_ = cv2.stereoRectify(kl, rig.left.dist, kr, rig.right.dist, self.size, rig.R,
                                               rig.T.reshape(3, 1), flags=0, alpha=0.0)
        self.maps = [cv2.initUndistortRectifyMap(k, c.dist, r, p, self.size, cv2.CV_16SC2)
                     for k, c, r, p in ((kl, rig.left, R1, P1), (kr, rig.right, R2, P2))]
        self.R1, self.P1 = R1, P1
        self.f, self.baseline, self.shift = P1[0, 0], -P2[0, 3] / P2[0, 0], P1[0, 2] - P2[0, 2]
        d_min = int(np.floor((self.f * self.baseline / depth_range[1] + self.shift) / 16) * 16)
        d_num = int(np.ceil((self.f * self.baseline / depth_range[0] + self.shift - d_min) / 16) * 16)
        self.d_min = d_min
        self.matcher = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=d_num, blockSize=block,
                                             P1=8 * block * block, P2=32 * block * block,
                                             uniquenessRatio=uniqueness, speckleWindowSize=100, speckleRange=2,
                                             mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both images resized by ``scale`` and rectified."""
        out = []
        for image, maps in zip((left, right), self.maps, strict=True):
            small = image if self.scale == 1.0 else cv2.resize(image, self.size, interpolation=cv2.INTER_AREA)
            out.append(cv2.remap(small, *maps, cv2.INTER_LINEAR))
        return out[0], out[1]

    def disparity(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Disparity (px at ``scale``) of the rectified left image; values <= d_min are invalid.

        SGBM leaves the first d_min + numDisparities columns empty; padding both images on the left by
        that much lets those columns match wherever their true disparity keeps them inside the right image.
        """
        rl, rr = self.rectify(left, right)
        pad = max(0, self.d_min + self.matcher.getNumDisparities())
        rl, rr = (cv2.copyMakeBorder(i, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0) for i in (rl, rr))
        return self.matcher.compute(rl, rr)[:, pad:].astype(np.float32) / 16.0

    def cloud(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The points (N, 3) matched in the depth range, left optical frame.

        One point per 2 x 2 block of the disparity image: the mean of the block's points in the depth range
        (depth along the rectified optical axis; a block holds about a millimetre at the working distance,
        finer than the recogniser's voxel grid, and a quarter of the points makes the 3-D stage a third faster).
        """
        disparity = self.disparity(left, right)
        h, w = (s - s % 2 for s in disparity.shape)
        disparity = disparity[:h, :w]
        z = np.float32(self.f * self.baseline) / np.maximum(disparity - np.float32(self.shift), np.float32(1e-3))
        valid = (disparity > self.d_min) & (z > self.depth_range[0]) & (z < self.depth_range[1])
        z *= valid
        v, u = np.ogrid[:h, :w]
        x = ((u - self.P1[0, 2]) / self.f).astype(np.float32) * z
        y = ((v - self.P1[1, 2]) / self.P1[1, 1]).astype(np.float32) * z

        def block_sum(image: np.ndarray) -> np.ndarray:
            mean = cv2.resize(image.astype(np.float32), (w // 2, h // 2), interpolation=cv2.INTER_AREA)
            return 4.0 * mean.astype(np.float64).ravel()

        counts = np.rint(block_sum(valid))
        seen = counts > 0
        rect = np.stack([block_sum(c)[seen] for c in (x, y, z)], axis=1) / counts[seen, None]
        return rect @ self.R1  # rectified-left frame to the left optical frame
