"""tactcal: learn a tactile tool's transform on a robot flange by touch."""

import os
from importlib.metadata import PackageNotFoundError, version

# One BLAS thread: tactcal's matrices are small or tall-and-thin (9 columns), where a second
# thread costs more in hand-offs than it computes, and idle BLAS workers spin on the core the
# control loop or an emulator needs (an 18000 x 9 SVD took 10x longer with two threads on a
# 2-core machine). Set before NumPy loads; an explicit setting in the environment wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

try:
    __version__ = version("tactcal")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
