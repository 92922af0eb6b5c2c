"""Pair sources without ROS: the simulated camera, file replay and OpenCV devices (a real video file)."""

import cv2
import numpy as np
import pytest

from cyl_locator.capture.files import FileReplay, pair_folders
from cyl_locator.capture.opencv_camera import DeviceError, DeviceSettings, OpenCVStereo
from cyl_locator.sim.camera import SimCamera, SimSettings


@pytest.fixture(scope="module")
def small_camera(small_config):
    return SimCamera(small_config, SimSettings(part="cloth_roll"))


def test_sim_capture_matches_its_ground_truth_and_varies_the_noise(small_camera, small_config):
    a = small_camera.capture(laser_on=True)
    b = small_camera.capture(laser_on=True)
    assert a.left.shape == (240, 320) and a.left.dtype == np.uint8
    assert a.truth["part"] == "cloth_roll"
    assert np.allclose(a.truth["centre"], small_config.nominal_pose().centre)
    diff = np.abs(a.left.astype(int) - b.left.astype(int))
    assert 0 < diff.mean() < 5  # fresh sensor noise, same scene


def test_laser_off_removes_the_stripes(small_camera):
    on = small_camera.capture(laser_on=True)
    off = small_camera.capture(laser_on=False)
    assert on.left.max() > off.left.max() + 60
    assert off.truth["laser_on"] is False


def test_changed_settings_move_the_part(small_config):
    camera = SimCamera(small_config, SimSettings(part="bobbin"))
    before = camera.capture(laser_on=False)
    centre = np.array(before.truth["centre"]) + np.array([0.02, 0.0, 0.0])
    camera.configure(SimSettings(part="bobbin", position=tuple(centre)))
    after = camera.capture(laser_on=False)
    assert np.allclose(after.truth["centre"], centre)
    cols = [np.average(np.arange(320), weights=(img < 20).sum(axis=0) + 1e-9) for img in (before.left, after.left)]
    assert cols[1] > cols[0] + 5  # the dark bore moved right in the image


@pytest.mark.parametrize(("settings", "words"), [
    (SimSettings(part="anvil"), "unknown part"),
    (SimSettings(position=(0.0, 0.0, -0.3)), "z > 0"),
    (SimSettings(position=(0.0, 0.0)), r"\[x, y, z\]"),
    (SimSettings(normal=(0.0, 0.0, 0.0)), "non-zero"),
    (SimSettings(exposure=0.0), "exposure"),
])
def test_bad_sim_settings_are_refused_and_change_nothing(small_camera, settings, words):
    before = small_camera.settings
    with pytest.raises(ValueError, match=words):
        small_camera.configure(settings)
    assert small_camera.settings == before


def _write_pairs(root, names):
    for k, name in enumerate(names):
        folder = root / name
        folder.mkdir(parents=True)
        cv2.imwrite(str(folder / "left.png"), np.full((4, 6), k, np.uint8))
        cv2.imwrite(str(folder / "right.png"), np.full((4, 6), 100 + k, np.uint16))


def test_file_replay_in_order_looping_or_once(tmp_path):
    _write_pairs(tmp_path, ["scene_001", "scene_000"])
    (tmp_path / "notes").mkdir()
    once = FileReplay(tmp_path, loop=False)
    got = [once.next_pair() for _ in range(3)]
    assert [g[2] for g in got[:2]] == ["scene_000", "scene_001"] and got[2] is None
    assert got[0][1].dtype == np.uint16 and got[0][1][0, 0] == 101  # scene_000 was written second; unchanged
    loop = FileReplay(tmp_path, loop=True)
    assert [loop.next_pair()[2] for _ in range(3)] == ["scene_000", "scene_001", "scene_000"]


def test_file_replay_of_a_single_pair_folder(tmp_path):
    _write_pairs(tmp_path, ["only"])
    assert pair_folders(tmp_path / "only") == [tmp_path / "only"]


def test_file_replay_errors_name_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        FileReplay(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match=r"no folder with left\.png and right\.png"):
        FileReplay(tmp_path)


def test_missing_device_is_a_clear_error():
    with pytest.raises(DeviceError, match="cannot open video device '/dev/video-missing-77'"):
        OpenCVStereo(DeviceSettings(left="/dev/video-missing-77", right="/dev/video-missing-78"))


def test_side_by_side_device_is_split_in_halves(tmp_path):
    """A side-by-side stereo stream, here from a video file (no camera on these machines)."""
    path = str(tmp_path / "stereo.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 5, (320, 120))
    frame = np.zeros((120, 320, 3), np.uint8)
    frame[:, 160:] = 200
    for _ in range(2):
        writer.write(frame)
    writer.release()
    cams = OpenCVStereo(DeviceSettings(left=path, side_by_side=True))
    left, right = cams.grab()
    assert left.shape == right.shape == (120, 160, 3)
    assert left.mean() < 10 and right.mean() > 190
    cams.grab()
    with pytest.raises(DeviceError, match="delivered no frame"):
        cams.grab()  # the stream ended, as an unplugged camera does
    cams.close()
