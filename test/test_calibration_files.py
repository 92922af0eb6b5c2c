import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from cyl_locator.calibration import (
    CalibrationError,
    CameraModel,
    StereoRig,
    load_camera_info_pair,
    load_rig,
    load_stereo_yaml,
    save_camera_info_pair,
    save_stereo_yaml,
)
from cyl_locator.paths import config_file


@pytest.fixture(scope="module")
def rig():
    return load_stereo_yaml(config_file("stereo.yaml"))


@pytest.fixture
def rational_rig(rig):
    right = CameraModel(rig.right.K, np.array([0.3, -0.1, 0.0007, -0.0004, 0.02, 0.5, -0.08, 0.03]),
                        rig.right.width, rig.right.height, "rational_polynomial")
    return StereoRig(rig.left, right, rig.R, rig.T)


def assert_same_rig(a: StereoRig, b: StereoRig, atol: float = 0.0) -> None:
    for side in ("left", "right"):
        ca, cb = a.camera(side), b.camera(side)
        assert (ca.width, ca.height, ca.distortion_model) == (cb.width, cb.height, cb.distortion_model)
        np.testing.assert_array_equal(ca.K, cb.K)
        np.testing.assert_array_equal(ca.dist, cb.dist)
    np.testing.assert_allclose(a.R, b.R, rtol=0, atol=atol)
    np.testing.assert_allclose(a.T, b.T, rtol=0, atol=atol)


def test_shipped_rig_is_the_documented_default(rig):
    assert (rig.left.width, rig.left.height) == (1280, 960)
    assert 1600 <= rig.left.K[0, 0] <= 1700
    assert 0.100 <= rig.baseline <= 0.120
    toe_in = np.degrees(np.arccos(rig.R[2, 2]))
    assert 2 < toe_in < 10


@pytest.mark.parametrize("which", ["rig", "rational_rig"])
def test_stereo_yaml_round_trip_is_exact(which, request, tmp_path):
    original = request.getfixturevalue(which)
    save_stereo_yaml(original, tmp_path / "stereo.yaml", meta={"method": "test", "rms_px": 0.12})
    loaded = load_stereo_yaml(tmp_path / "stereo.yaml")
    assert_same_rig(original, loaded)
    assert loaded.meta["method"] == "test" and loaded.meta["rms_px"] == 0.12


@pytest.mark.parametrize("which", ["rig", "rational_rig"])
def test_camera_info_round_trip(which, request, tmp_path):
    original = request.getfixturevalue(which)
    save_camera_info_pair(original, tmp_path / "left.yaml", tmp_path / "right.yaml")
    loaded = load_camera_info_pair(tmp_path / "left.yaml", tmp_path / "right.yaml")
    # K and D are stored as they are; R and T pass through the rectification (float rounding only)
    assert_same_rig(original, loaded, atol=1e-14)
    save_camera_info_pair(loaded, tmp_path / "l2.yaml", tmp_path / "r2.yaml")
    again = load_camera_info_pair(tmp_path / "l2.yaml", tmp_path / "r2.yaml")
    assert_same_rig(loaded, again, atol=1e-14)


def test_camera_info_layout_is_the_ros_calibrators(rig, tmp_path):
    save_camera_info_pair(rig, tmp_path / "left.yaml", tmp_path / "right.yaml", camera_name="narrow_stereo")
    doc = yaml.safe_load((tmp_path / "right.yaml").read_text())
    assert list(doc) == ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
                         "distortion_coefficients", "rectification_matrix", "projection_matrix"]
    assert doc["camera_name"] == "narrow_stereo/right"
    assert doc["projection_matrix"]["rows"] == 3 and doc["projection_matrix"]["cols"] == 4
    P = np.reshape(doc["projection_matrix"]["data"], (3, 4))
    assert P[0, 3] == pytest.approx(-P[0, 0] * rig.baseline, rel=1e-9)  # Tx = -fx' * B


def _calibrator_text(info: dict, name: str) -> str:
    """A file exactly as ROS camera_calibration's lryaml() prints it (its precision and wrapping)."""

    def fmt(values, cols, precision):
        rows = [", ".join(f"{v:.{precision}f}".rstrip("0").rstrip(".") + ("." if float(v).is_integer() else "")
                          for v in values[i : i + cols]) for i in range(0, len(values), cols)]
        return "[" + ",\n        ".join(rows) + "]"

    return "\n".join([
        f"image_width: {info['width']}", f"image_height: {info['height']}", f"camera_name: {name}",
        "camera_matrix:", "  rows: 3", "  cols: 3", "  data: " + fmt(info["k"], 3, 5),
        f"distortion_model: {info['distortion_model']}", "distortion_coefficients:", "  rows: 1",
        f"  cols: {len(info['d'])}", "  data: [" + ", ".join(f"{x:8f}" for x in info["d"]) + "]",
        "rectification_matrix:", "  rows: 3", "  cols: 3", "  data: " + fmt(info["r"], 3, 8),
        "projection_matrix:", "  rows: 3", "  cols: 4", "  data: " + fmt(info["p"], 4, 5), "",
    ])


def test_loads_files_written_by_the_ros_calibrator(rig, tmp_path):
    for side in ("left", "right"):
        (tmp_path / f"{side}.yaml").write_text(_calibrator_text(rig.to_camera_info(side), f"narrow_stereo/{side}"))
    loaded = load_rig(tmp_path / "left.yaml", tmp_path / "right.yaml")
    # the calibrator keeps 5-8 decimals: R to ~1e-8, T to ~1e-8 m
    np.testing.assert_allclose(loaded.R, rig.R, atol=5e-8)
    np.testing.assert_allclose(loaded.T, rig.T, atol=5e-8)
    np.testing.assert_allclose(loaded.left.K, rig.left.K, atol=1e-5)


def test_both_formats_triangulate_the_same_to_a_micrometre(rig, tmp_path):
    save_stereo_yaml(rig, tmp_path / "stereo.yaml")
    save_camera_info_pair(rig, tmp_path / "left.yaml", tmp_path / "right.yaml")
    a = load_rig(tmp_path / "stereo.yaml")
    b = load_rig(tmp_path / "left.yaml", tmp_path / "right.yaml")
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-0.08, 0.15, 500), rng.uniform(-0.1, 0.1, 500), rng.uniform(0.3, 0.45, 500)])
    pl, pr = a.project("left", X), a.project("right", X)
    Xa, Xb = a.triangulate(pl, pr), b.triangulate(pl, pr)
    assert np.abs(Xa - X).max() < 1e-9
    assert np.linalg.norm(Xa - Xb, axis=1).max() < 1e-6


# ---- malformed files: one error type, naming the file and the field --------------------------------

def _stereo_doc(rig: StereoRig) -> dict:
    return {
        "image_width": 1280, "image_height": 960,
        "left": {"camera_matrix": rig.left.K.ravel().tolist(), "distortion_model": "plumb_bob",
                 "distortion_coefficients": rig.left.dist.tolist()},
        "right": {"camera_matrix": rig.right.K.ravel().tolist(), "distortion_model": "plumb_bob",
                  "distortion_coefficients": rig.right.dist.tolist()},
        "R": rig.R.ravel().tolist(), "T": rig.T.tolist(),
    }


def _set(doc: dict, path: str, value) -> None:
    *parents, last = path.split(".")
    for key in parents:
        doc = doc[key]
    if value is KeyError:
        del doc[last]
    else:
        doc[last] = value


def _not_rotation(rig):
    Rm = rig.R.copy()
    Rm[0, 0] *= 1.2
    return Rm.ravel().tolist()


def _swapped_rows(rig):
    return rig.R[[1, 0, 2]].ravel().tolist()


STEREO_CASES = [
    ("missing key", "right.camera_matrix", lambda r: KeyError, "right.camera_matrix", "missing"),
    ("missing R", "R", lambda r: KeyError, "R", "missing"),
    ("wrong matrix size", "left.camera_matrix", lambda r: [1.0] * 8, "left.camera_matrix", "9"),
    ("NaN", "T", lambda r: [float("nan"), 0.0, 0.0], "T", "NaN"),
    ("non-positive focal length", "left.camera_matrix",
     lambda r: [0.0, 0, 640, 0, 1650, 480, 0, 0, 1], "left.camera_matrix", "positive"),
    ("non-rotation R", "R", _not_rotation, "R", "rotation"),
    ("reflection R", "R", _swapped_rows, "R", "rotation"),
    ("zero baseline", "T", lambda r: [0.0, 0.0, 0.0], "T", "baseline"),
    ("bad distortion size", "right.distortion_coefficients", lambda r: [0.1, 0.2], "right.distortion_coefficients",
     "5"),
    ("unknown model", "left.distortion_model", lambda r: "fisheye", "left.distortion_model", "unsupported"),
    ("non-numeric", "T", lambda r: ["a", 0, 0], "T", "not a number"),
    ("bad image size", "image_width", lambda r: -5, "image_width", "positive integer"),
    ("principal point far outside", "left.camera_matrix",
     lambda r: [1650.0, 0, 1.0e9, 0, 1650, 480, 0, 0, 1], "left.camera_matrix", "principal point"),
    ("focal length of no lens", "right.camera_matrix",
     lambda r: [1.0e30, 0, 640, 0, 1.0e30, 480, 0, 0, 1], "right.camera_matrix", "focal lengths"),
    ("distortion of no lens", "left.distortion_coefficients", lambda r: [1.0e6, 0.0, 0.0, 0.0, 0.0],
     "left.distortion_coefficients", "beyond any lens"),
    ("enormous translation", "T", lambda r: [1.0e300, 0.0, 0.0], "T", "not a stereo rig's"),
    ("image of no camera", "image_width", lambda r: 10**9, "image_width/image_height", "not a camera's"),
]


@pytest.mark.parametrize(("label", "path", "value", "field", "words"), STEREO_CASES, ids=[c[0] for c in STEREO_CASES])
def test_malformed_stereo_yaml(rig, tmp_path, label, path, value, field, words):
    doc = _stereo_doc(rig)
    _set(doc, path, value(rig))
    file = tmp_path / "broken_stereo.yaml"
    file.write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError) as err:
        load_stereo_yaml(file)
    message = str(err.value)
    assert str(file) in message and f"'{field}'" in message and words in message, message


def _camera_info_docs(rig: StereoRig, tmp_path: Path) -> tuple[dict, dict]:
    save_camera_info_pair(rig, tmp_path / "l.yaml", tmp_path / "r.yaml")
    return yaml.safe_load((tmp_path / "l.yaml").read_text()), yaml.safe_load((tmp_path / "r.yaml").read_text())


CAMERA_INFO_CASES = [
    ("missing projection", "right", "projection_matrix", KeyError, "projection_matrix", "missing"),
    ("rows x cols mismatch", "left", "camera_matrix.rows", 4, "camera_matrix", "rows x cols"),
    ("short data", "right", "projection_matrix.data", [1.0] * 9, "projection_matrix", "data holds 9"),
    ("wrong matrix shape", "right", "projection_matrix", {"rows": 3, "cols": 3, "data": [1.0] * 9},
     "projection_matrix.data", "expected 12"),
    ("NaN in D", "left", "distortion_coefficients.data", [float("nan")] * 5, "distortion_coefficients.data", "NaN"),
    ("rectification not a rotation", "right", "rectification_matrix.data", [1.0] * 9, "rectification_matrix",
     "rotation"),
    ("zero Tx", "right", "projection_matrix.data", None, "projection_matrix", "baseline"),
    ("image size differs", "right", "image_width", 640, "image_width/image_height", "differs"),
]


@pytest.mark.parametrize(("label", "side", "path", "value", "field", "words"), CAMERA_INFO_CASES,
                         ids=[c[0] for c in CAMERA_INFO_CASES])
def test_malformed_camera_info(rig, tmp_path, label, side, path, value, field, words):
    left, right = _camera_info_docs(rig, tmp_path)
    doc = left if side == "left" else right
    if value is None:  # zero Tx: the right camera's projection equals the left one's
        value = left["projection_matrix"]["data"]
    _set(doc, path, value)
    files = {"left": tmp_path / "bad_left.yaml", "right": tmp_path / "bad_right.yaml"}
    files["left"].write_text(yaml.safe_dump(left))
    files["right"].write_text(yaml.safe_dump(right))
    with pytest.raises(CalibrationError) as err:
        load_camera_info_pair(files["left"], files["right"])
    message = str(err.value)
    assert str(files[side]) in message and f"'{field}" in message and words in message, message


def test_unreadable_and_non_mapping_files(tmp_path):
    with pytest.raises(CalibrationError, match=re.escape(str(tmp_path / "absent.yaml"))):
        load_stereo_yaml(tmp_path / "absent.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(CalibrationError, match="mapping"):
        load_stereo_yaml(tmp_path / "list.yaml")
    (tmp_path / "garbage.yaml").write_text("image_width: [1, 2\n")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        load_stereo_yaml(tmp_path / "garbage.yaml")


def test_image_size_mismatch_names_file_and_field(tmp_path, rig):
    save_stereo_yaml(rig, tmp_path / "stereo.yaml")
    loaded = load_stereo_yaml(tmp_path / "stereo.yaml")
    loaded.check_image_size("left", (960, 1280))
    with pytest.raises(CalibrationError) as err:
        loaded.check_image_size("right", (480, 640, 3), image="right.png")
    message = str(err.value)
    assert str(tmp_path / "stereo.yaml") in message and "right.image_width" in message and "640x480" in message
