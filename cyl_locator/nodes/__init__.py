"""ROS 2 glue: nodes that convert messages, hold parameters and call the core packages.

The pipeline's linear algebra is on tiny matrices; multi-threaded BLAS only spins (a node at 10 Hz used
1.4 cores instead of 0.4). Unless the user chose otherwise, the nodes' processes use one BLAS thread;
this must happen before NumPy is first imported, hence here.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
