"""cyl_locator: stereo cross-laser location of cylindrical textile parts (ROS 2 Jazzy)."""

import os

__version__ = "0.1.0"

# Read by OpenCV when it loads, so set before anything imports cv2: its decoders refuse an image of more
# pixels (cv2.error) instead of allocating it. A 4 MB PNG can declare 18000 x 18000 colour pixels (1 GB).
MAX_IMAGE_PIXELS = 50_000_000
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))

# The pipeline's linear algebra is on tiny matrices: multi-threaded BLAS only spins (a locator node at 10 Hz
# used 1.4 cores instead of 0.4; an inverse of 3 x 3 took milliseconds on a busy machine). Every process of the
# package (nodes, command-line tools) uses one BLAS thread unless the user chose otherwise; read when NumPy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
