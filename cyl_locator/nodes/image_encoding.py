"""numpy -> sensor_msgs/Image and CompressedImage without cv_bridge (reading: capture/image_messages).

Raw images have unpadded little-endian rows; compressed ones are image_transport's ``compressed`` transport
(its ``format`` spelling: ``mono8; png compressed ``, ``bgr8; jpeg compressed bgr8``).
"""

import cv2
import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from cyl_locator.capture.image_messages import ENCODINGS, EncodingError


def default_encoding(pixels: np.ndarray) -> str:
    """mono8 or mono16 for (H, W) uint8 or uint16 pixels, bgr8 for (H, W, 3)."""
    return ("mono16" if pixels.dtype == np.uint16 else "mono8") if pixels.ndim == 2 else "bgr8"


def array_to_image(pixels: np.ndarray, encoding: str | None = None, header: Header | None = None) -> Image:
    """An Image message of ``pixels`` in ``encoding`` (default: :func:`default_encoding`)."""
    pixels = np.asarray(pixels)
    if encoding is None:
        encoding = default_encoding(pixels)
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


def array_to_compressed(pixels: np.ndarray, codec: str, header: Header | None = None, jpeg_quality: int = 90,
                        ) -> CompressedImage:
    """A CompressedImage of (H, W) mono or (H, W, 3) BGR ``pixels``: ``codec`` png (lossless) or jpeg (8-bit)."""
    pixels = np.asarray(pixels)
    if codec not in ("png", "jpeg") or (codec == "jpeg" and pixels.dtype != np.uint8):
        raise EncodingError(f"cannot compress a {pixels.dtype} image as {codec!r} (png: 8 or 16 bits; jpeg: 8 bits)")
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if codec == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, data = cv2.imencode(f".{'jpg' if codec == 'jpeg' else 'png'}", pixels, params)
    if not ok:
        raise EncodingError(f"OpenCV could not encode a {pixels.shape} {pixels.dtype} image as {codec}")
    msg = CompressedImage(format=f"{default_encoding(pixels)}; {codec} compressed {'bgr8' if pixels.ndim == 3 else ''}",
                          data=data.tobytes())
    if header is not None:
        msg.header = header
    return msg
