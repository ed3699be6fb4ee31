"""Compiled (numba) kernels of the offline closed loop, for Monte Carlo campaigns."""
