"""The SITL's ground-truth log: what really happened to the vehicle, for tests and analysis.

One row per recorded physics step (every ``decimation``-th step), written on exit as ``.npz``
(numpy arrays, one per column) or ``.csv`` (one column per component, with a header). Columns:

=====================  =======  =============================================================
``time``               s        simulated time since start (not reset by a reboot)
``time_boot_ms``       ms       the autopilot's boot clock (jumps back at a reboot)
``position``           m        NED, shape (N, 3)
``velocity``           m/s      NED, shape (N, 3)
``quaternion``         -        ``[w, x, y, z]`` body to NED, shape (N, 4)
``euler``              rad      true (roll, pitch, yaw), shape (N, 3)
``angular_velocity``   rad/s    true body rates, shape (N, 3)
``attitude_estimate``  rad      the estimator model's (roll, pitch, yaw) (what ATTITUDE sends)
``gyro``               rad/s    the gyro model's body rates
``rotor_speeds``       rad/s    shape (N, 4)
``motors``             -        motor commands in [0, 1], shape (N, 4)
``custom_mode``        -        PX4 ``custom_mode`` (decode with :func:`ni_mav.modes.px4_decode`)
``armed``              -        1 armed, 0 disarmed
``landed``             -        1 on the ground
=====================  =======  =============================================================

The ``.npz`` also holds ``summary``: a JSON string with the server's counters and timing.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

COLUMNS = {
    "time": 1, "time_boot_ms": 1, "position": 3, "velocity": 3, "quaternion": 4, "euler": 3,
    "angular_velocity": 3, "attitude_estimate": 3, "gyro": 3, "rotor_speeds": 4, "motors": 4,
    "custom_mode": 1, "armed": 1, "landed": 1,
}
_WIDTH = sum(COLUMNS.values())


class TruthLog:
    """Collects rows from a :class:`sitl.simulation.Simulation` and writes them on :meth:`save`.

    Parameters
    ----------
    path : str or Path
        ``.npz`` or ``.csv``.
    decimation : int
        Record every ``decimation``-th call of :meth:`record`.
    """

    def __init__(self, path: str | Path, decimation: int = 1) -> None:
        self.path = Path(path)
        if self.path.suffix not in (".npz", ".csv"):
            raise ValueError(f"truth log {self.path}: use a .npz or .csv file name")
        self.decimation = max(1, int(decimation))
        self._calls = 0
        self._rows: list[np.ndarray] = []

    def record(self, sim) -> None:
        """Append the simulation's current state (subject to decimation)."""
        self._calls += 1
        if (self._calls - 1) % self.decimation:
            return
        state, autopilot = sim.state, sim.autopilot
        self._rows.append(np.concatenate([
            [sim.time, autopilot.time_boot_ms(sim.time)], state.position, state.velocity,
            state.quaternion, state.euler, state.angular_velocity, sim.attitude_estimate,
            sim.gyro, state.rotor_speeds, autopilot.motors,
            [autopilot.custom_mode, float(autopilot.armed), float(state.landed)]]))

    def columns(self) -> dict[str, np.ndarray]:
        """The recorded data as named arrays (see the module table)."""
        table = np.array(self._rows).reshape(-1, _WIDTH)
        out, start = {}, 0
        for name, width in COLUMNS.items():
            block = table[:, start:start + width]
            out[name] = block[:, 0] if width == 1 else block
            start += width
        for name in ("time_boot_ms", "custom_mode", "armed", "landed"):
            out[name] = out[name].astype(np.int64)
        return out

    def save(self, summary: dict | None = None) -> Path:
        """Write the file; returns its path."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        data = self.columns()
        if self.path.suffix == ".npz":
            np.savez_compressed(self.path, summary=json.dumps(summary or {}), **data)
        else:
            self._save_csv(data)
        return self.path

    def _save_csv(self, data: dict[str, np.ndarray]) -> None:
        header, blocks = [], []
        for name, values in data.items():
            values = values.reshape(len(values), -1)
            width = values.shape[1]
            header += [name] if width == 1 else [f"{name}_{i}" for i in range(width)]
            blocks.append(values)
        with self.path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(np.hstack(blocks).tolist() if blocks else [])


def load_truth_log(path: str | Path) -> dict:
    """Read a ``.npz`` truth log back: the named arrays plus ``summary`` (a dict)."""
    with np.load(Path(path)) as data:
        out = {name: data[name] for name in data.files if name != "summary"}
        out["summary"] = json.loads(str(data["summary"])) if "summary" in data.files else {}
    return out
