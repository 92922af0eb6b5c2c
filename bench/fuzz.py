"""Hostile input against the command-line tools and the running parts: every case must end cleanly.

Generates bad inputs of many classes (hostile YAML, impossible calibrations, broken part tables, bad
images, bad point clouds, bad pose files, options out of range, unwritable outputs) and runs the CLI on
each under a time cap, recording its peak memory. A case passes when it ends by itself with exit 0, 1
or 2, prints exactly one JSON object per result line on stdout, shows no Python traceback and stays
under the memory cap. The running parts (cyl-ursim's sockets, the laser's serial line, the nodes'
start-up and run-time parameters and services) are attacked through bench/fuzz_targets.py, whose
verdict (the target survived, refused with a reason, in bounded time, without a traceback) counts too.
``python bench/fuzz.py`` writes bench/results/fuzz.md and fuzz.json (the cases under ``"cases"``);
``--sample N`` runs every N-th case of each class only (what ``make test`` runs); exit 1 if any case fails.
"""

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import provenance

MEASURES = ("bench/fuzz.py", "bench/fuzz_targets.py", "cyl_locator/", "cyl_locator_interfaces/", "config/",
            "setup.py", "setup.cfg")
BIN = Path(sys.executable).parent
RESULTS = Path(__file__).parent / "results"
TARGETS = Path(__file__).parent / "fuzz_targets.py"
NODES = ("camera_driver", "locator", "recognizer", "grasp")
TIME_CAP_S = 60.0
MEMORY_CAP_MB = 1024.0
SIMPLE_BOMB = "".join(f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 9)}]\n" for k in range(8))


@dataclass
class Case:
    """One hostile input: which class it belongs to, the command, and what it is."""

    kind: str
    name: str
    command: list[str]
    tool: str = ""  # what is attacked, when it is not command[0]


def _stereo_yaml(**changes: object) -> str:
    """A plausible 1280x960 rig with some fields replaced (values as YAML text)."""
    fields = {"image_width": "1280", "image_height": "960",
              "left": "{camera_matrix: [1400.0, 0.0, 639.5, 0.0, 1400.0, 479.5, 0.0, 0.0, 1.0], "
                      "distortion_model: plumb_bob, distortion_coefficients: [0.0, 0.0, 0.0, 0.0, 0.0]}",
              "right": "{camera_matrix: [1400.0, 0.0, 639.5, 0.0, 1400.0, 479.5, 0.0, 0.0, 1.0], "
                       "distortion_model: plumb_bob, distortion_coefficients: [0.0, 0.0, 0.0, 0.0, 0.0]}",
              "R": "[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]", "T": "[-0.1, 0.0, 0.0]"}
    fields.update({k: str(v) for k, v in changes.items()})
    return "".join(f"{k}: {v}\n" for k, v in fields.items() if v != "DROP")


def _camera(k: str = "[1400.0, 0.0, 639.5, 0.0, 1400.0, 479.5, 0.0, 0.0, 1.0]",
            d: str = "[0.0, 0.0, 0.0, 0.0, 0.0]", model: str = "plumb_bob") -> str:
    return f"{{camera_matrix: {k}, distortion_model: {model}, distortion_coefficients: {d}}}"


def hostile_yaml() -> list[tuple[str, str]]:
    """(name, text) of YAML documents no loader should choke on."""
    return [("deep_lists", "a: " + "[" * 3000 + "]" * 3000), ("deep_maps", "a: " + "{b: " * 2000 + "1" + "}" * 2000),
            ("alias_bomb", "a: &a [x, x, x, x, x, x, x, x, x]\n" + SIMPLE_BOMB),
            ("merge_alias", "a: &a {x: 1}\nb: {<<: *a}"),
            ("syntax", "a: [1, 2\n"), ("tabs", "a:\n\t- 1\n"), ("empty", ""), ("null", "~\n"), ("list", "- 1\n- 2\n"),
            ("scalar", "42\n"), ("huge", "a: [" + "1.0, " * 1_100_000 + "1.0]\n"), ("binary", "\udcff\udcfe"),
            ("python_tag", "a: !!python/object/apply:os.system ['true']\n"), ("long_key", "k" * 100_000 + ": 1\n"),
            ("nan_everywhere", "image_width: .nan\nimage_height: .inf\n"), ("dup_keys", "a: 1\na: 2\n")]


def calibrations() -> list[tuple[str, str]]:
    """(name, stereo.yaml text) of calibrations that are physically impossible or malformed."""
    out = [(name, text) for name, text in hostile_yaml()]
    bad_k = {"zero_focal": "[0.0, 0.0, 639.5, 0.0, 0.0, 479.5, 0.0, 0.0, 1.0]",
             "negative_focal": "[-1400.0, 0.0, 639.5, 0.0, -1400.0, 479.5, 0.0, 0.0, 1.0]",
             "huge_focal": "[1.0e30, 0.0, 639.5, 0.0, 1.0e30, 479.5, 0.0, 0.0, 1.0]",
             "tiny_focal": "[1.0e-30, 0.0, 639.5, 0.0, 1.0e-30, 479.5, 0.0, 0.0, 1.0]",
             "pp_far_outside": "[1400.0, 0.0, 1.0e9, 0.0, 1400.0, -1.0e9, 0.0, 0.0, 1.0]",
             "nan_k": "[.nan, 0.0, 639.5, 0.0, 1400.0, 479.5, 0.0, 0.0, 1.0]",
             "skew": "[1400.0, 5.0, 639.5, 0.0, 1400.0, 479.5, 0.0, 0.0, 1.0]", "short_k": "[1400.0, 0.0]",
             "strings_k": "[a, b, c, d, e, f, g, h, i]"}
    out += [(name, _stereo_yaml(left=_camera(k=k))) for name, k in bad_k.items()]
    bad_d = {"huge_distortion": "[1.0e6, -1.0e6, 1.0e3, 1.0e3, 1.0e9]", "nan_distortion": "[.nan, 0, 0, 0, 0]",
             "wrong_count": "[0.0, 0.0]", "many": "[" + ", ".join(["0.0"] * 100) + "]"}
    out += [(name, _stereo_yaml(right=_camera(d=d))) for name, d in bad_d.items()]
    out += [("unknown_model", _stereo_yaml(left=_camera(model="fisheye9"))),
            ("rotation_not_orthonormal", _stereo_yaml(R="[2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0]")),
            ("rotation_reflection", _stereo_yaml(R="[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]")),
            ("rotation_nan", _stereo_yaml(R="[.nan, 0, 0, 0, 1, 0, 0, 0, 1]")),
            ("zero_baseline", _stereo_yaml(T="[0.0, 0.0, 0.0]")),
            ("enormous_translation", _stereo_yaml(T="[1.0e300, 0.0, 0.0]")),
            ("inf_translation", _stereo_yaml(T="[.inf, 0.0, 0.0]")),
            ("zero_size", _stereo_yaml(image_width=0, image_height=0)),
            ("negative_size", _stereo_yaml(image_width=-1280)),
            ("huge_size", _stereo_yaml(image_width=10**9, image_height=10**9)),
            ("float_size", _stereo_yaml(image_width=1280.5)), ("missing_R", _stereo_yaml(R="DROP")),
            ("missing_left", _stereo_yaml(left="DROP")), ("left_is_list", _stereo_yaml(left="[1, 2, 3]"))]
    return out


def part_tables() -> list[tuple[str, str]]:
    """(name, parts.yaml text) of broken part tables."""
    good = "{radius: 0.05, length: 0.1, fillet_radius: 0.005, bore_radius: 0.01}"
    out = [(f"yaml_{name}", text) for name, text in hostile_yaml()]
    out += [("parts_list", "parts: [1, 2]\n"), ("parts_empty", "parts: {}\n"), ("no_parts", "other: 1\n"),
            ("negative_radius", "parts: {a: {radius: -0.05, length: 0.1}}\n"),
            ("nan_radius", "parts: {a: {radius: .nan, length: 0.1}}\n"),
            ("string_radius", "parts: {a: {radius: big, length: 0.1}}\n"),
            ("fillet_too_big", "parts: {a: {radius: 0.05, length: 0.1, fillet_radius: 0.2}}\n"),
            ("huge", "parts: {a: {radius: 1.0e300, length: 1.0e300}}\n"),
            ("unknown_field", f"parts: {{a: {good[:-1]}, colour: red}}}}\n"), ("entry_is_list", "parts: {a: [1]}\n"),
            ("numeric_name", f"parts: {{1: {good}}}\n")]
    return out


def _png_bomb(side: int, colour: bool, full: bool) -> bytes:
    """A valid PNG of side x side black pixels (a few MB that decode to up to 1 GB), or only its header."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    row = b"\x00" * (side * (3 if colour else 1) + 1)  # filter byte + pixels
    if full:
        packer = zlib.compressobj(1)
        idat = b"".join(packer.compress(row * 64) for _ in range(side // 64)) + packer.compress(row * (side % 64))
        idat += packer.flush()
    else:
        idat = zlib.compress(row)
    header = struct.pack(">IIBBBBB", side, side, 8, 2 if colour else 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def images(folder: Path) -> list[tuple[str, Path]]:
    """(name, path) of image files that are not usable stereo images."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []

    def save(name: str, image: np.ndarray, ext: str = ".png") -> None:
        path = folder / f"{name}{ext}"
        cv2.imwrite(str(path), image)
        out.append((name, path))

    save("tiny", np.zeros((1, 1), np.uint8))
    save("wrong_size", np.zeros((480, 640), np.uint8))
    save("black", np.zeros((960, 1280), np.uint8))
    save("white", np.full((960, 1280), 255, np.uint8))
    save("noise", np.random.default_rng(1).integers(0, 256, (960, 1280), dtype=np.uint8))
    save("sixteen_bit_max", np.full((960, 1280), 65535, np.uint16))
    save("sixteen_bit_noise", np.random.default_rng(2).integers(0, 65536, (960, 1280), dtype=np.uint16))
    save("colour_noise", np.random.default_rng(3).integers(0, 256, (960, 1280, 3), dtype=np.uint8))
    save("alpha", np.zeros((960, 1280, 4), np.uint8))
    save("float_tiff", np.random.default_rng(4).random((960, 1280)).astype(np.float32), ".tiff")
    save("stripes_only", np.tile((np.arange(1280) % 64 < 4).astype(np.uint8) * 255, (960, 1)))
    good = folder / "noise.png"
    data = good.read_bytes()
    for name, content in (("truncated", data[: len(data) // 2]), ("header_only", data[:33]), ("empty", b""),
                          ("garbage", os.urandom(5000)), ("text", b"not an image\n" * 100)):
        path = folder / f"{name}.png"
        path.write_bytes(content)
        out.append((name, path))
    for name, side, colour, full in (("bomb_colour_18000px", 18000, True, True),
                                     ("bomb_declared_30000px", 30000, False, False)):
        path = folder / f"{name}.png"
        path.write_bytes(_png_bomb(side, colour, full))
        out.append((name, path))
    fifo = folder / "fifo.png"
    os.mkfifo(fifo)
    out += [("fifo", fifo), ("device", Path("/dev/zero")), ("folder", folder), ("missing", folder / "nope.png")]
    return out


def clouds(folder: Path) -> list[tuple[str, Path]]:
    """(name, path) of point clouds that are degenerate, huge or lie in their headers."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(5)

    def pcd(name: str, points: np.ndarray, header_points: int | None = None) -> tuple[str, Path]:
        n = len(points) if header_points is None else header_points
        body = "".join(f"{x} {y} {z}\n" for x, y, z in points)
        path = folder / f"{name}.pcd"
        path.write_text(f"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
                        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n{body}")
        return name, path

    blob = rng.normal(size=(2000, 3)) * 0.01 + [0.0, 0.0, 0.6]
    out = [pcd("empty", np.zeros((0, 3))), pcd("one_point", np.zeros((1, 3))),
           pcd("zeros_20000", np.zeros((20000, 3))), pcd("zeros_and_blob", np.vstack([np.zeros((20000, 3)), blob])),
           pcd("nan", np.full((100, 3), np.nan)), pcd("inf", np.full((100, 3), np.inf)),
           pcd("huge_coordinates", rng.normal(size=(1000, 3)) * 1e30),
           pcd("header_says_more", blob, header_points=10**9), pcd("header_says_fewer", blob, header_points=10),
           pcd("collinear", np.stack([np.linspace(0, 1, 3000)] * 3, axis=1)),
           pcd("dense_cube", rng.random((60000, 3)) * 0.05)]
    lying_pcd = (b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000000\nHEIGHT 1\n"
                 b"POINTS 1000000\nDATA binary\n" + b"\0" * 100)
    lying_ply = (b"ply\nformat binary_little_endian 1.0\nelement vertex 999999999\nproperty float x\n"
                 b"property float y\nproperty float z\nend_header\n" + b"\0" * 24)
    for name, text in (("garbage", os.urandom(3000)), ("lying_binary", lying_pcd), ("ply_lying", lying_ply)):
        path = folder / f"{name}.{'ply' if name.startswith('ply') else 'pcd'}"
        path.write_bytes(text)
        out.append((name, path))
    return out


def bags(folder: Path, pair: tuple[Path, Path]) -> list[tuple[str, Path]]:
    """(name, path) of rosbag2 recordings that cannot be replayed, or hold images that cannot be measured."""
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415 (only this class of cases needs it)
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    left = cv2.imread(str(pair[0]), cv2.IMREAD_UNCHANGED)

    def image(stamp: int, height: int, width: int, step: int, data: np.ndarray, encoding: str = "mono8") -> bytes:
        header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=stamp),
                                              frame_id="f")
        return store.serialize_cdr(types["sensor_msgs/msg/Image"](header=header, height=height, width=width,
                                                                  encoding=encoding, is_bigendian=0, step=step,
                                                                  data=data), "sensor_msgs/msg/Image")

    def bag(name: str, messages: list[tuple[str, str, bytes]], storage: StoragePlugin = StoragePlugin.MCAP) -> Path:
        path = folder / name
        with Writer(path, version=9, storage_plugin=storage) as writer:
            conns = {}
            for topic, kind, raw in messages:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, kind, typestore=store)
                writer.write(conns[topic], 1_000_000_000, raw)
        return path

    img = "sensor_msgs/msg/Image"
    good = image(0, *left.shape, left.shape[1], left.ravel())
    out = [("empty_folder", folder / "empty"), ("no_messages", bag("no_messages", [])),
           ("wrong_types", bag("wrong_types", [("/stereo/left/image_raw", "std_msgs/msg/String",
                                               store.serialize_cdr(types["std_msgs/msg/String"](data="x"),
                                                                   "std_msgs/msg/String"))])),
           ("one_side_only", bag("one_side_only", [("/stereo/left/image_raw", img, good)])),
           ("lying_sizes", bag("lying_sizes", [(f"/stereo/{s}/image_raw", img, image(0, 100000, 100000, 100000,
                                                                                    left.ravel()[:1000]))
                                              for s in ("left", "right")])),
           ("unknown_encoding", bag("unknown_encoding", [(f"/stereo/{s}/image_raw", img, image(
               0, *left.shape, left.shape[1], left.ravel(), "yuv422")) for s in ("left", "right")])),
           ("sqlite_good_pair", bag("sqlite_good_pair", [(f"/stereo/{s}/image_raw", img, good)
                                                         for s in ("left", "right")], StoragePlugin.SQLITE3))]
    (folder / "empty").mkdir()
    truncated = bag("truncated", [(f"/stereo/{s}/image_raw", img, good) for s in ("left", "right")])
    mcap = next(truncated.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    out.append(("truncated_mcap", truncated))
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + SIMPLE_BOMB  # 9^9 references to 'x' once expanded
    for name, text in [("metadata_garbage", "\x00\x01 not yaml: [\n"), ("metadata_alias_bomb", bomb),
                       ("metadata_wrong_shape", "rosbag2_bagfile_information: 3\n"),
                       ("metadata_bomb_as_topics", bomb + "rosbag2_bagfile_information: {version: 9, "
                        "storage_identifier: mcap, relative_file_paths: *i, topics_with_message_count: *i, files: *i, "
                        "message_count: 1, duration: {nanoseconds: 0}, starting_time: {nanoseconds_since_epoch: 0}, "
                        "compression_format: '', compression_mode: ''}\n")]:
        path = folder / name
        path.mkdir()
        (path / "metadata.yaml").write_text(text)
        out.append((name, path))
    return out


def cases(work: Path, pair: tuple[Path, Path], calib: Path) -> list[Case]:
    """Every case, grouped by the class of input."""
    out = []
    for name, text in calibrations():
        path = work / "calib" / f"{name}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, errors="surrogateescape")
        out.append(Case("calibration", name, ["cyl-locate", "--calib", str(path), "--left", str(pair[0]),
                                              "--right", str(pair[1])]))
        out.append(Case("camera_info pair", name, ["cyl-locate", "--camera-info", str(path), str(calib.parent /
                                                   "right.yaml"), "--left", str(pair[0]), "--right", str(pair[1])]))
    for name, text in part_tables():
        path = work / "parts" / f"{name}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, errors="surrogateescape")
        out.append(Case("part table", name, ["cyl-locate", "--calib", str(calib), "--parts", str(path),
                                             "--left", str(pair[0]), "--right", str(pair[1])]))
        out.append(Case("part table", f"templates_{name}", ["cyl-cloud", "templates", "--parts", str(path),
                                                            "--out", str(work / "t.npz")]))
    for name, path in images(work / "images"):
        out.append(Case("image", f"left_{name}", ["cyl-locate", "--calib", str(calib), "--left", str(path),
                                                  "--right", str(pair[1])]))
        out.append(Case("image", f"both_{name}", ["cyl-locate", "--calib", str(calib), "--left", str(path),
                                                  "--right", str(path)]))
        out.append(Case("image", f"right_{name}", ["cyl-locate", "--calib", str(calib), "--left", str(pair[0]),
                                                   "--right", str(path)]))
    for name, path in clouds(work / "clouds"):
        out.append(Case("point cloud", f"cluster_{name}", ["cyl-cloud", "cluster", "--cloud", str(path)]))
        out.append(Case("point cloud", f"register_{name}", ["cyl-cloud", "register", "--source", str(path),
                                                            "--target", str(path)]))
        out.append(Case("point cloud", f"recognize_{name}", ["cyl-cloud", "recognize", "--scene", str(path)]))
    for name, path in bags(work / "bags", pair):
        out.append(Case("rosbag2", name, ["cyl-locate", "--bag", str(path), "--calib", str(calib)]))
        out.append(Case("rosbag2", f"{name}_recorded_camera_info", ["cyl-locate", "--bag", str(path)]))
    pair_files = [("pairs_not_list", "pairs: 3\n"), ("pair_bad", "pairs: [{base_T_tcp: 1}]\n"),
                  ("pair_nan", "pairs: [{base_T_tcp: [.nan, 0, 0, 0, 0, 0], cam_T_target: [0, 0, 0.5, 0, 0, 0]}]\n")]
    for name, text in [*hostile_yaml(), *pair_files]:
        path = work / "pairs" / f"{name}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, errors="surrogateescape")
        out.append(Case("hand-eye pairs", name, ["cyl-calibrate", "handeye", "--pairs", str(path),
                                                 "--out", str(work / "he_out")]))
    options = {
        "cyl-locate": [["--calib", str(calib)], ["--dir", "/nonexistent"], ["--left", "a"], ["--part", "x", "--calib",
                       str(calib), "--left", str(pair[0]), "--right", str(pair[1])], ["--calib", str(calib), "--dir",
                       str(work)], ["--debug-image", "/proc/x.png", "--calib", str(calib), "--left", str(pair[0]),
                       "--right", str(pair[1])], ["--debug-image", str(work / "o.xyz"), "--calib", str(calib),
                       "--left", str(pair[0]), "--right", str(pair[1])], ["--camera-info", "a"]],
        "cyl-cloud": [["cluster", "--cloud", "x", "--tolerance", v] for v in ("-1", "0", "nan", "inf", "1e400", "abc")]
        + [["cluster", "--cloud", "x", "--voxel", v] for v in ("-0.1", "nan")]
        + [["cluster", "--cloud", "x", "--min-size", v] for v in ("0", "-5", "1.5")]
        + [["register", "--source", "a", "--target", "b", "--iters", v] for v in ("0", "-1", "99999999", "nan")]
        + [["register", "--source", "a", "--target", "b", "--max-corr", v] for v in ("0", "-1", "nan")]
        + [["recognize", "--scene", "a", "--min-fitness", v] for v in ("2", "-1", "nan")] + [["bogus"], []],
        "cyl-calibrate": [["stereo"], ["handeye"], ["board", "--out", "/proc/nope/b.png"],
                          ["board", "--out", str(work / "b.png"), "--dpi", "0"],
                          ["board", "--out", str(work / "b.png"), "--square-size", "-1"],
                          ["board", "--out", str(work / "b.png"), "--pattern", "0x0"],
                          ["board", "--out", str(work / "b.png"), "--pattern", "100000x100000"],
                          ["collect", "--views", "0", "--out", str(work)], ["stereo", "--left", "/tmp", "--right",
                                                                            "/tmp", "--out", "/proc/no/such"]],
        "cyl-sim": [["--n", "0", "--out", str(work)], ["--n", "-1", "--out", str(work)],
                    ["--supersample", "100", "--out", str(work)], ["--out", "/proc/no/such"]],
    }
    for tool, variants in options.items():
        for k, variant in enumerate(variants):
            out.append(Case("options", f"{tool} #{k} {' '.join(variant)[:60]}", [tool, *variant]))
    return out + target_cases()


TARGET_KINDS = {"ursim": ("socket garbage", "cyl-ursim"), "laser_sim": ("socket garbage", "cyl-laser-sim"),
                "laser": ("serial line", "laser switch"),
                "startup": ("start-up parameters", None), "params": ("run-time parameters", None),
                "service": ("service without sources", None)}


def target_cases() -> list[Case]:
    """The running parts (simulator sockets, the laser's serial line, the nodes) through bench/fuzz_targets.py."""
    listing = subprocess.run([sys.executable, str(TARGETS), "--list"], capture_output=True, text=True, check=True,
                             timeout=60).stdout.splitlines()
    out = []
    for line in listing:
        words = line.split()
        kind, tool = TARGET_KINDS[words[0]]
        tool = tool or (words[1] if words[0] != "service" else words[1].split("_")[0])
        name = " ".join(words[2:] if words[0] in ("startup", "params") else words[1:])
        out.append(Case(kind, name, ["python", str(TARGETS), *words], tool=f"{tool} node" if tool in NODES else tool))
    return out


def run_case(case: Case, cwd: Path) -> dict:
    """Run one case; its outcome and the reasons it fails the contract ('' when it passes)."""
    start = time.monotonic()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen([str(BIN / case.command[0]), *case.command[1:]], stdout=out, stderr=err, cwd=cwd,
                                env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE":
                                     "LOCALHOST"}, stdin=subprocess.DEVNULL)
        hung, status, peak_mb = False, None, 0.0
        while status is None:
            pid, code, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                status, peak_mb = os.waitstatus_to_exitcode(code), usage.ru_maxrss / 1024
                proc.returncode = status
            elif time.monotonic() - start > TIME_CAP_S:
                proc.kill()
                hung = True
                _, code, usage = os.wait4(proc.pid, 0)
                status, peak_mb = os.waitstatus_to_exitcode(code), usage.ru_maxrss / 1024
            else:
                time.sleep(0.02)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    problems = []
    if hung:
        problems.append(f"hung (> {TIME_CAP_S:.0f} s)")
    elif status not in (0, 1, 2):
        problems.append(f"exit {status}")
    lines = [line for line in stdout.splitlines() if line.strip()]
    if case.command[0] != "cyl-sim" and not hung:  # cyl-sim reports progress on stderr and files on disk
        try:
            objects = [json.loads(line) for line in lines]
            if not objects or not all(isinstance(o, dict) for o in objects):
                problems.append("no JSON object")
            elif case.tool:  # a target's own verdict: what it did wrong
                problems += objects[0].get("problems", ["no verdict"])
        except ValueError:
            problems.append("output not JSON")
    if "Traceback (most recent call last)" in stdout + stderr:
        problems.append("traceback")
    if peak_mb > MEMORY_CAP_MB:
        problems.append(f"peak memory {peak_mb:.0f} MB")
    return {"kind": case.kind, "name": case.name, "tool": case.tool or case.command[0], "exit": status,
            "time_s": round(time.monotonic() - start, 2), "peak_mb": round(peak_mb, 1), "problems": problems,
            "stdout": stdout[-300:], "stderr": stderr[-500:] if problems else ""}


def render_pair(work: Path) -> tuple[tuple[Path, Path], Path]:
    """A good stereo pair and its calibration from the simulator (the cases spoil one thing at a time)."""
    subprocess.run([str(BIN / "cyl-sim"), "--out", str(work / "sim"), "--n", "1", "--seed", "3"], check=True,
                   capture_output=True, timeout=300)
    scene = next((work / "sim").glob("scene_*"))
    return (scene / "left.png", scene / "right.png"), work / "sim" / "stereo.yaml"


def report(results: list[dict], seconds: float, prov: dict) -> str:
    """The Markdown table of the results, by class and by tool."""
    lines = ["# Fuzz: hostile input against the command-line tools and the running parts", "",
             *provenance.markdown(prov), "",
             f"`python bench/fuzz.py`: {len(results)} cases in {seconds:.0f} s. A case passes when it ends by "
             f"itself within {TIME_CAP_S:.0f} s with exit 0, 1 or 2, prints one JSON object per result, shows no "
             f"traceback and peaks under {MEMORY_CAP_MB:.0f} MB (with its children). Cases on a running part "
             "(`bench/fuzz_targets.py`: cyl-ursim's sockets, the laser switch on a pty, the nodes) also need the "
             "target to survive, to refuse with a reason, to answer in bounded time and to log no traceback; "
             "a node's run-time case sets every parameter of the node to values of one bad class.", "",
             "| class | tool | cases | passed | tracebacks | hangs | non-JSON | over memory | exits 0/1/2 | "
             "peak MB (max) | time s (max) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    groups = sorted({(r["kind"], r["tool"]) for r in results})
    for kind, tool in groups:
        rs = [r for r in results if (r["kind"], r["tool"]) == (kind, tool)]
        exits = Counter(r["exit"] for r in rs)

        def count(word: str, rs: list[dict] = rs) -> int:
            return sum(any(word in p for p in r["problems"]) for r in rs)
        lines.append(f"| {kind} | {tool} | {len(rs)} | {sum(not r['problems'] for r in rs)} | {count('traceback')} | "
                     f"{count('hung')} | {count('JSON')} | {count('memory')} | "
                     f"{exits.get(0, 0)}/{exits.get(1, 0)}/{exits.get(2, 0)} | "
                     f"{max(r['peak_mb'] for r in rs):.0f} | {max(r['time_s'] for r in rs):.1f} |")
    failed = [r for r in results if r["problems"]]
    lines += ["", f"**{len(results) - len(failed)} of {len(results)} passed.**", ""]
    if failed:
        lines += ["Failing cases:", ""] + [f"- {r['kind']} `{r['name']}` ({r['tool']}): {', '.join(r['problems'])}"
                                           for r in failed]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the cases (all, or every N-th), write the results unless sampling; exit 1 if any failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=1,
                        help="run every N-th case of each class only, its first included (and write no results)")
    args = parser.parse_args(argv)
    prov = provenance.record(__file__, MEASURES)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="cyl_fuzz_") as tmp:
        work = Path(tmp)
        pair, calib = render_pair(work)
        every = cases(work, pair, calib)
        selected = [c for kind in dict.fromkeys(c.kind for c in every) for c in
                    [c for c in every if c.kind == kind][:: args.sample]]
        results = []
        for k, case in enumerate(selected):
            results.append(run_case(case, work))
            flag = "ok" if not results[-1]["problems"] else "FAIL " + ", ".join(results[-1]["problems"])
            print(f"[{k + 1}/{len(selected)}] {case.kind} ({case.tool or case.command[0]}): {case.name}: {flag}",
                  file=sys.stderr, flush=True)
    text = report(results, time.monotonic() - start, prov)
    if args.sample == 1:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "fuzz.md").write_text(text)
        provenance.write_json(RESULTS / "fuzz.json", {"cases": results, "provenance": prov})
    print(text)
    return 1 if any(r["problems"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
