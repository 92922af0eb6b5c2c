"""handeye.yaml: round trip and every malformed case named."""

import numpy as np
import pytest

from cyl_locator.calibration import CalibrationError
from cyl_locator.calibration.handeye_file import load_handeye, save_handeye, tcp_mismatch
from cyl_locator.robot.poses import from_pose_vector


def test_round_trip_is_exact_and_keeps_metadata(tmp_path):
    t = from_pose_vector([0.03, -0.05, 0.08, 0.1, -0.2, 3.0])
    save_handeye(t, tmp_path / "handeye.yaml", meta={"method": "park", "residuals": {"translation_mm": 0.2}})
    back, meta = load_handeye(tmp_path / "handeye.yaml")
    assert np.allclose(back, t, atol=1e-15)
    assert meta["method"] == "park" and meta["residuals"]["translation_mm"] == 0.2 and "date" in meta


@pytest.mark.parametrize(("body", "field", "words"), [
    ("{}", "tcp_T_camera", "missing"),
    ("tcp_T_camera: {translation: [0, 0], rotation_vector: [0, 0, 0]}", "tcp_T_camera.translation", "3 numbers"),
    ("tcp_T_camera: {translation: [0, 0, 2], rotation_vector: [0, 0, 0]}", "translation", "not a camera on the hand"),
    ("tcp_T_camera: {translation: [0, 0, 0.1]}", "rotation_vector", "missing"),
    ("tcp_T_camera: {translation: [0, 0, 0.1], quaternion_xyzw: [0, 0, 0, 2]}", "quaternion_xyzw", "unit quaternion"),
    ("tcp_T_camera: {translation: [0, 0, 0.1], rotation_vector: [0, 0, 0.5], quaternion_xyzw: [0, 0, 0, 1]}",
     "quaternion_xyzw", "disagrees with rotation_vector"),
    ("tcp_T_camera: {translation: [0, 0, .nan], rotation_vector: [0, 0, 0]}", "translation", "NaN"),
    ("tcp_T_camera: [", "<file>", "not valid YAML"),
])
def test_malformed_files_name_the_field(tmp_path, body, field, words):
    path = tmp_path / "handeye.yaml"
    path.write_text(body)
    with pytest.raises(CalibrationError) as err:
        load_handeye(path)
    assert field in str(err.value) and words in str(err.value)


def test_quaternion_alone_is_enough(tmp_path):
    path = tmp_path / "handeye.yaml"
    path.write_text("tcp_T_camera: {translation: [0, 0, 0.1], quaternion_xyzw: [0, 0, 0.7071067811865476, "
                    "0.7071067811865476]}")
    t, _ = load_handeye(path)
    assert np.allclose(t[:3, :3] @ [1, 0, 0], [0, 1, 0])


def test_the_tcp_calibrated_with_is_kept_and_another_one_refused(tmp_path):
    save_handeye(from_pose_vector([0.03, -0.05, 0.08, 0, 0, 0]), tmp_path / "handeye.yaml", tcp=[0, 0, 0.15, 0, 0, 0])
    _, meta = load_handeye(tmp_path / "handeye.yaml")
    assert meta["tcp"] == [0, 0, 0.15, 0, 0, 0]
    assert tcp_mismatch(meta, [0, 0, 0.15 + 1e-7, 0, 0, 0]) is None  # rounding
    why = tcp_mismatch(meta, [0, 0, 0.2, 0, 0, 0])
    assert "calibrated with the TCP [0.0, 0.0, 0.15, 0.0, 0.0, 0.0] but the tcp parameter is [0.0, 0.0, 0.2" in why
    assert tcp_mismatch({}, [0, 0, 0.2, 0, 0, 0]) is None  # an older file without it: the node warns
    (tmp_path / "bad.yaml").write_text("tcp_T_camera: {translation: [0, 0, 0.1], rotation_vector: [0, 0, 0]}\n"
                                       "calibration: {tcp: [0, 0, 0.1]}\n")
    with pytest.raises(CalibrationError, match=r"calibration\.tcp.*6 numbers"):
        load_handeye(tmp_path / "bad.yaml")
