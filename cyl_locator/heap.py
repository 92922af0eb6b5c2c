"""The process's heap: keep freed memory for reuse, so image-sized buffers are not faulted in again each frame.

glibc returns a freed block of more than its mmap threshold to the kernel at once, and trims the heap's free
top beyond its trim threshold; a later block of that size is then mapped afresh and each of its pages faults
on first use. A 1280x960 pair's buffers (8- and 16-bit images, their copies and pyramids) cost the locator
some 600-900 page faults a pair that way: 2-3 ms on a virtual machine (about 3.5 µs a fault), less on bare
metal. :func:`keep_freed_memory` raises both thresholds, the usual set-up of a real-time process (ROS 2's
real-time guide turns both off); the nodes, ``cyl-locate`` and the locator's benchmark call it at start.
"""

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's largest on 64-bit machines: bigger blocks are still mapped
TRIM_THRESHOLD = 256 * 1024 * 1024  # free heap top kept up to this much (the process's memory stays bounded)


def keep_freed_memory() -> bool:
    """Keep freed blocks up to 32 MiB in the heap for reuse, and up to 256 MiB of free heap; whether it could.

    A C library other than glibc (no ``mallopt``) is left as it is.
    """
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt if name else None
    except (OSError, AttributeError):
        return False
    if mallopt is None:
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
