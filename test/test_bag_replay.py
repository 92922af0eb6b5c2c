"""cyl-locate --bag on rosbag2 recordings written by rosbags (not by this project), MCAP and sqlite3.

The bags hold simulator pairs as ``ros2 bag record`` of a stereo driver would: Image (or CompressedImage)
and CameraInfo per camera under /stereo, one stamp per capture. The reference is cyl-locate --dir on the
same PNGs.
"""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cyl_locator.calibration import load_rig

BIN = Path(sys.executable).parent
TYPES = get_typestore(Stores.ROS2_JAZZY)
T = TYPES.types
STAMP0 = 1_750_000_000_000_000_000  # ns


def run(*args: str) -> tuple[int, list[dict]]:
    done = subprocess.run([str(BIN / "cyl-locate"), *args], capture_output=True, text=True, timeout=300)
    assert "Traceback" not in done.stderr, done.stderr
    return done.returncode, [json.loads(line) for line in done.stdout.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    subprocess.run([str(BIN / "cyl-sim"), "--out", str(out), "--n", "3", "--seed", "11"], check=True,
                   capture_output=True, timeout=300)
    code, replies = run("--calib", str(out / "stereo.yaml"), "--dir", str(out))
    assert code == 0 and len(replies) == 3, replies
    return out, replies


def header(stamp: int) -> object:
    time = T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    return T["std_msgs/msg/Header"](stamp=time, frame_id="left_camera_optical_frame")


def image_msg(pixels: np.ndarray, stamp: int, fmt: str | None) -> tuple[str, object]:
    if fmt is None:
        return "sensor_msgs/msg/Image", T["sensor_msgs/msg/Image"](
            header=header(stamp), height=pixels.shape[0], width=pixels.shape[1], encoding="mono8", is_bigendian=0,
            step=pixels.shape[1], data=np.ascontiguousarray(pixels).ravel())
    data = cv2.imencode(f".{fmt}", pixels, [cv2.IMWRITE_JPEG_QUALITY, 95] if fmt == "jpeg" else [])[1].ravel()
    return "sensor_msgs/msg/CompressedImage", T["sensor_msgs/msg/CompressedImage"](
        header=header(stamp), format=f"mono8; {fmt} compressed ", data=data)


def info_msg(info: dict, stamp: int) -> object:
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(stamp), height=info["height"], width=info["width"], distortion_model=info["distortion_model"],
        d=np.array(info["d"]), k=np.array(info["k"]), r=np.array(info["r"]), p=np.array(info["p"]), binning_x=0,
        binning_y=0, roi=roi)


def write_bag(path: Path, scenes: Path, storage: StoragePlugin, fmt: str | None = None,
              info_sizes: dict[int, float] | None = None) -> Path:
    """The scenes as a recording at 10 Hz; right before left in the file for every other pair."""
    rig = load_rig(scenes / "stereo.yaml")
    folders = sorted(p for p in scenes.iterdir() if (p / "left.png").is_file())
    suffix = "" if fmt is None else "/compressed"
    with Writer(path, version=9, storage_plugin=storage) as writer:
        conns = {}
        for side in ("left", "right"):
            kind = "sensor_msgs/msg/Image" if fmt is None else "sensor_msgs/msg/CompressedImage"
            conns[side] = writer.add_connection(f"/stereo/{side}/image_raw{suffix}", kind, typestore=TYPES)
            conns[f"{side}_info"] = writer.add_connection(f"/stereo/{side}/camera_info", "sensor_msgs/msg/CameraInfo",
                                                          typestore=TYPES)
        for k, folder in enumerate(folders):
            stamp = STAMP0 + k * 100_000_000
            scale = (info_sizes or {}).get(k, 1.0)
            for side in (("left", "right") if k % 2 == 0 else ("right", "left")):
                info = rig.to_camera_info(side)
                if scale != 1.0:  # the calibration of a camera at another resolution
                    info["width"], info["height"] = int(info["width"] * scale), int(info["height"] * scale)
                    info["k"] = [v * scale if i in (0, 2, 4, 5) else v for i, v in enumerate(info["k"])]
                    info["p"] = [v * scale if i in (0, 2, 3, 5, 6, 7) else v for i, v in enumerate(info["p"])]
                writer.write(conns[f"{side}_info"], stamp, TYPES.serialize_cdr(info_msg(info, stamp),
                                                                              "sensor_msgs/msg/CameraInfo"))
                kind, msg = image_msg(cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED), stamp, fmt)
                writer.write(conns[side], stamp + 1000, TYPES.serialize_cdr(msg, kind))
    return path


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_bag_gives_the_poses_of_the_pngs_in_stamp_order(tmp_path, scenes, storage):
    folder, reference = scenes
    bag = write_bag(tmp_path / "bag", folder, storage)
    code, replies = run("--bag", str(bag))  # the calibration from the recorded camera_info
    assert code == 0 and len(replies) == 3, replies
    stamps = [r["stamp"]["sec"] * 10**9 + r["stamp"]["nanosec"] for r in replies]
    assert stamps == [STAMP0 + k * 100_000_000 for k in range(3)]
    for got, want in zip(replies, reference, strict=True):
        assert got["ok"] and np.abs(np.array(got["position"]) - want["position"]).max() < 1e-9, (got, want)
    code, with_calib = run("--bag", str(bag), "--calib", str(folder / "stereo.yaml"))
    assert code == 0 and np.abs(np.array([r["position"] for r in with_calib]) -
                                [r["position"] for r in replies]).max() < 1e-9  # camera_info vs stereo.yaml: rounding


@pytest.mark.parametrize(("fmt", "tolerance"), [("png", 1e-9), ("jpeg", 1e-3)])
def test_compressed_topics(tmp_path, scenes, fmt, tolerance):
    folder, reference = scenes
    bag = write_bag(tmp_path / "bag", folder, StoragePlugin.MCAP, fmt)
    code, replies = run("--bag", str(bag), "--left-topic", "/stereo/left/image_raw/compressed", "--right-topic",
                        "/stereo/right/image_raw/compressed")
    assert code == 0 and len(replies) == 3, replies
    for got, want in zip(replies, reference, strict=True):
        assert np.abs(np.array(got["position"]) - want["position"]).max() < tolerance, (got, want)


def test_a_recorded_camera_info_of_another_size_fails_that_pair_only(tmp_path, scenes):
    folder, _ = scenes
    bag = write_bag(tmp_path / "bag", folder, StoragePlugin.MCAP, info_sizes={1: 0.5})
    code, replies = run("--bag", str(bag))
    assert code == 1 and [r["ok"] for r in replies] == [True, False, True], replies
    assert "calibrated for 640x480 but the left image is 1280x960" in replies[1]["error"]


def test_bags_that_cannot_be_replayed_are_one_json_error(tmp_path, scenes):
    folder, _ = scenes
    bag = write_bag(tmp_path / "bag", folder, StoragePlugin.MCAP)
    code, replies = run("--bag", str(bag), "--left-topic", "/cam/left/image_raw")
    assert code == 2 and "no topic /cam/left/image_raw (recorded: /stereo/left/camera_info" in replies[0]["error"]
    code, replies = run("--bag", str(tmp_path / "missing"))
    assert code == 2 and "no such bag" in replies[0]["error"]
    (tmp_path / "not_a_bag").mkdir()
    code, replies = run("--bag", str(tmp_path / "not_a_bag"))
    assert code == 2 and "not a readable rosbag2 bag" in replies[0]["error"]
