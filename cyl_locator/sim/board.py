"""Calibration boards in the simulator: a chessboard or ChArUco board at a pose, seen by both cameras of a rig.

The board frame is the one of ``calibration.boards`` (origin at the outer corner of the top-left square,
z into the board, so a board facing the cameras has z pointing away from them). Squares are box-filtered
over each pixel's footprint, so their edges are anti-aliased exactly; ChArUco markers are sampled from
the printable board image, pre-blurred to the pixel footprint. The images get lens blur, shot and read
noise like the locator scenes. Coordinates in the left camera optical frame, metres.
"""

from functools import cache

import cv2
import numpy as np

from cyl_locator.calibration import StereoRig
from cyl_locator.calibration.boards import Board, Charuco, board_image
from cyl_locator.calibration.rig import SIDES
from cyl_locator.robot.poses import rotation_matrix, transform
from cyl_locator.sim.sensor import expose_radiance


def _box_filtered_square_wave(u: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Mean of a +-1 square wave of period 2 over [u - width/2, u + width/2] (its integral is a triangle)."""
    def integral(x: np.ndarray) -> np.ndarray:
        return np.abs(np.mod(x, 2.0) - 1.0)  # triangle wave, slope +-1
    w = np.maximum(width, 1e-6)
    return (integral(u - w / 2) - integral(u + w / 2)) / w


BLACK, WHITE, OUTSIDE = 0.08, 0.92, 0.25  # reflectances
MARKER_TEXELS_PER_SQUARE = 160


def _albedo(board: Board, u: np.ndarray, v: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Reflectance of the squares at board coordinates (m): checker inside, white border, grey outside."""
    a, b = u / board.square, v / board.square
    w = footprint / board.square
    checker = _box_filtered_square_wave(a, w) * _box_filtered_square_wave(b, w)  # +1 black, -1 white
    nx, ny = board.squares
    inside = (a >= 0) & (a <= nx) & (b >= 0) & (b <= ny)
    on_board = (a >= -board.border) & (a <= nx + board.border) & (b >= -board.border) & (b <= ny + board.border)
    value = np.where(inside, (BLACK + WHITE) / 2 - (WHITE - BLACK) / 2 * checker, WHITE)
    return np.where(on_board, value, OUTSIDE)


@cache
def _texture(board: Charuco) -> np.ndarray:
    return board_image(board, MARKER_TEXELS_PER_SQUARE / board.square).astype(np.float32) / 255.0


def _with_markers(board: Charuco, albedo: np.ndarray, u: np.ndarray, v: np.ndarray,
                  footprint: np.ndarray) -> np.ndarray:
    """The ChArUco markers painted into the white squares of ``albedo`` (the squares stay analytic)."""
    px_per_m = MARKER_TEXELS_PER_SQUARE / board.square
    texture = _texture(board)
    sigma = 0.5 * float(np.nanmedian(footprint)) * px_per_m
    if sigma > 0.5:
        texture = cv2.GaussianBlur(texture, (0, 0), sigma)
    border = round(board.border * MARKER_TEXELS_PER_SQUARE)
    map_x = (u * px_per_m + border - 0.5).astype(np.float32)
    map_y = (v * px_per_m + border - 0.5).astype(np.float32)
    marks = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR, borderValue=1.0)
    a, b = u / board.square, v / board.square
    i, j = np.floor(a), np.floor(b)
    reach = board.marker / board.square / 2 + (1 - board.marker / board.square) / 4  # half-way into the margin
    in_marker = ((i + j) % 2 == 1) & (np.abs(a - i - 0.5) < reach) & (np.abs(b - j - 0.5) < reach) & \
        (i >= 0) & (i < board.cols) & (j >= 0) & (j < board.rows)
    return np.where(in_marker, BLACK + (WHITE - BLACK) * marks, albedo)


def render_board(rig: StereoRig, board: Board, camera_T_board: np.ndarray, rng: np.random.Generator,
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
        valid = np.isfinite(t) & (t > 0)
        u = np.where(valid, local[:, 0], -1.0).reshape(h, w)
        v = np.where(valid, local[:, 1], -1.0).reshape(h, w)
        footprint = np.where(valid, footprint, 0.0).reshape(h, w)
        albedo = np.where(valid.reshape(h, w), _albedo(board, u, v, footprint), OUTSIDE)
        if isinstance(board, Charuco):
            albedo = _with_markers(board, albedo, u, v, footprint)
        shading = 0.8 + 0.2 * np.abs(np.nan_to_num(denom)).reshape(h, w)
        images.append(expose_radiance(albedo * shading, rng, exposure, blur_sigma_px, full_well_e, read_noise_e))
    return images[0], images[1]


def board_pose(distance: float, tilt_x_deg: float, tilt_y_deg: float, board: Board,
               offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """camera_T_board: the board's centre ``distance`` ahead (plus an offset), tilted about x and y."""
    r = rotation_matrix([np.deg2rad(tilt_x_deg), 0, 0]) @ rotation_matrix([0, np.deg2rad(tilt_y_deg), 0])
    centre_local = np.array([board.squares[0] * board.square / 2, board.squares[1] * board.square / 2, 0.0])
    centre = np.array([offset[0], offset[1], distance])
    return transform(r, centre - r @ centre_local)
