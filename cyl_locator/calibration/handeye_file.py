"""The hand-eye calibration file ``handeye.yaml``: the camera optical frame in the TCP frame (eye-in-hand).

::

    tcp_T_camera:
      translation: [x, y, z]                 # metres, camera origin in the TCP frame
      rotation_vector: [rx, ry, rz]          # radians (axis * angle), as UR pose vectors
      quaternion_xyzw: [x, y, z, w]          # the same rotation; both are checked to agree
    calibration: {method: ..., date: ..., residuals: {...},   # optional, kept as metadata
                  tcp: [x, y, z, rx, ry, rz]}   # the TCP (tool0_T_tcp, UR pose vector) the robot poses had

``tcp_T_camera`` maps camera-frame coordinates to TCP coordinates, so it holds only with the TCP it was
calibrated with. Written by ``cyl-calibrate handeye``, read by the grasp node, which refuses a file whose
``calibration.tcp`` differs from its own ``tcp`` parameter.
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
TCP_AGREEMENT = 1e-6  # m and rad: a hand-eye file's TCP and the grasp node's differ by rounding only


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
    if "tcp" in meta:
        meta = {**meta, "tcp": _Fields(source, meta, "calibration.").numbers("tcp", 6).tolist()}
    return transform(rotations[0], translation), meta


def tcp_mismatch(meta: dict, tcp: list[float]) -> str | None:
    """Why a hand-eye file (its ``meta``) does not hold with the TCP ``tcp`` (pose vector, m/rad); None if it does."""
    recorded = meta.get("tcp")
    if recorded is None:
        return None
    if np.max(np.abs(np.subtract(recorded, tcp))) <= TCP_AGREEMENT:
        return None
    return (f"it was calibrated with the TCP {_flow(recorded)} but the tcp parameter is {_flow(tcp)}: the camera "
            "would be placed wrong by the difference; set tcp to the calibrated TCP or calibrate again")


def save_handeye(tcp_T_camera: np.ndarray, path: str | Path, meta: dict | None = None,
                 tcp: list[float] | None = None) -> None:
    """Write ``handeye.yaml`` (full precision; both rotation forms; metadata with the date and ``tcp``)."""
    meta = {"date": datetime.now(UTC).isoformat(timespec="seconds"), **(meta or {})}
    if tcp is not None:
        meta["tcp"] = [float(v) for v in tcp]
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

