"""ni-mav: velocity-free nonlinear negative-imaginary quadrotor attitude control over MAVLink.

The control law (:mod:`ni_mav.control`) implements Ghallab & Petersen, "Velocity-Free Attitude
Control of Quadrotors: A Nonlinear Negative Imaginary Approach" (Sections 4.1-4.2).
"""

import os

# One BLAS thread: every matrix here is 3x3 or a few dozen states, where OpenBLAS's worker threads
# only add wake-ups and cross-core jitter to the control loop (and hold their buffers). Set before
# anything imports numpy; a value the user exported wins. Measured: the unit suite took 101 s with
# OpenBLAS's default threads and 76 s with one, on this 2-core machine.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
del _variable

__version__ = "0.1.0"
