"""The ``odocov`` command line.

Before anything imports numpy, one thread is asked of its BLAS library (OpenBLAS) unless
the environment says otherwise: the commands' matrices are 3x3 stacks and small systems,
which a BLAS thread pool never speeds up, and OpenBLAS's pool costs every process about
0.1 s of a second core (its threads wait for work by spinning, from numpy's import on).
The long computations have threads of their own (:mod:`odocov.propagation._background`,
the Monte Carlo runs), which would compete with BLAS threads for the cores.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
