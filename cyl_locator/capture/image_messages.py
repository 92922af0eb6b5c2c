"""Pixels of image messages without cv_bridge and without ROS: sensor_msgs/Image and CompressedImage fields.

Works on any object with those fields (an rclpy message, or one read from a bag by rosbags). Raw images:
mono8, mono16, bgr8, rgb8, 8UC1, 16UC1; arrays are (H, W) for mono and (H, W, 3) for colour, in the
channel order the encoding names (``to_bgr_or_mono`` gives OpenCV's). Rows may be padded (``step`` >
width * bytes per pixel) and 16-bit data may be big-endian. A CompressedImage is image_transport's
``compressed`` transport: PNG keeps 16 bits, JPEG is lossy.
"""

from typing import Any

import numpy as np

from cyl_locator.image_io import ImageError, decode_image

# encoding -> (numpy dtype, channels)
ENCODINGS = {"mono8": (np.uint8, 1), "8UC1": (np.uint8, 1), "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1),
             "bgr8": (np.uint8, 3), "rgb8": (np.uint8, 3)}


class EncodingError(ValueError):
    """An image message that cannot be read: unsupported encoding or inconsistent size fields."""


def image_to_array(msg: Any) -> np.ndarray:
    """The pixels of ``msg`` as an array in the message's encoding (a copy, safe to keep)."""
    if msg.encoding not in ENCODINGS:
        raise EncodingError(f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[msg.encoding]
    itemsize = np.dtype(dtype).itemsize
    row = msg.width * channels * itemsize
    if msg.height == 0 or msg.width == 0:
        raise EncodingError("empty image (width or height 0)")
    if msg.step < row or len(msg.data) < msg.step * (msg.height - 1) + row:
        raise EncodingError(f"image data too short: {len(msg.data)} bytes for {msg.height} rows of step "
                            f"{msg.step} ({msg.width} x {channels} x {itemsize} bytes per row)")
    raw = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * (msg.height - 1) + row)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(msg.height, row), strides=(msg.step, 1))
    order = ">" if msg.is_bigendian else "<"
    pixels = rows.copy().view(np.dtype(dtype).newbyteorder(order)).astype(dtype, copy=False)
    return pixels.reshape(msg.height, msg.width) if channels == 1 else pixels.reshape(msg.height, msg.width, 3)


def is_compressed(msg: Any) -> bool:
    """Whether ``msg`` is a CompressedImage (it has a format, not an encoding)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def to_bgr_or_mono(msg: Any) -> np.ndarray:
    """The pixels as OpenCV expects them: mono (H, W) unchanged, colour in BGR order."""
    if is_compressed(msg):
        try:  # the transport compresses colour as bgr8, so decoding gives BGR
            return decode_image(np.frombuffer(msg.data, np.uint8), f"compressed image ({msg.format or 'no format'})")
        except ImageError as err:
            raise EncodingError(str(err)) from None
    pixels = image_to_array(msg)
    return pixels[..., ::-1].copy() if msg.encoding == "rgb8" else pixels


def is_lossy(msg: Any) -> bool:
    """Whether the image went through lossy compression (image_transport's JPEG format)."""
    return is_compressed(msg) and any(w in msg.format.lower() for w in ("jpeg", "jpg"))
