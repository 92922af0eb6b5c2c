"""Read and write stereo calibrations: the project's ``stereo.yaml`` and ROS camera_info YAML pairs.

``stereo.yaml`` (metres, x_right = R @ x_left + T)::

    image_width: 1280
    image_height: 960
    left:  {camera_matrix: [9 numbers], distortion_model: plumb_bob, distortion_coefficients: [5]}
    right: {camera_matrix: [...], distortion_model: rational_polynomial, distortion_coefficients: [8]}
    R: [9 numbers, row-major]
    T: [3 numbers]
    calibration: {date: ..., method: ..., rms_px: ...}   # optional, kept as metadata
    laser_planes: [{normal: [3], distance: d, residual_m: r, points: k}, {...}]   # optional (cyl-calibrate laser)

A camera_info pair is what ROS ``camera_calibration`` writes for a stereo rig (``left.yaml`` and
``right.yaml``): K, D, the rectification rotations R1/R2 and the rectified projections P1/P2. The
extrinsics are recovered as R = R2ᵀ R1 and T = R2ᵀ t, with t = (Tx / fx', Ty / fy', 0) from P2.
Numbers are written with full double precision, so a write/read round trip is exact.
"""

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cyl_locator.calibration.distortion import DISTORTION_SIZES
from cyl_locator.calibration.errors import CalibrationError
from cyl_locator.calibration.laser_planes import parse_laser_planes
from cyl_locator.calibration.rig import CameraModel, StereoRig
from cyl_locator.yaml_io import YamlError, read_yaml

MIN_BASELINE_M = 1e-4
MAX_BASELINE_M = 10.0
MIN_IMAGE_PX, MAX_IMAGE_PX = 16, 20_000
FOCAL_PER_SIDE = (0.05, 100.0)  # focal length over the image's longer side: a fisheye to a long telephoto
MAX_DISTORTION = 1.0e4  # |coefficient|; rational_polynomial fits of real lenses stay below ~1e3


def _float_text(value: float) -> str:
    """repr() of a float that YAML 1.1 (PyYAML) reads back as the same float."""
    text = repr(float(value))
    if "e" in text and "." not in text:
        text = text.replace("e", ".0e")
    return text


def _flow(values: np.ndarray, per_line: int = 0, indent: int = 8) -> str:
    items = [_float_text(v) for v in np.asarray(values, dtype=float).ravel()]
    if not per_line:
        return "[" + ", ".join(items) + "]"
    rows = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return "[" + (",\n" + " " * indent).join(rows) + "]"


class _Fields:
    """Typed access to one parsed YAML mapping; every failure names the file and the field."""

    def __init__(self, source: str, doc: object, prefix: str = "") -> None:
        if not isinstance(doc, dict):
            raise CalibrationError(source, prefix.rstrip(".") or "<document>", "expected a YAML mapping")
        self.source, self.doc, self.prefix = source, doc, prefix

    def fail(self, key: str, problem: str) -> CalibrationError:
        return CalibrationError(self.source, self.prefix + key, problem)

    def get(self, key: str) -> object:
        if key not in self.doc:
            raise self.fail(key, "missing")
        return self.doc[key]

    def sub(self, key: str) -> "_Fields":
        return _Fields(self.source, self.get(key), f"{self.prefix}{key}.")

    def integer(self, key: str) -> int:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise self.fail(key, f"expected a positive integer, got {value!r}")
        return value

    def text(self, key: str) -> str:
        value = self.get(key)
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {value!r}")
        return value

    def numbers(self, key: str, count: int | tuple[int, ...]) -> np.ndarray:
        value = self.get(key)
        if isinstance(value, dict):  # ROS {rows, cols, data}
            sub = self.sub(key)
            data = np.asarray(self._floats(sub.get("data"), key + ".data"))
            rows, cols = sub.integer("rows"), sub.integer("cols")
            if rows * cols != data.size:
                raise self.fail(key, f"rows x cols = {rows}x{cols} but data holds {data.size} numbers")
            key = key + ".data"
        else:
            data = np.asarray(self._floats(value, key))
        counts = (count,) if isinstance(count, int) else count
        if data.size not in counts:
            wanted = " or ".join(str(c) for c in counts)
            raise self.fail(key, f"expected {wanted} numbers, got {data.size}")
        if not np.all(np.isfinite(data)):
            raise self.fail(key, "contains NaN or infinite values")
        return data

    def _floats(self, value: object, key: str) -> list[float]:
        if not isinstance(value, list | tuple):
            raise self.fail(key, f"expected a list of numbers, got {type(value).__name__}")
        try:
            return [float(v) for v in value]
        except (TypeError, ValueError):
            raise self.fail(key, "contains a value that is not a number") from None


def _read_yaml(path: str | Path) -> tuple[str, object]:
    source = str(path)
    try:
        return source, read_yaml(path)
    except OSError as err:
        raise CalibrationError(source, "<file>", f"cannot read: {err.strerror or err}") from None
    except YamlError as err:
        raise CalibrationError(source, "<file>", str(err).removeprefix(f"{source}: ")) from None


def _camera(f: _Fields, key_k: str, key_model: str, key_d: str, width: int, height: int) -> CameraModel:
    """One camera, checked against physical ranges so that nothing downstream can fail on its numbers."""
    if not (MIN_IMAGE_PX <= width <= MAX_IMAGE_PX and MIN_IMAGE_PX <= height <= MAX_IMAGE_PX):
        raise CalibrationError(f.source, "image_width/image_height", f"{width}x{height} px is not a camera's "
                               f"({MIN_IMAGE_PX} to {MAX_IMAGE_PX} px a side)")
    K = f.numbers(key_k, 9).reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise f.fail(key_k, f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise f.fail(key_k, "not a zero-skew camera matrix [fx 0 cx; 0 fy cy; 0 0 1]")
    side = max(width, height)
    if not all(FOCAL_PER_SIDE[0] * side <= fl <= FOCAL_PER_SIDE[1] * side for fl in (K[0, 0], K[1, 1])):
        raise f.fail(key_k, f"focal lengths fx={K[0, 0]:.6g}, fy={K[1, 1]:.6g} px are outside {FOCAL_PER_SIDE[0]} to "
                     f"{FOCAL_PER_SIDE[1]} x the image side ({side} px)")
    if not (0 <= K[0, 2] <= width and 0 <= K[1, 2] <= height):
        raise f.fail(key_k, f"principal point ({K[0, 2]:.6g}, {K[1, 2]:.6g}) px lies outside the "
                     f"{width}x{height} image")
    model = f.text(key_model)
    if model not in DISTORTION_SIZES:
        raise f.fail(key_model, f"unsupported distortion model {model!r} (plumb_bob or rational_polynomial)")
    dist = f.numbers(key_d, DISTORTION_SIZES[model])
    if np.abs(dist).max() > MAX_DISTORTION:
        raise f.fail(key_d, f"a distortion coefficient of {np.abs(dist).max():.3g} is beyond any lens "
                     f"(limit {MAX_DISTORTION:g})")
    return CameraModel(K=K, dist=dist, width=width, height=height, distortion_model=model)


def _rotation(f: _Fields, key: str) -> np.ndarray:
    Rm = f.numbers(key, 9).reshape(3, 3)
    if np.abs(Rm @ Rm.T - np.eye(3)).max() > 1e-6 or np.linalg.det(Rm) < 0:
        raise f.fail(key, "not a rotation matrix (RᵀR ≠ I or det(R) < 0)")
    return Rm


def _check_baseline(f: _Fields, key: str, T: np.ndarray) -> None:
    if np.linalg.norm(T) < MIN_BASELINE_M:
        raise f.fail(key, f"baseline {np.linalg.norm(T):.3g} m is zero or below {MIN_BASELINE_M} m")
    if np.linalg.norm(T) > MAX_BASELINE_M:
        raise f.fail(key, f"baseline {np.linalg.norm(T):.3g} m is not a stereo rig's (at most {MAX_BASELINE_M} m)")


def load_stereo_yaml(path: str | Path) -> StereoRig:
    """Load the project's ``stereo.yaml``."""
    source, doc = _read_yaml(path)
    f = _Fields(source, doc)
    width, height = f.integer("image_width"), f.integer("image_height")
    cams = []
    for side in ("left", "right"):
        s = f.sub(side)
        cams.append(_camera(s, "camera_matrix", "distortion_model", "distortion_coefficients", width, height))
    Rm = _rotation(f, "R")
    T = f.numbers("T", 3)
    _check_baseline(f, "T", T)
    meta = doc.get("calibration") or {}
    planes = parse_laser_planes(source, doc["laser_planes"]) if doc.get("laser_planes") is not None else ()
    return StereoRig(cams[0], cams[1], Rm, T, source=source, meta=meta if isinstance(meta, dict) else {},
                     laser_planes=planes)


def save_stereo_yaml(rig: StereoRig, path: str | Path, meta: dict | None = None) -> None:
    """Write ``stereo.yaml``; ``meta`` (date, method, residuals...) goes under ``calibration``."""
    info = {"date": datetime.now(UTC).isoformat(timespec="seconds"), **rig.meta, **(meta or {})}
    lines = [
        "# cyl_locator stereo calibration: left/right intrinsics (pixels) and extrinsics",
        "# x_right = R @ x_left + T, metres, camera optical frames (z forward, x right, y down)",
        f"image_width: {rig.left.width}",
        f"image_height: {rig.left.height}",
    ]
    for side in ("left", "right"):
        cam = rig.camera(side)
        lines += [
            f"{side}:",
            f"  camera_matrix: {_flow(cam.K)}",
            f"  distortion_model: {cam.distortion_model}",
            f"  distortion_coefficients: {_flow(cam.dist)}",
        ]
    lines += [f"R: {_flow(rig.R)}", f"T: {_flow(rig.T)}"]
    if rig.laser_planes:
        lines.append("# the cross laser's light planes: normal . X = distance (left optical frame, metres)")
        lines.append("laser_planes:")
        lines += [f"  - {{normal: {_flow(p.normal)}, distance: {_float_text(p.distance)}, residual_m: "
                  f"{_float_text(p.residual_m)}, points: {p.points}}}" for p in rig.laser_planes]
    text = "\n".join(lines) + "\n" + yaml.safe_dump({"calibration": info}, sort_keys=False)
    Path(path).write_text(text, encoding="utf-8")


def _camera_info(f: _Fields) -> tuple[CameraModel, np.ndarray, np.ndarray]:
    width, height = f.integer("image_width"), f.integer("image_height")
    cam = _camera(f, "camera_matrix", "distortion_model", "distortion_coefficients", width, height)
    rect = _rotation(f, "rectification_matrix")
    proj = f.numbers("projection_matrix", 12).reshape(3, 4)
    if proj[0, 0] <= 0 or proj[1, 1] <= 0:
        raise f.fail("projection_matrix", "rectified focal lengths must be positive")
    return cam, rect, proj


def camera_info_document(msg: Any) -> dict:
    """A sensor_msgs/CameraInfo (any object with its fields) as a camera_info YAML document, for checking."""
    def matrix(values: object, rows: int, cols: int) -> dict:
        return {"rows": rows, "cols": cols, "data": [float(v) for v in values]}
    return {"image_width": int(msg.width), "image_height": int(msg.height),
            "distortion_model": msg.distortion_model, "camera_matrix": matrix(msg.k, 3, 3),
            "distortion_coefficients": matrix(msg.d, 1, len(msg.d)), "rectification_matrix": matrix(msg.r, 3, 3),
            "projection_matrix": matrix(msg.p, 3, 4)}


def camera_info_pair_rig(left: dict, right: dict, left_source: str, right_source: str) -> StereoRig:
    """The rig of a camera_info pair as the ROS stereo calibrator writes it (the right P carries -fx·B).

    ``left``/``right`` are camera_info documents (the YAML layout: image_width, camera_matrix {rows, cols,
    data}, ...), from a file or a message; each value is checked as a calibration file's is and a
    failure names ``*_source`` and the field (CalibrationError).
    """
    fl, fr = _Fields(left_source, left), _Fields(right_source, right)
    cam_l, R1, P1 = _camera_info(fl)
    cam_r, R2, P2 = _camera_info(fr)
    if (cam_l.width, cam_l.height) != (cam_r.width, cam_r.height):
        raise fr.fail("image_width/image_height",
                      f"{cam_r.width}x{cam_r.height} differs from the left camera's {cam_l.width}x{cam_l.height}")
    if np.abs(P1[:, :3] - P2[:, :3]).max() > 1e-3 * P1[0, 0]:
        raise fr.fail("projection_matrix", "rectified intrinsics differ from the left camera's: not one stereo pair")

    def offset(P: np.ndarray) -> np.ndarray:
        ty = P[1, 3] / P[1, 1]
        return np.array([P[0, 3] / P[0, 0], ty, 0.0])

    t_rect = offset(P2) - offset(P1)
    _check_baseline(fr, "projection_matrix", t_rect)
    Rm = R2.T @ R1
    T = R2.T @ t_rect
    return StereoRig(cam_l, cam_r, Rm, T, source=f"{left_source} + {right_source}")


class CameraInfoPair:
    """The rig of a stream of camera_info pairs (messages, or objects with CameraInfo's fields).

    :meth:`update` rebuilds it only when the pair differs from the last one; ``error`` says why the last
    pair is unusable (then ``rig`` is None) and ``changes`` counts rigs that replaced a rig.
    """

    def __init__(self, sources: tuple[str, str], what: str) -> None:
        self.sources, self.what = sources, what
        self.rig: StereoRig | None = None
        self.error = ""
        self.changes = 0
        self._key: str | None = None

    def update(self, left: Any, right: Any) -> bool:
        """Take this pair; True when it differed from the last one (``rig`` or ``error`` is new)."""
        docs = [camera_info_document(left), camera_info_document(right)]
        if repr(docs) == self._key:
            return False
        self._key = repr(docs)
        try:
            rig = camera_info_pair_rig(*docs, *self.sources)
        except CalibrationError as err:
            self.rig, self.error = None, f"{self.what} unusable: {err}"
            return True
        self.changes += self.rig is not None
        self.rig, self.error = rig, ""
        return True


def load_camera_info_pair(left: str | Path, right: str | Path) -> StereoRig:
    """Load a ROS camera_info pair written by the stereo calibrator and recover R and T."""
    (source_l, doc_l), (source_r, doc_r) = _read_yaml(left), _read_yaml(right)
    return camera_info_pair_rig(doc_l, doc_r, source_l, source_r)


def save_camera_info_pair(rig: StereoRig, left: str | Path, right: str | Path,
                          camera_name: str = "narrow_stereo") -> None:
    """Write the ROS camera_info pair, laid out as ``camera_calibration`` writes it."""
    for side, path in (("left", left), ("right", right)):
        info = rig.to_camera_info(side)
        lines = [
            f"image_width: {info['width']}",
            f"image_height: {info['height']}",
            f"camera_name: {camera_name}/{side}",
            "camera_matrix:",
            "  rows: 3",
            "  cols: 3",
            f"  data: {_flow(info['k'], 3)}",
            f"distortion_model: {info['distortion_model']}",
            "distortion_coefficients:",
            "  rows: 1",
            f"  cols: {len(info['d'])}",
            f"  data: {_flow(info['d'])}",
            "rectification_matrix:",
            "  rows: 3",
            "  cols: 3",
            f"  data: {_flow(info['r'], 3)}",
            "projection_matrix:",
            "  rows: 3",
            "  cols: 4",
            f"  data: {_flow(info['p'], 4)}",
        ]
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def load_rig(path: str | Path, right: str | Path | None = None) -> StereoRig:
    """Load a rig from ``stereo.yaml`` or, with ``right`` given, from a camera_info pair."""
    return load_stereo_yaml(path) if right is None else load_camera_info_pair(path, right)
