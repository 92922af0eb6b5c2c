"""Hostile input gets one clear error and the documented exit status: YAML, command-line options, node start-up."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cyl_locator.yaml_io import MAX_BYTES, YamlError, parse_yaml, read_yaml

BIN = Path(sys.executable).parent
BOMB = "".join(f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 9)}]\n" for k in range(8))


@pytest.mark.parametrize(("text", "words"), [
    ("a: " + "[" * 5000 + "]" * 5000, "nested deeper than"),
    ("a: &a [x, x, x, x, x, x, x, x, x]\n" + BOMB, "aliases"),
    ("a: [1, 2\n", "not valid YAML"),
])
def test_hostile_yaml_is_refused_by_name(text, words):
    with pytest.raises(YamlError, match=words):
        parse_yaml(text, "probe.yaml")


def test_a_file_too_large_not_utf8_or_not_regular_is_refused(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("a: [" + "1, " * (MAX_BYTES // 3) + "1]\n")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe garbage")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # reading it would block forever
    for path, words in ((big, "larger than"), (binary, "not UTF-8"), (fifo, "not a regular file")):
        with pytest.raises(YamlError, match=words):
            read_yaml(path)
    good = tmp_path / "good.yaml"
    good.write_text("a: {b: [1.0, 2.0]}\n")
    assert read_yaml(good) == {"a": {"b": [1.0, 2.0]}}


def run(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})


@pytest.mark.parametrize("command", [
    ["cyl-locate", "--bogus"], ["cyl-cloud"], ["cyl-cloud", "cluster", "--cloud", "x.pcd", "--tolerance", "-1"],
    ["cyl-cloud", "cluster", "--cloud", "x.pcd", "--voxel", "nan"], ["cyl-cloud", "register", "--source", "a",
                                                                     "--target", "b", "--iters", "0"],
    ["cyl-calibrate", "stereo"], ["cyl-calibrate", "collect", "--views", "-3"], ["cyl-sim", "--n", "0", "--out", "x"],
    ["cyl-ursim", "--no-such-option"], ["cyl-laser-sim", "--zzz"], ["cyl-demo", "--cycles", "q"],
])
def test_a_usage_error_is_one_json_object_and_exit_2(command):
    result = run(*command)
    assert result.returncode == 2, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["ok"] is False
    assert json.loads(lines[0])["error"].startswith("usage: ") and "Traceback" not in result.stderr


def test_a_hostile_calibration_file_is_one_json_error(tmp_path):
    calib = tmp_path / "stereo.yaml"
    calib.write_text("a: &a [x, x, x, x, x, x, x, x, x]\n" + BOMB)
    result = run("cyl-locate", "--calib", str(calib), "--left", "l.png", "--right", "r.png")
    assert result.returncode == 2 and "aliases" in json.loads(result.stdout)["error"]


@pytest.mark.parametrize(("args", "words"), [
    (["-p", "rate_hz:=100.0"], "rate_hz: Invalid parameter value (100.0)"),
    (["-p", "rate_hz:=10"], "a double needs a decimal point"),
    (["-p", "source:=bogus"], "source must be one of sim, files, opencv"),
    (["--params-file", "/nonexistent/camera_driver.yaml"], "Couldn't parse params file"),
])
def test_a_bad_start_up_parameter_is_one_line_and_exit_2(args, words):
    result = run("camera_driver", "--ros-args", *args, timeout=60.0)
    assert result.returncode == 2
    fatal = [line for line in result.stderr.splitlines() if line.startswith("[FATAL]")]
    assert len(fatal) == 1 and words in fatal[0], result.stderr
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.parametrize("command", [["board", "--out", "/proc/no/such/board.png"],
                                     ["stereo", "--left", "/tmp", "--right", "/tmp", "--out", "/proc/no/such"]])
def test_an_unwritable_calibration_output_is_refused_before_any_work(command):
    result = run("cyl-calibrate", *command)
    assert result.returncode == 2 and "cannot write there" in json.loads(result.stdout)["error"]
