"""Calibration boards in the simulator: a chessboard at a pose, rendered by both cameras of a rig.

The board frame has its origin at the outer corner of the first square, x along the columns, y along the
rows, z into the board (so a board facing the cameras has z pointing away from them). Inner corners are
at (i * square, j * square) for i = 1..cols, j = 1..rows. Squares are box-filtered over each pixel's
footprint, so edges are anti-aliased exactly; the images get lens blur, shot and read noise like the
locator scenes. Coordinates in the left camera optical frame, metres.
"""

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.boards import Chessboard
from cyl_locator.calibration.rig import SIDES
from cyl_locator.robot.poses import rotation_matrix, transform


def _box_filtered_square_wave(u: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Mean of a +-1 square wave of period 2 over [u - width/2, u + width/2] (its integral is a triangle)."""
    def integral(x: np.ndarray) -> np.ndarray:
        return np.abs(np.mod(x, 2.0) - 1.0)  # triangle wave, slope +-1
    w = np.maximum(width, 1e-6)
    return (integral(u - w / 2) - integral(u + w / 2)) / w


def _albedo(board: Chessboard, u: np.ndarray, v: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Reflectance at board coordinates (m): black/white squares inside, white border, grey outside."""
    a, b = u / board.square, v / board.square
    w = footprint / board.square
    checker = _box_filtered_square_wave(a, w) * _box_filtered_square_wave(b, w)  # +1 white, -1 black
    inside = (a >= 0) & (a <= board.cols + 1) & (b >= 0) & (b <= board.rows + 1)
    on_board = (a >= -board.border) & (a <= board.cols + 1 + board.border) & \
        (b >= -board.border) & (b <= board.rows + 1 + board.border)
    value = np.where(inside, 0.5 - 0.42 * checker, 0.92)
    return np.where(on_board, value, 0.25)


def render_board(rig: StereoRig, board: Chessboard, camera_T_board: np.ndarray, rng: np.random.Generator,
                 exposure: float = 0.6, blur_sigma_px: float = 0.6, full_well_e: float = 10000.0,
                 read_noise_e: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """8-bit left and right images of the board at ``camera_T_board`` (left optical frame)."""
    images = []
    n = camera_T_board[:3, 2]
    p0 = camera_T_board[:3, 3]
    for side in SIDES:
        cam = rig.camera(side)
        h, w = cam.height, cam.width
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        origin, dirs = rig.rays(side, np.stack([uu.ravel(), vv.ravel()], axis=1))
        denom = dirs @ n
        t = ((p0 - origin) @ n) / np.where(np.abs(denom) > 1e-9, denom, np.nan)
        hit = origin + t[:, None] * dirs
        local = (hit - p0) @ camera_T_board[:3, :3]
        footprint = t / float(cam.K[0, 0]) / np.maximum(np.abs(denom), 0.2)
        albedo = np.where(np.isfinite(t) & (t > 0), _albedo(board, local[:, 0], local[:, 1], footprint), 0.25)
        shading = 0.8 + 0.2 * np.abs(np.nan_to_num(denom))
        radiance = (albedo * shading).reshape(h, w)
        radiance = cv2.GaussianBlur(radiance, (0, 0), blur_sigma_px) if blur_sigma_px > 0 else radiance
        electrons = 255.0 * exposure * radiance * full_well_e / 255.0
        noisy = electrons + rng.standard_normal(electrons.shape) * np.sqrt(electrons + read_noise_e**2)
        images.append(np.clip(np.rint(noisy * 255.0 / full_well_e), 0, 255).astype(np.uint8))
    return images[0], images[1]


def board_pose(distance: float, tilt_x_deg: float, tilt_y_deg: float, board: Chessboard,
               offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """camera_T_board: the board's centre ``distance`` ahead (plus an offset), tilted about x and y."""
    r = rotation_matrix([np.deg2rad(tilt_x_deg), 0, 0]) @ rotation_matrix([0, np.deg2rad(tilt_y_deg), 0])
    centre_local = np.array([(board.cols + 1) * board.square / 2, (board.rows + 1) * board.square / 2, 0.0])
    centre = np.array([offset[0], offset[1], distance])
    return transform(r, centre - r @ centre_local)
