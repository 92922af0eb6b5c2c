"""Simulator pairs as a rosbag2 recording, written by rosbags (for tests and benchmarks of bag replay).

The bag holds what ``ros2 bag record`` of a stereo driver would: Image (or image_transport's
CompressedImage) and CameraInfo per camera under ``/stereo``, one stamp per capture, the right image
written before the left one for every other pair.
"""

from pathlib import Path

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from cyl_locator.calibration import load_rig

TYPES = get_typestore(Stores.ROS2_JAZZY)
STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def _header(stamp: int) -> object:
    time = TYPES.types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    return TYPES.types["std_msgs/msg/Header"](stamp=time, frame_id="left_camera_optical_frame")


def _image(pixels: np.ndarray, stamp: int, fmt: str | None) -> tuple[str, object]:
    if fmt is None:
        return "sensor_msgs/msg/Image", TYPES.types["sensor_msgs/msg/Image"](
            header=_header(stamp), height=pixels.shape[0], width=pixels.shape[1], encoding="mono8", is_bigendian=0,
            step=pixels.shape[1], data=np.ascontiguousarray(pixels).ravel())
    data = cv2.imencode(f".{fmt}", pixels, [cv2.IMWRITE_JPEG_QUALITY, 95] if fmt == "jpeg" else [])[1].ravel()
    return "sensor_msgs/msg/CompressedImage", TYPES.types["sensor_msgs/msg/CompressedImage"](
        header=_header(stamp), format=f"mono8; {fmt} compressed ", data=data)


def _info(info: dict, stamp: int) -> object:
    roi = TYPES.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return TYPES.types["sensor_msgs/msg/CameraInfo"](
        header=_header(stamp), height=info["height"], width=info["width"], distortion_model=info["distortion_model"],
        d=np.array(info["d"]), k=np.array(info["k"]), r=np.array(info["r"]), p=np.array(info["p"]), binning_x=0,
        binning_y=0, roi=roi)


def write_bag(path: Path, scenes: Path, storage: str = "mcap", fmt: str | None = None,
              info_scale: dict[int, float] | None = None, stamp0: int = 1_750_000_000_000_000_000,
              period_ns: int = 100_000_000) -> Path:
    """The cyl-sim scenes of ``scenes`` (sub-folders in name order, its stereo.yaml) as a bag at ``path``.

    ``fmt`` None writes Image, 'png' or 'jpeg' CompressedImage on ``.../image_raw/compressed``;
    ``info_scale`` {pair index: factor} writes that pair's camera infos for a camera at another resolution.
    """
    rig = load_rig(scenes / "stereo.yaml")
    folders = sorted(p for p in scenes.iterdir() if (p / "left.png").is_file())
    suffix = "" if fmt is None else "/compressed"
    with Writer(path, version=9, storage_plugin=STORAGE[storage]) as writer:
        conns = {}
        for side in ("left", "right"):
            kind = "sensor_msgs/msg/Image" if fmt is None else "sensor_msgs/msg/CompressedImage"
            conns[side] = writer.add_connection(f"/stereo/{side}/image_raw{suffix}", kind, typestore=TYPES)
            conns[f"{side}_info"] = writer.add_connection(f"/stereo/{side}/camera_info", "sensor_msgs/msg/CameraInfo",
                                                          typestore=TYPES)
        for k, folder in enumerate(folders):
            stamp = stamp0 + k * period_ns
            scale = (info_scale or {}).get(k, 1.0)
            for side in (("left", "right") if k % 2 == 0 else ("right", "left")):
                info = rig.to_camera_info(side)
                if scale != 1.0:  # the calibration of a camera at another resolution
                    info["width"], info["height"] = int(info["width"] * scale), int(info["height"] * scale)
                    info["k"] = [v * scale if i in (0, 2, 4, 5) else v for i, v in enumerate(info["k"])]
                    info["p"] = [v * scale if i in (0, 2, 3, 5, 6, 7) else v for i, v in enumerate(info["p"])]
                writer.write(conns[f"{side}_info"], stamp, TYPES.serialize_cdr(_info(info, stamp),
                                                                              "sensor_msgs/msg/CameraInfo"))
                kind, msg = _image(cv2.imread(str(folder / f"{side}.png"), cv2.IMREAD_UNCHANGED), stamp, fmt)
                writer.write(conns[side], stamp + 1000, TYPES.serialize_cdr(msg, kind))
    return path
