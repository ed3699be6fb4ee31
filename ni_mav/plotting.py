"""PNG plots of closed-loop runs (matplotlib, Agg; no display needed).

:func:`plot_trace` draws one run of the offline harness (:class:`sitl.harness.harness.Trace`, or anything
with the same attributes): per axis, the reference, the attitude the controller measured and the
true attitude [deg]; and the commanded and applied torque [N m] with the torque limits of the path.
It uses matplotlib's object API (:class:`matplotlib.figure.Figure`) rather than ``pyplot``, so it
keeps no global state and never opens a window.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

AXIS_NAMES = ("roll", "pitch", "yaw")


def plot_trace(trace, path: str | Path, title: str | None = None, dpi: int = 110) -> Path:
    """Write a PNG of one run: attitude and torque per axis.

    Parameters
    ----------
    trace : sitl.harness.harness.Trace
        Needs ``t`` [s], ``axis_signals(axis) -> (reference, true, measured)`` [rad],
        ``torque_cmd``, ``torque_applied`` (N, 3) [N m], ``torque_limit`` (3,) [N m],
        ``disturbance`` (N, 3) [N m] and ``scenario`` (``name``, ``description``, ``axis``).
    path : str or Path
        Output file (``.png``); parent directories are created.
    title : str, optional
        Figure title; default the scenario name and description.
    dpi : int
        Resolution [dots per inch].

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure = Figure(figsize=(12.0, 8.5), layout="constrained")
    grid = figure.subplots(3, 2, sharex=True)
    for axis in range(3):
        _attitude_panel(grid[axis, 0], trace, axis)
        _torque_panel(grid[axis, 1], trace, axis)
    for column in range(2):
        grid[2, column].set_xlabel("time [s]")
    scenario = trace.scenario
    figure.suptitle(title or f"{scenario.name}: {scenario.description}")
    figure.savefig(path, dpi=dpi, format="png")
    return path


def _attitude_panel(ax, trace, axis: int) -> None:
    reference, true, measured = trace.axis_signals(axis)
    ax.plot(trace.t, np.rad2deg(measured), color="tab:orange", lw=0.8, alpha=0.8,
            label="measured (controller input)")
    ax.plot(trace.t, np.rad2deg(true), color="tab:blue", lw=1.4, label="true")
    ax.plot(trace.t, np.rad2deg(reference), color="black", lw=1.0, ls="--", label="reference")
    focus = " (metrics)" if axis == trace.scenario.axis else ""
    unwrapped = ", unwrapped" if np.max(np.abs(reference)) > np.pi else ""
    ax.set_ylabel(f"{AXIS_NAMES[axis]} [deg{unwrapped}]{focus}")
    ax.grid(True, alpha=0.3)
    if axis == 0:
        ax.legend(loc="best", fontsize="small")


def _torque_panel(ax, trace, axis: int) -> None:
    limit = float(trace.torque_limit[axis])
    ax.plot(trace.t, trace.torque_cmd[:, axis], color="tab:green", lw=1.0, label="commanded")
    ax.step(trace.t, trace.torque_applied[:, axis], where="post", color="tab:purple", lw=0.8,
            alpha=0.8, label="applied (after delay and mixer)")
    disturbance = trace.disturbance[:, axis]
    if np.any(disturbance != 0.0):
        ax.plot(trace.t, disturbance, color="tab:red", lw=1.0, label="disturbance")
    for sign in (1.0, -1.0):
        ax.axhline(sign * limit, color="tab:red", lw=0.8, ls=":",
                   label="saturation limit" if sign > 0 else None)
    ax.set_ylabel(f"{AXIS_NAMES[axis]} torque [N m]")
    ax.grid(True, alpha=0.3)
    if axis == 0:
        ax.legend(loc="best", fontsize="small")
