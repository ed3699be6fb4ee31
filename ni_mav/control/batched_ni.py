"""The NI law for N vehicles at once (Monte Carlo campaigns): :mod:`ni_mav.control.ni`, by row.

The same law as :class:`ni_mav.control.ni.NIAttitudeController` on its scalar path (diagonal
Gamma, zero-order-hold discretisation, the paper's law without the optional integral), with
per-vehicle gains: each row of every array is one vehicle. Per sample, for errors
``e = eta - eta_ref`` (yaw wrapped; paper eq. ``control_law`` and ``SNI_controller``)::

    tau_eta = -Kp e + v
    tau_B   = W(eta)^-T tau_eta       (pitch guarded at +-85 deg), clipped to the torque limit
    v      <- a v + b e,   a = exp(-Gamma phi T),   b = (1 - a) / phi

It equals the scalar law to 1e-12 (``tests/unit/test_batched_ni.py``). Pure: no I/O, no clock.
"""

from __future__ import annotations

import numpy as np

from ni_mav.control.angles import PITCH_SINGULARITY_GUARD


def _rows(value, n: int, name: str) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), (n, 3)).copy()
    if not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise ValueError(f"{name} must be finite and positive, per axis")
    return array


class BatchedNIController:
    """N independent NI laws with diagonal Gamma, sampled at one fixed rate.

    Parameters
    ----------
    n : int
        Number of vehicles.
    kp, gamma, phi : array_like, shape (3,) or (N, 3)
        Stiffness [N m/rad], Gamma diagonal, Phi diagonal [rad/(N m)] per vehicle and axis.
    rate_hz : float
        Update rate [Hz].
    torque_limit : array_like, shape (3,) or (N, 3), optional
        Symmetric body-torque limit [N m]; ``None``: no clip.
    """

    def __init__(self, n: int, kp, gamma, phi, rate_hz: float, torque_limit=None) -> None:
        if int(n) < 1 or not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError("n must be >= 1 and rate_hz positive")
        self.n = int(n)
        self.kp = _rows(kp, self.n, "kp")
        gamma = np.asarray(gamma, dtype=float)
        self.gamma = _rows(np.diagonal(gamma, axis1=-2, axis2=-1) if gamma.shape[-2:] == (3, 3)
                           else gamma, self.n, "gamma")
        self.phi = _rows(phi, self.n, "phi")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.torque_limit = None if torque_limit is None else _rows(torque_limit, self.n,
                                                                     "torque_limit")
        self.a = np.exp(-self.gamma * self.phi * self.period)
        self.b = (1.0 - self.a) / self.phi
        self.state = np.zeros((self.n, 3))

    @classmethod
    def from_config(cls, n: int, controller, rate_hz: float) -> "BatchedNIController":
        """N copies of the law of a :class:`ni_mav.config.ControllerConfig` (its integral, if
        any, is not batched: ``ValueError``)."""
        if controller.ki is not None and any(k > 0 for k in controller.ki):
            raise ValueError("the batched law has no integral term: use a config without ki")
        if controller.discretisation != "zoh":
            raise ValueError("the batched law is the zero-order-hold discretisation")
        return cls(n, controller.kp, controller.gamma, controller.phi, rate_hz,
                   torque_limit=controller.torque_limit)

    def reset(self) -> None:
        self.state = np.zeros((self.n, 3))

    def update(self, attitude: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """One sample for every vehicle: attitudes and references (N, 3) [rad] -> body torques
        (N, 3) [N m]."""
        error = attitude - reference
        error[:, 2] = (error[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        torque_euler = self.state - self.kp * error
        torque = _euler_torque_to_body(attitude, torque_euler)
        if self.torque_limit is not None:
            np.clip(torque, -self.torque_limit, self.torque_limit, out=torque)
        self.state = self.a * self.state + self.b * error
        return torque


def _euler_torque_to_body(attitude: np.ndarray, torque_euler: np.ndarray) -> np.ndarray:
    """``W(eta)^-T tau_eta`` by row, in the closed form of the scalar law."""
    roll = attitude[:, 0]
    pitch = np.clip(attitude[:, 1], -PITCH_SINGULARITY_GUARD, PITCH_SINGULARITY_GUARD)
    t0, t1, t2 = torque_euler[:, 0], torque_euler[:, 1], torque_euler[:, 2]
    sr, cr = np.sin(roll), np.cos(roll)
    u = (t2 + np.sin(pitch) * t0) / np.cos(pitch)
    return np.stack([t0, cr * t1 + sr * u, -sr * t1 + cr * u], axis=1)
