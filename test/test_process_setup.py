"""How the nodes and cyl-locate set up their process: freed buffers are reused, NumPy has one BLAS thread."""

import os
import subprocess
import sys

FRAMES = """
import resource, sys
import numpy as np
from cyl_locator.heap import keep_freed_memory
if sys.argv[1] == "keep" and not keep_freed_memory():
    sys.exit("keep_freed_memory failed")
def frame():  # three 2.4 MB buffers, as a 16-bit pair and its 8-bit images
    buffers = [np.ones(1280 * 960 * 2, np.uint8) for _ in range(3)]
    del buffers
frame()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    frame()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _page_faults(mode: str) -> int:
    done = subprocess.run([sys.executable, "-c", FRAMES, mode], capture_output=True, text=True, timeout=60,
                          check=True)
    return int(done.stdout)


def test_freed_buffers_are_reused_instead_of_mapped_again():
    # glibc's defaults give each frame's buffers back to the kernel (a fault per 4 KiB page when used again)
    assert _page_faults("default") > 20 * 1000
    assert _page_faults("keep") < 100


BLAS_THREADS = """
import ctypes, sys
import cyl_locator.cli.locate  # a command-line tool: it imports NumPy
lib = next(line.split()[-1] for line in open("/proc/self/maps") if "numpy.libs/libopenblas" in line)
print(ctypes.CDLL(lib).openblas_get_num_threads64_())
"""


def test_the_package_runs_numpy_on_one_blas_thread_unless_told_otherwise():
    # threads for tiny matrices only spin: an inverse of 3 x 3 took milliseconds on a busy two-core machine
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    threads = [subprocess.run([sys.executable, "-c", BLAS_THREADS], capture_output=True, text=True, timeout=60,
                              check=True, env={**env, **chosen}).stdout.strip()
               for chosen in ({}, {"OPENBLAS_NUM_THREADS": "2"})]
    assert threads == ["1", "2"]
