"""Rigid transforms and Universal Robots pose vectors (metres, radians).

A UR pose vector ``[x, y, z, rx, ry, rz]`` is a translation and a rotation vector (axis * angle), as RTDE
reports ``getActualTCPPose`` and takes in ``moveL``. Transforms are 4x4 homogeneous matrices named
``a_T_b`` (maps coordinates in frame b to frame a). Frames: UR ``base`` (the controller's base frame;
ROS ``base_link`` is it turned by pi about z), ``tool0`` (flange), the TCP, and camera optical frames.
"""

import numpy as np

BASE_LINK_T_BASE = np.diag([-1.0, -1.0, 1.0, 1.0])  # REP 105 base_link vs the UR controller's base


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    r = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        k = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        return np.eye(3) + k  # first order: exact enough below 1e-12 rad
    k = r / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * (kx @ kx)


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (angle in [0, pi]) of a rotation matrix, stable near 0 and pi."""
    m = np.asarray(rotation, dtype=float)
    cos = np.clip((np.trace(m) - 1) / 2, -1.0, 1.0)
    angle = float(np.arccos(cos))
    if angle < 1e-7:
        return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if np.pi - angle < 1e-4:
        # near pi: the axis from the symmetric part, its sign from the antisymmetric part
        b = (m + np.eye(3)) / 2
        axis = np.sqrt(np.clip(np.diag(b), 0.0, None))
        i = int(np.argmax(axis))
        axis = b[i] / axis[i]
        skew = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
        if skew @ axis < 0:
            axis = -axis
        return angle * axis / np.linalg.norm(axis)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) / (2 * np.sin(angle))
    return angle * axis


def transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 transform from a rotation matrix and a translation (m)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def from_pose_vector(pose: np.ndarray) -> np.ndarray:
    """4x4 transform of a UR pose vector [x, y, z, rx, ry, rz]."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (6,) or not np.all(np.isfinite(p)):
        raise ValueError(f"a UR pose vector has 6 finite numbers, got {list(np.ravel(p))}")
    return transform(rotation_matrix(p[3:]), p[:3])


def to_pose_vector(t: np.ndarray) -> np.ndarray:
    """UR pose vector [x, y, z, rx, ry, rz] of a 4x4 transform."""
    return np.concatenate([t[:3, 3], rotation_vector(t[:3, :3])])


def inverse(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    r = t[:3, :3]
    return transform(r.T, -r.T @ t[:3, 3])


def quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = np.zeros(4)
        q[i], q[j], q[k] = 0.25 * s, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q = q if q[3] >= 0 else -q
    return q / np.linalg.norm(q)


def from_quaternion_xyzw(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w) (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (rad) between the orientations of two transforms or rotation matrices."""
    ra, rb = np.asarray(a)[:3, :3], np.asarray(b)[:3, :3]
    return float(np.linalg.norm(rotation_vector(ra.T @ rb)))


def axes_about(normal: np.ndarray) -> np.ndarray:
    """Columns ex, ey, ez: a right-handed frame with ez the unit ``normal`` and any roll about it.

    ex is the x axis (the y axis if the normal is within 26° of x) made normal to ez.
    """
    ez = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    ex = np.array([1.0, 0.0, 0.0]) if abs(ez[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ex = ex - ez * (ex @ ez)
    ex /= np.linalg.norm(ex)
    ey = np.array([ez[1] * ex[2] - ez[2] * ex[1], ez[2] * ex[0] - ez[0] * ex[2], ez[0] * ex[1] - ez[1] * ex[0]])
    return np.stack([ex, ey, ez], axis=1)


def face_transform(position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Frame of a measured end face (the locator's ~/pose convention).

    Origin at the centre, z = outward normal, x = the camera x axis projected onto the face
    (normalised x - n n_x), y = z cross x.
    """
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    x = np.array([1.0, 0.0, 0.0]) - n * n[0]
    x /= np.linalg.norm(x)
    return transform(np.stack([x, np.cross(n, x), n], axis=1), position)
