"""sensor_msgs/Image <-> numpy without cv_bridge (mono8, mono16, bgr8, rgb8, 8UC1, 16UC1); CompressedImage -> numpy.

Arrays are (H, W) for mono and (H, W, 3) for colour, in the channel order the encoding names; ``to_bgr``
gives OpenCV's order. Rows may be padded (``step`` > width * bytes per pixel) and 16-bit data may be
big-endian: both are handled on reading; writing produces unpadded little-endian rows. A CompressedImage
is image_transport's ``compressed`` transport: PNG keeps 16 bits, JPEG is lossy.
"""

import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from cyl_locator.image_io import ImageError, decode_image

# encoding -> (numpy dtype, channels)
ENCODINGS = {"mono8": (np.uint8, 1), "8UC1": (np.uint8, 1), "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1),
             "bgr8": (np.uint8, 3), "rgb8": (np.uint8, 3)}


class EncodingError(ValueError):
    """An image message that cannot be read: unsupported encoding or inconsistent size fields."""


def image_to_array(msg: Image) -> np.ndarray:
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


def to_bgr_or_mono(msg: Image | CompressedImage) -> np.ndarray:
    """The pixels as OpenCV expects them: mono (H, W) unchanged, colour in BGR order."""
    if isinstance(msg, CompressedImage):
        try:  # the transport compresses colour as bgr8, so decoding gives BGR
            return decode_image(np.frombuffer(msg.data, np.uint8), f"compressed image ({msg.format or 'no format'})")
        except ImageError as err:
            raise EncodingError(str(err)) from None
    pixels = image_to_array(msg)
    return pixels[..., ::-1].copy() if msg.encoding == "rgb8" else pixels


def is_lossy(msg: Image | CompressedImage) -> bool:
    """Whether the image went through lossy compression (image_transport's JPEG format)."""
    return isinstance(msg, CompressedImage) and any(w in msg.format.lower() for w in ("jpeg", "jpg"))


def array_to_image(pixels: np.ndarray, encoding: str | None = None, header: Header | None = None) -> Image:
    """An Image message of ``pixels``: (H, W) uint8/uint16 as mono8/mono16, (H, W, 3) uint8 as bgr8 by default."""
    pixels = np.asarray(pixels)
    if encoding is None:
        encoding = ("mono16" if pixels.dtype == np.uint16 else "mono8") if pixels.ndim == 2 else "bgr8"
    if encoding not in ENCODINGS:
        raise EncodingError(f"unsupported image encoding {encoding!r} (supported: {', '.join(ENCODINGS)})")
    dtype, channels = ENCODINGS[encoding]
    shape_ok = pixels.ndim == 2 if channels == 1 else pixels.ndim == 3 and pixels.shape[2] == channels
    if not shape_ok or pixels.dtype != dtype:
        raise EncodingError(f"a {pixels.dtype} array of shape {pixels.shape} cannot be sent as {encoding}")
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = msg.width * channels * np.dtype(dtype).itemsize
    msg.data = np.ascontiguousarray(pixels, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()
    return msg
