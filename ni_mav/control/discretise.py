"""Exact ZOH and Tustin discretisation of a state-space model (no I/O, no clock).

These are :func:`scipy.signal.cont2discrete`'s ``"zoh"`` and ``"bilinear"`` (its generalised
bilinear transform with ``alpha = 1/2``), computed here with :mod:`scipy.linalg` directly.
Importing :mod:`scipy.signal` pulls in :mod:`scipy.stats` and costs 1.1-1.4 s, paid at every
service start (the law discretises its filter, the certificate its loop, at configure): on a
companion that restarts after a crash, that is over a second longer with the vehicle in the
autopilot's hold. ``tests/unit/test_discretise.py`` holds both equal to scipy.signal's to 1e-12.
:mod:`scipy.linalg` itself (about 0.5 s) is imported on first use, not with this module: the
SITL imports the control package for its angle helpers and never discretises.
"""

from __future__ import annotations

import numpy as np


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A_d, B_d)`` of ``x' = A x + B u`` with ``u`` held over ``dt`` [s] (``dt = 0``: ``(I, 0)``).

    The exponential of the augmented matrix ``[[A, B], [0, 0]] dt`` is ``[[A_d, B_d], [0, I]]``.
    """
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    n, m = a.shape[0], b.shape[1]
    if dt <= 0.0:
        return np.eye(n), np.zeros_like(b, dtype=float)
    from scipy.linalg import expm

    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n], augmented[:n, n:] = a, b
    exponential = expm(augmented * dt)
    return exponential[:n, :n], exponential[:n, n:]


def tustin(a, b, c, d, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A_d, B_d, C_d, D_d)`` by the bilinear (Tustin) transform ``s = (2/dt)(z - 1)/(z + 1)``."""
    from scipy.linalg import solve

    a, b, c, d = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, c, d))
    n = a.shape[0]
    ima = np.eye(n) - 0.5 * dt * a
    a_d = solve(ima, np.eye(n) + 0.5 * dt * a)
    b_d = solve(ima, dt * b)
    c_d = solve(ima.T, c.T).T
    d_d = d + 0.5 * (c @ b_d)
    return a_d, b_d, c_d, d_d
