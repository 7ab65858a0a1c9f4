"""wearaid: a head-worn stereo mobility aid that warns of steps, drop-offs and obstacles."""

import os

# The pipeline's matrix work is small ((N, 3) @ (3, 3) rotations, 3x3 eigenproblems): OpenBLAS's
# thread pool gains nothing on it, and its spinning workers take the core that OpenCV's matcher
# and the numba kernels need (`wearaid bench` at 640x480 on 2 cores: 103 -> 83 ms a frame).
# This must happen before numpy loads OpenBLAS; a value already in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
