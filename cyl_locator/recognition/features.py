"""2-D branch, tracking: SIFT features of an object in one frame found again in a later frame.

The reference frame's keypoints inside the object's silhouette are matched (Lowe's ratio test) to the new
frame's near it (the silhouette's box grown by the largest expected motion); a RANSAC homography through
the matches maps image points of the object's dominant plane (its end face) from the reference frame into
the new one. Pixels as OpenCV numbers them; 8-bit mono images.
"""

from dataclasses import dataclass

import cv2
import numpy as np

RATIO = 0.75
RANSAC_PX = 2.0
MIN_MATCHES = 12
CONTRAST = 0.01


@dataclass(frozen=True)
class Track:
    """Homography reference -> new frame, and the matches it rests on (inliers of all)."""

    homography: np.ndarray
    inliers: int
    matches: int

    def map(self, points: np.ndarray) -> np.ndarray:
        """Reference-frame pixels (N, 2) in the new frame."""
        return cv2.perspectiveTransform(np.asarray(points, dtype=np.float64).reshape(-1, 1, 2),
                                        self.homography).reshape(-1, 2)


class FeatureTracker:
    """SIFT keypoints of one object, kept from a reference frame and looked for in later frames."""

    def __init__(self, gray: np.ndarray, outline: np.ndarray, search_px: int = 100) -> None:
        self._sift = cv2.SIFT_create(contrastThreshold=CONTRAST)  # textile texture is low-contrast
        mask = np.zeros(gray.shape, np.uint8)
        cv2.drawContours(mask, [np.round(outline).astype(np.int32).reshape(-1, 1, 2)], -1, 255, cv2.FILLED)
        self.keypoints, self.descriptors = self._sift.detectAndCompute(gray, mask)
        # where to look in later frames: the silhouette's box grown by how far the object may have moved
        x, y, w, h = cv2.boundingRect(np.round(outline).astype(np.int32).reshape(-1, 1, 2))
        self._search = np.zeros(gray.shape, np.uint8)
        self._search[max(0, y - search_px): y + h + search_px, max(0, x - search_px): x + w + search_px] = 255
        self._matcher = cv2.BFMatcher(cv2.NORM_L2)

    def track(self, gray: np.ndarray) -> Track | None:
        """Where the object went in ``gray`` (within the search box), or None when too few features match."""
        if self.descriptors is None or len(self.keypoints) < MIN_MATCHES:
            return None
        keypoints, descriptors = self._sift.detectAndCompute(gray, self._search)
        if descriptors is None or len(keypoints) < 2:
            return None
        good = [m for m, n in (p for p in self._matcher.knnMatch(self.descriptors, descriptors, k=2) if len(p) == 2)
                if m.distance < RATIO * n.distance]
        if len(good) < MIN_MATCHES:
            return None
        src = np.float32([self.keypoints[m.queryIdx].pt for m in good])
        dst = np.float32([keypoints[m.trainIdx].pt for m in good])
        homography, inliers = cv2.findHomography(src, dst, cv2.RANSAC, RANSAC_PX)
        if homography is None or int(inliers.sum()) < MIN_MATCHES:
            return None
        return Track(homography, int(inliers.sum()), len(good))
