"""numpy -> sensor_msgs/Image without cv_bridge: unpadded little-endian rows (reading: capture/image_messages)."""

import numpy as np
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from cyl_locator.capture.image_messages import ENCODINGS, EncodingError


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
