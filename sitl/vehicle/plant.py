"""The contract every SITL plant follows: a pure ``step(state, command, dt) -> state``.

Plants know physics only: no sockets, no clock, no MAVLink. The MAVLink emulation
(:mod:`sitl.server.mavlink_server`) and the offline harness (:mod:`sitl.harness.harness`) drive them.

Frames and units: world NED, body FRD, SI; quaternions ``[w, x, y, z]`` body-to-world.
Rotor order is PX4 quad-X (1 front-right, 2 rear-left, 3 front-left, 4 rear-right).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from ni_mav.control.angles import quaternion_to_euler


def _zeros3() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class PlantInput:
    """What acts on the vehicle during one step.

    Attributes
    ----------
    motors : numpy.ndarray, shape (4,)
        Normalised motor commands in [0, 1] (see :mod:`ni_mav.airframe`).
    torque_disturbance : numpy.ndarray, shape (3,)
        External body torque [N m].
    force_disturbance : numpy.ndarray, shape (3,)
        External world-frame (NED) force [N].
    """

    motors: np.ndarray
    torque_disturbance: np.ndarray = field(default_factory=_zeros3)
    force_disturbance: np.ndarray = field(default_factory=_zeros3)


@dataclass(frozen=True)
class VehicleState:
    """Full state of a plant at time ``time``.

    Attributes
    ----------
    time : float
        Simulated time [s].
    position : numpy.ndarray, shape (3,)
        NED position [m] (z is down: 10 m altitude is z = -10).
    velocity : numpy.ndarray, shape (3,)
        NED velocity [m/s].
    quaternion : numpy.ndarray, shape (4,)
        Attitude ``[w, x, y, z]``, body to world.
    angular_velocity : numpy.ndarray, shape (3,)
        Body rates (p, q, r) [rad/s].
    rotor_speeds : numpy.ndarray, shape (4,)
        Rotor speeds [rad/s].
    landed : bool
        On the ground.
    crashed : bool
        Hit the ground harder than the crash threshold.
    extra : dict
        Plant-specific data (e.g. the JSBSim handle); not part of the physics contract.
    """

    time: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    angular_velocity: np.ndarray
    rotor_speeds: np.ndarray
    landed: bool = False
    crashed: bool = False
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) [rad], ZYX."""
        return quaternion_to_euler(self.quaternion)

    @property
    def altitude(self) -> float:
        """Height above the ground plane [m] (``-z``)."""
        return float(-self.position[2])

    def evolve(self, **changes) -> "VehicleState":
        """A copy with some fields changed."""
        return replace(self, **changes)


class Plant(Protocol):
    """What :mod:`sitl.harness.harness` and :mod:`sitl.server.mavlink_server` need from a plant."""

    name: str

    def initial_state(self, altitude: float = 10.0, euler=(0.0, 0.0, 0.0),
                      on_ground: bool = False) -> VehicleState:
        """A state at rest: hovering at ``altitude`` [m] (rotors at hover speed) or on the ground."""

    def step(self, state: VehicleState, command: PlantInput, dt: float) -> VehicleState:
        """Advance ``dt`` seconds with ``command`` held constant."""
