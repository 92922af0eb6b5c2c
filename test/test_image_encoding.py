"""sensor_msgs/Image conversion without cv_bridge: every encoding, padded rows, big-endian, bad input; and
image_transport's CompressedImage (PNG 16 bit, JPEG, undecodable data, an image bomb)."""

import os
import struct
import zlib

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from cyl_locator.capture.image_messages import EncodingError, image_to_array, is_lossy, to_bgr_or_mono
from cyl_locator.nodes.image_encoding import array_to_image

RNG = np.random.default_rng(3)


@pytest.mark.parametrize(("encoding", "shape", "dtype"), [
    ("mono8", (7, 5), np.uint8), ("mono16", (7, 5), np.uint16), ("bgr8", (4, 6, 3), np.uint8),
    ("rgb8", (4, 6, 3), np.uint8), ("8UC1", (3, 3), np.uint8), ("16UC1", (3, 2), np.uint16)])
def test_round_trip(encoding, shape, dtype):
    pixels = RNG.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)
    msg = array_to_image(pixels, encoding, Header(frame_id="left_camera_optical_frame"))
    assert msg.encoding == encoding and msg.header.frame_id == "left_camera_optical_frame"
    assert (msg.height, msg.width) == shape[:2] and msg.step == shape[1] * pixels.itemsize * (pixels.size // (
        shape[0] * shape[1]))
    back = image_to_array(msg)
    assert back.dtype == dtype and np.array_equal(back, pixels)


def test_default_encodings():
    assert array_to_image(np.zeros((2, 2), np.uint8)).encoding == "mono8"
    assert array_to_image(np.zeros((2, 2), np.uint16)).encoding == "mono16"
    assert array_to_image(np.zeros((2, 2, 3), np.uint8)).encoding == "bgr8"


def test_rgb_is_returned_in_opencv_order():
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red
    bgr = to_bgr_or_mono(array_to_image(rgb, "rgb8"))
    assert np.all(bgr[..., 2] == 200) and np.all(bgr[..., 0] == 0)


def test_padded_rows_and_big_endian_mono16():
    pixels = RNG.integers(0, 65535, (4, 3)).astype(np.uint16)
    msg = Image(height=4, width=3, encoding="mono16", is_bigendian=1, step=8)  # 6 bytes of pixels + 2 padding
    rows = [pixels[r].astype(">u2").tobytes() + b"\xee\xee" for r in range(4)]
    msg.data = b"".join(rows)
    assert np.array_equal(image_to_array(msg), pixels)


@pytest.mark.parametrize(("msg", "words"), [
    (Image(height=2, width=2, encoding="yuv422", step=4, data=bytes(8)), "unsupported image encoding"),
    (Image(height=2, width=2, encoding="mono8", step=2, data=bytes(3)), "too short"),
    (Image(height=2, width=4, encoding="bgr8", step=4, data=bytes(24)), "too short"),
    (Image(height=0, width=0, encoding="mono8", step=0), "empty image"),
])
def test_bad_messages_are_refused(msg, words):
    with pytest.raises(EncodingError, match=words):
        image_to_array(msg)


def test_arrays_that_do_not_fit_the_encoding_are_refused():
    with pytest.raises(EncodingError, match="cannot be sent as mono8"):
        array_to_image(np.zeros((2, 2), np.uint16), "mono8")
    with pytest.raises(EncodingError, match="cannot be sent as bgr8"):
        array_to_image(np.zeros((2, 2), np.uint8), "bgr8")


def test_compressed_png_keeps_16_bits_and_jpeg_is_flagged_lossy():
    pixels = np.random.default_rng(1).integers(0, 65536, (48, 64), dtype=np.uint16)
    png = CompressedImage(format="mono16; png compressed ", data=cv2.imencode(".png", pixels)[1].tobytes())
    decoded = to_bgr_or_mono(png)
    assert decoded.dtype == np.uint16 and np.array_equal(decoded, pixels) and not is_lossy(png)
    colour = np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    jpeg = CompressedImage(format="bgr8; jpeg compressed bgr8", data=cv2.imencode(".jpg", colour)[1].tobytes())
    assert to_bgr_or_mono(jpeg).shape == (48, 64, 3) and is_lossy(jpeg)


@pytest.mark.parametrize(("data", "words"), [(b"", "empty"),
                                             (b"\x89PNG\r\n\x1a\n" + b"\x00" * 40, "not an image OpenCV can decode"),
                                             (os.urandom(2000), "not an image OpenCV can decode")])
def test_undecodable_compressed_images_are_refused(data, words):
    with pytest.raises(EncodingError, match=words):
        to_bgr_or_mono(CompressedImage(format="png", data=data))


def test_an_image_bomb_is_refused_before_it_is_decoded():
    header = struct.pack(">IIBBBBB", 20000, 20000, 8, 2, 0, 0, 0)  # 400 MP of colour declared in 60 bytes
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(b"\x00" * 100)) + \
        chunk(b"IEND", b"")
    with pytest.raises(EncodingError, match="more than 50 megapixels"):
        to_bgr_or_mono(CompressedImage(format="png", data=data))
