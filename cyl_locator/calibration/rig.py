"""Pinhole cameras with lens distortion and the calibrated stereo rig.

Frames: every 3-D quantity is in the *left camera optical frame* (z forward, x right, y down, metres)
unless a name says otherwise. The extrinsics follow OpenCV's stereoCalibrate: a point X_left maps to
the right optical frame as X_right = R @ X_left + T.
"""

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from cyl_locator.calibration import distortion
from cyl_locator.calibration.errors import CalibrationError
from cyl_locator.calibration.laser_planes import LaserPlane

SIDES = ("left", "right")


@dataclass(frozen=True)
class CameraModel:
    """One camera: intrinsic matrix K (pixels, zero skew as OpenCV), distortion and image size (pixels)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    distortion_model: str = "plumb_bob"

    @cached_property
    def _lens(self) -> tuple[np.ndarray, np.ndarray]:
        """(fx, fy, cx, cy) and all eight distortion coefficients, as the lens kernels take them."""
        return (np.array([self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]], float),
                distortion.coefficients(self.dist))

    def normalised(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates (N, 2) of distorted pixel positions (N, 2)."""
        return distortion.normalised(pixels, *self._lens)

    def pixels(self, normalised: np.ndarray) -> np.ndarray:
        """Distorted pixel positions (N, 2) of ideal normalised coordinates (N, 2)."""
        return distortion.pixels(normalised, *self._lens)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) of points (N, 3) given in this camera's optical frame (metres)."""
        X = np.asarray(points, dtype=float).reshape(-1, 3)
        return self.pixels(X[:, :2] / X[:, 2:3])

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing directions (N, 3) in this camera's optical frame for pixel positions (N, 2)."""
        return distortion.rays(pixels, *self._lens)


@dataclass(frozen=True)
class StereoRig:
    """A calibrated stereo pair; ``source`` names the file(s) it came from for error messages.

    ``laser_planes`` are the cross laser's calibrated light planes (left optical frame), when the
    calibration file has them (``cyl-calibrate laser``); empty otherwise.
    """

    left: CameraModel
    right: CameraModel
    R: np.ndarray
    T: np.ndarray
    source: str = "<rig>"
    meta: dict = field(default_factory=dict, compare=False)
    laser_planes: tuple[LaserPlane, ...] = field(default=(), compare=False)

    def camera(self, side: str) -> CameraModel:
        """The left or right camera model."""
        if side not in SIDES:
            raise ValueError(f"side must be 'left' or 'right', not {side!r}")
        return self.left if side == "left" else self.right

    @property
    def baseline(self) -> float:
        """Distance between the camera centres (metres)."""
        return float(np.linalg.norm(self.T))

    def viewing_axis(self) -> np.ndarray:
        """Unit bisector of the two optical axes (left frame): the rig's nominal viewing direction."""
        axis = np.array([0.0, 0.0, 1.0]) + self.R.T @ np.array([0.0, 0.0, 1.0])
        return axis / np.linalg.norm(axis)

    def camera_centre(self, side: str) -> np.ndarray:
        """Optical centre of a camera in the left optical frame (metres); read-only."""
        self.camera(side)
        return self._to_left[1] if side == "right" else self._to_left[0]

    def rotation_to_left(self, side: str) -> np.ndarray:
        """Rotation taking directions from the given camera's frame into the left optical frame; read-only."""
        self.camera(side)
        return self._to_left[3] if side == "right" else self._to_left[2]

    @cached_property
    def _to_left(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The left and right camera centres and rotations into the left frame, computed once."""
        out = (np.zeros(3), -self.R.T @ self.T, np.eye(3), self.R.T)
        for array in out:
            array.flags.writeable = False
        return out

    def to_camera_frame(self, side: str, points_left: np.ndarray) -> np.ndarray:
        """Points (N, 3) from the left optical frame into the given camera's optical frame."""
        X = np.asarray(points_left, dtype=float).reshape(-1, 3)
        return X if side == "left" else X @ self.R.T + self.T

    def project(self, side: str, points_left: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) in the given image of points (N, 3) in the left optical frame."""
        return self.camera(side).project(self.to_camera_frame(side, points_left))

    def rays(self, side: str, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays of pixels as (origin (3,), unit directions (N, 3)), both in the left frame."""
        directions = self.camera(side).rays(pixels) @ self.rotation_to_left(side).T
        return self.camera_centre(side), directions

    def essential_matrix(self) -> np.ndarray:
        """E with x_rightᵀ E x_left = 0 for normalised homogeneous coordinates."""
        t = self.T
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        return tx @ self.R

    def fundamental_matrix(self) -> np.ndarray:
        """F with u_rightᵀ F u_left = 0 for undistorted homogeneous pixel coordinates."""
        F = np.linalg.inv(self.right.K).T @ self.essential_matrix() @ np.linalg.inv(self.left.K)
        return F / np.linalg.norm(F)

    def triangulate(self, pixels_left: np.ndarray, pixels_right: np.ndarray) -> np.ndarray:
        """Midpoint triangulation (N, 3) in the left frame of corresponding distorted pixels."""
        c1, d1 = self.rays("left", pixels_left)
        c2, d2 = self.rays("right", pixels_right)
        w = c1 - c2
        b = np.einsum("ij,ij->i", d1, d2)
        d = d1 @ w
        e = d2 @ w
        denom = 1.0 - b * b
        s1 = (b * e - d) / denom
        s2 = (e - b * d) / denom
        return 0.5 * ((c1 + s1[:, None] * d1) + (c2 + s2[:, None] * d2))

    def rectification(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(R1, R2, P1, P2) of OpenCV's stereoRectify (zero disparity, alpha 0), as ROS stores them."""
        R1, R2, P1, P2, *_ = cv2.stereoRectify(
            self.left.K, self.left.dist, self.right.K, self.right.dist,
            (self.left.width, self.left.height), self.R, self.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0,
        )
        return R1, R2, P1, P2

    def to_camera_info(self, side: str) -> dict:
        """Fields of a sensor_msgs/CameraInfo for one camera: ``CameraInfo(**rig.to_camera_info(side))``.

        The header (stamp, ``*_optical_frame`` id) is the caller's; r and p are the stereo rectification.
        """
        cam = self.camera(side)
        R1, R2, P1, P2 = self.rectification()
        rect, proj = (R1, P1) if side == "left" else (R2, P2)
        return {
            "height": int(cam.height),
            "width": int(cam.width),
            "distortion_model": cam.distortion_model,
            "d": [float(x) for x in cam.dist],
            "k": [float(x) for x in cam.K.ravel()],
            "r": [float(x) for x in rect.ravel()],
            "p": [float(x) for x in proj.ravel()],
        }

    def check_image_size(self, side: str, shape: tuple[int, ...], image: str = "image") -> None:
        """Raise CalibrationError if an image's (rows, cols, ...) shape differs from the calibration."""
        cam = self.camera(side)
        if tuple(shape[:2]) != (cam.height, cam.width):
            raise CalibrationError(
                self.source, f"{side}.image_width/image_height",
                f"calibrated for {cam.width}x{cam.height} but {image} is {shape[1]}x{shape[0]}",
            )
