"""cyl-locate --bag on rosbag2 recordings written by rosbags (not by this project), MCAP and sqlite3.

The bags (cyl_locator.sim.bag_writer, rosbags' Writer) hold simulator pairs as ``ros2 bag record`` of a
stereo driver would. The reference is cyl-locate --dir on the same PNGs.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cyl_locator.sim.bag_writer import write_bag

BIN = Path(sys.executable).parent
STAMP0 = 1_750_000_000_000_000_000  # ns: write_bag's first stamp, then 100 ms apart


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


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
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
    bag = write_bag(tmp_path / "bag", folder, "mcap", fmt)
    code, replies = run("--bag", str(bag), "--left-topic", "/stereo/left/image_raw/compressed", "--right-topic",
                        "/stereo/right/image_raw/compressed")
    assert code == 0 and len(replies) == 3, replies
    for got, want in zip(replies, reference, strict=True):
        assert np.abs(np.array(got["position"]) - want["position"]).max() < tolerance, (got, want)


def test_a_recorded_camera_info_of_another_size_fails_that_pair_only(tmp_path, scenes):
    folder, _ = scenes
    bag = write_bag(tmp_path / "bag", folder, "mcap", info_scale={1: 0.5})
    code, replies = run("--bag", str(bag))
    assert code == 1 and [r["ok"] for r in replies] == [True, False, True], replies
    assert "calibrated for 640x480 but the left image is 1280x960" in replies[1]["error"]


def test_bags_that_cannot_be_replayed_are_one_json_error(tmp_path, scenes):
    folder, _ = scenes
    bag = write_bag(tmp_path / "bag", folder)
    code, replies = run("--bag", str(bag), "--left-topic", "/cam/left/image_raw")
    assert code == 2 and "no topic /cam/left/image_raw (recorded: /stereo/left/camera_info" in replies[0]["error"]
    code, replies = run("--bag", str(tmp_path / "missing"))
    assert code == 2 and "no such bag" in replies[0]["error"]
    (tmp_path / "not_a_bag").mkdir()
    code, replies = run("--bag", str(tmp_path / "not_a_bag"))
    assert code == 2 and "not a readable rosbag2 bag" in replies[0]["error"]


@pytest.mark.parametrize("restamp", [False, True])
def test_replay_through_the_camera_driver_gives_the_same_poses_and_loses_no_pair(tmp_path, scenes, restamp):
    from ros_processes import Client, spawn, stop  # noqa: PLC0415 (ROS only for this test)
    from std_msgs.msg import String  # noqa: PLC0415

    folder, reference = scenes
    bag = write_bag(tmp_path / "bag", folder)  # 3 pairs recorded at 10 Hz
    ns = f"/replay{int(restamp)}"
    calib = f"calibration_file:={folder / 'stereo.yaml'}"
    locator = spawn("locator", ns, calib, "mode:=continuous", "max_frame_age_s:=0.0",  # recorded stamps are old
                    log=tmp_path / "locator.log")
    client = Client("replay_client")
    driver = None
    try:
        results = client.subscribe(String, f"{ns}/locator/result")
        client.spin_until(lambda: client.node.count_publishers(f"{ns}/locator/result"), 30.0, "the locator")
        started = time.time_ns()
        # a tenth of the recorded rate: a pair a second, slower than the locator on a busy machine, which would
        # set a pair aside for a newer one (freshest first); this is about the replay losing none
        driver = spawn("camera_driver", ns, "source:=bag", f"bag_path:={bag}", calib, f"bag_restamp:={restamp}",
                       "bag_rate:=0.1", log=tmp_path / "driver.log")
        client.spin_until(lambda: len(results) >= 3, 60.0, "a result for each recorded pair")
        replies = [json.loads(m.data) for m in results]
        assert len(replies) == 3 and all(r["ok"] for r in replies), replies  # none lost, none twice
        stamps = [r["stamp"]["sec"] * 10**9 + r["stamp"]["nanosec"] for r in replies]
        if restamp:
            assert all(s > started for s in stamps) and stamps == sorted(stamps)
        else:
            assert stamps == [STAMP0 + k * 100_000_000 for k in range(3)]
        for got, want in zip(replies, reference, strict=True):
            assert np.abs(np.array(got["position"]) - want["position"]).max() < 1e-9, (got, want)
        assert "played every pair" in (tmp_path / "driver.log").read_text()
    finally:
        client.close()
        stop(locator)
        if driver is not None:
            stop(driver)
