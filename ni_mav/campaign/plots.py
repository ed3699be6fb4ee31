"""PNG plots of a campaign (matplotlib's object API, Agg; no display needed).

* ``histograms.png`` -- per controller, the distribution of the peak error after the events, the
  settling time and the final error.
* ``parameters.png`` -- the peak error against each uncertain parameter that varied (a sample of
  at most :data:`SCATTER_POINTS` runs per controller), failures in red.
* ``failure-map.png`` -- success (dot) and failure (cross) of every run over two chosen
  parameters, one panel per controller.
* ``replay-SEED.png`` -- one replayed run: the true attitude against the reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ni_mav.campaign.distribution import parameter_columns

SCATTER_POINTS = 4000
COLOURS = {"ni": "tab:blue", "ni-raw": "tab:cyan", "ni-integral": "tab:purple", "px4": "tab:orange",
           "px4-tuned": "tab:green"}


def _controllers(columns) -> list[str]:
    return list(dict.fromkeys(columns["controller"].tolist()))


def plot_histograms(columns: dict, path: Path) -> Path:
    metrics = (("peak_error_deg", "peak error after the events [deg]"),
               ("settling_time_s", "settling time [s]"), ("final_error_deg", "final error [deg]"))
    figure = Figure(figsize=(13, 4), constrained_layout=True)
    for k, (metric, label) in enumerate(metrics):
        ax = figure.add_subplot(1, len(metrics), k + 1)
        finite = columns[metric][np.isfinite(columns[metric].astype(float))].astype(float)
        if finite.size == 0:
            continue
        bins = np.histogram_bin_edges(np.clip(finite, None, np.percentile(finite, 99.5)), bins=40)
        for name in _controllers(columns):
            values = columns[metric][columns["controller"] == name].astype(float)
            values = values[np.isfinite(values)]
            ax.hist(np.clip(values, None, bins[-1]), bins=bins, histtype="step", linewidth=1.5,
                    color=COLOURS.get(name), label=f"{name} ({values.size} runs)")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    return _save(figure, path)


def varied_parameters(columns: dict) -> list[str]:
    """The drawn numeric columns that are not constant."""
    names = []
    for name in parameter_columns():
        values = columns.get(name)
        if values is None or values.dtype.kind not in "fi":
            continue
        finite = values[np.isfinite(values)]
        if finite.size and np.ptp(finite) > 0:
            names.append(name)
    return names


def plot_parameters(columns: dict, path: Path, seed: int = 0) -> Path:
    names = varied_parameters(columns)
    controllers = _controllers(columns)
    figure = Figure(figsize=(4 * max(1, len(controllers)), 2.2 * max(1, len(names))),
                    constrained_layout=True)
    rng = np.random.default_rng(seed)
    for j, controller in enumerate(controllers):
        rows = np.flatnonzero(columns["controller"] == controller)
        if rows.size > SCATTER_POINTS:
            rows = np.sort(rng.choice(rows, SCATTER_POINTS, replace=False))
        failed = ~columns["success"][rows].astype(bool)
        peak = np.nan_to_num(columns["peak_error_deg"][rows].astype(float), nan=90.0)
        for i, name in enumerate(names):
            ax = figure.add_subplot(len(names), len(controllers), i * len(controllers) + j + 1)
            x = columns[name][rows].astype(float)
            ax.scatter(x[~failed], peak[~failed], s=2, color=COLOURS.get(controller, "k"))
            ax.scatter(x[failed], peak[failed], s=4, color="red", marker="x")
            ax.set_yscale("log")
            ax.set_xlabel(name, fontsize=8)
            if j == 0:
                ax.set_ylabel("peak error [deg]", fontsize=8)
            if i == 0:
                ax.set_title(f"{controller} (failures: red)", fontsize=9)
            ax.tick_params(labelsize=7)
    return _save(figure, path)


def plot_failure_map(columns: dict, x_name: str, y_name: str, path: Path) -> Path:
    controllers = _controllers(columns)
    figure = Figure(figsize=(4.5 * len(controllers), 4), constrained_layout=True)
    for j, controller in enumerate(controllers):
        rows = columns["controller"] == controller
        ok = columns["success"][rows].astype(bool)
        x, y = columns[x_name][rows].astype(float), columns[y_name][rows].astype(float)
        ax = figure.add_subplot(1, len(controllers), j + 1)
        ax.scatter(x[ok], y[ok], s=2, color="tab:green", label=f"success ({ok.sum()})")
        ax.scatter(x[~ok], y[~ok], s=8, color="red", marker="x", label=f"failed ({(~ok).sum()})")
        ax.set_xlabel(x_name)
        ax.set_ylabel(y_name)
        ax.set_title(controller)
        ax.legend(fontsize=8)
    return _save(figure, path)


def plot_replay(run, seed: int, controller: str, path: Path) -> Path:
    figure = Figure(figsize=(9, 6), constrained_layout=True)
    for axis, name in enumerate(("roll", "pitch", "yaw")):
        ax = figure.add_subplot(3, 1, axis + 1)
        ax.plot(run.t, np.degrees(run.reference[0, :, axis]), "k--", label="reference")
        ax.plot(run.t, np.degrees(run.attitude[0, :, axis]), color=COLOURS.get(controller),
                label=f"{controller}, true attitude")
        ax.set_ylabel(f"{name} [deg]")
        if axis == 0:
            ax.set_title(f"campaign run, seed {seed}")
            ax.legend(fontsize=8)
    ax.set_xlabel("t [s]")
    return _save(figure, path)


def _save(figure: Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    return path
