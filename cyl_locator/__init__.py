"""cyl_locator: stereo cross-laser location of cylindrical textile parts (ROS 2 Jazzy)."""

import os

__version__ = "0.1.0"

# Read by OpenCV when it loads, so set before anything imports cv2: its decoders refuse an image of more
# pixels (cv2.error) instead of allocating it. A 4 MB PNG can declare 18000 x 18000 colour pixels (1 GB).
MAX_IMAGE_PIXELS = 50_000_000
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
