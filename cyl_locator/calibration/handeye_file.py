"""The hand-eye calibration file ``handeye.yaml``: the camera optical frame in the TCP frame (eye-in-hand).

::

    tcp_T_camera:
      translation: [x, y, z]                 # metres, camera origin in the TCP frame
      rotation_vector: [rx, ry, rz]          # radians (axis * angle), as UR pose vectors
      quaternion_xyzw: [x, y, z, w]          # the same rotation; both are checked to agree
    calibration: {method: ..., date: ..., residuals: {...}}   # optional, kept as metadata

``tcp_T_camera`` maps camera-frame coordinates to TCP coordinates. Written by ``cyl-calibrate handeye``,
read by the grasp node.
"""

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import yaml

from cyl_locator.calibration.files import _Fields, _flow, _read_yaml
from cyl_locator.robot.poses import (
    angle_between,
    from_quaternion_xyzw,
    quaternion_xyzw,
    rotation_matrix,
    rotation_vector,
    transform,
)

AGREEMENT_RAD = 1e-6  # rotation_vector and quaternion_xyzw may differ by rounding only


def load_handeye(path: str | Path) -> tuple[np.ndarray, dict]:
    """(tcp_T_camera 4x4, metadata) from ``handeye.yaml``; a CalibrationError names the bad field."""
    source, doc = _read_yaml(path)
    f = _Fields(source, doc)
    h = f.sub("tcp_T_camera")
    translation = h.numbers("translation", 3)
    if np.linalg.norm(translation) > 1.0:
        raise h.fail("translation", f"{np.linalg.norm(translation):.3f} m from the TCP: not a camera on the hand")
    rotations = []
    if "rotation_vector" in h.doc:
        rotations.append(rotation_matrix(h.numbers("rotation_vector", 3)))
    if "quaternion_xyzw" in h.doc:
        q = h.numbers("quaternion_xyzw", 4)
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise h.fail("quaternion_xyzw", f"not a unit quaternion (norm {np.linalg.norm(q):.6f})")
        rotations.append(from_quaternion_xyzw(q))
    if not rotations:
        raise h.fail("rotation_vector", "missing (give rotation_vector or quaternion_xyzw)")
    if len(rotations) == 2 and angle_between(rotations[0], rotations[1]) > AGREEMENT_RAD:
        raise h.fail("quaternion_xyzw", f"disagrees with rotation_vector by "
                     f"{np.degrees(angle_between(rotations[0], rotations[1])):.4f}°")
    meta = doc.get("calibration", {}) if isinstance(doc.get("calibration", {}), dict) else {}
    return transform(rotations[0], translation), meta


def save_handeye(tcp_T_camera: np.ndarray, path: str | Path, meta: dict | None = None) -> None:
    """Write ``handeye.yaml`` (full precision; both rotation forms; metadata with the date)."""
    meta = {"date": datetime.now(UTC).isoformat(timespec="seconds"), **(meta or {})}
    r = tcp_T_camera[:3, :3]
    text = (
        "# camera optical frame in the TCP frame (eye-in-hand), metres / radians\n"
        "tcp_T_camera:\n"
        f"  translation: {_flow(tcp_T_camera[:3, 3])}\n"
        f"  rotation_vector: {_flow(rotation_vector(r))}\n"
        f"  quaternion_xyzw: {_flow(quaternion_xyzw(r))}\n"
        + yaml.safe_dump({"calibration": meta}, sort_keys=False, default_flow_style=False)
    )
    Path(path).write_text(text, encoding="utf-8")

