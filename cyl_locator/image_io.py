"""Reading images from files and buffers: one error type, regular files only, a pixel limit before decoding.

OpenCV refuses images over ``cyl_locator.MAX_IMAGE_PIXELS`` (set where the package is imported) before it
allocates them; every refusal, unreadable or truncated file becomes an :class:`ImageError` naming it.
"""

from pathlib import Path

import cv2
import numpy as np

from cyl_locator import MAX_IMAGE_PIXELS

MAX_IMAGE_BYTES = 400 << 20  # an image file larger than 50 MP of 16-bit colour, uncompressed


class ImageError(ValueError):
    """An image that cannot be read; the message names the file (or buffer) and why."""


def decode_image(data: bytes | np.ndarray, name: str = "image") -> np.ndarray:
    """The pixels of an encoded image (PNG, JPEG, TIFF, ...), bit depth and channels as stored."""
    buffer = np.frombuffer(data, np.uint8) if isinstance(data, bytes | bytearray) else np.asarray(data, np.uint8)
    if buffer.size == 0:
        raise ImageError(f"{name}: empty")
    try:
        image = cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED)
    except cv2.error as err:
        if "CV_IO_MAX_IMAGE_PIXELS" in str(err):
            raise ImageError(f"{name}: more than {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels") from None
        raise ImageError(f"{name}: OpenCV cannot decode it ({str(err).strip().splitlines()[-1]})") from None
    if image is None:
        raise ImageError(f"{name}: not an image OpenCV can decode (truncated, empty or another format)")
    return image


def read_image(path: str | Path) -> np.ndarray:
    """An image file's pixels as stored; ImageError for anything but a readable regular image file."""
    path = Path(path)
    if not path.is_file():  # a FIFO or a device would block or never end
        raise ImageError(f"cannot read image {path}: {'missing' if not path.exists() else 'not a regular file'}")
    try:
        if path.stat().st_size > MAX_IMAGE_BYTES:
            raise ImageError(f"cannot read image {path}: larger than {MAX_IMAGE_BYTES >> 20} MB")
        data = path.read_bytes()
    except OSError as err:
        raise ImageError(f"cannot read image {path}: {err.strerror or err}") from None
    return decode_image(data, f"cannot read image {path}")
