"""The built-in plant for N vehicles at once: :mod:`sitl.vehicle.dynamics` stepped with numpy.

The same equations as :class:`sitl.vehicle.dynamics.RigidBodyQuadrotor` (6-DOF rigid body,
first-order motors, rotor gyroscopic and reaction torques, linear and angular drag, steady wind),
the same fixed-step RK4, quaternion normalisation and rotor-speed clip, for a batch of vehicles
that may each have their own mass, inertia and motor lag (a Monte Carlo campaign's draws). One
batched vehicle equals the scalar plant to 1e-9 (``tests/unit/test_batched_dynamics.py``).

Differences, on purpose: free flight only, and no ground contact (campaign runs fly far above
the ground; a vehicle that reaches ``z >= 0`` is reported by :meth:`BatchedQuadrotor.below_ground`
and counts as lost). States are one array, shape ``(N, 17)``, packed as
:func:`sitl.vehicle.dynamics._pack` packs one vehicle:
``[p(3), v(3), q(4), omega(3), w(4)]`` (NED position and velocity, quaternion body to NED, body
rates, rotor speeds).

Inside a step the states are transposed to ``(17, N)``, so that each state component is one
contiguous length-N row: the cost per step is a fixed number of numpy operations whatever N, and
the batch pays numpy's per-call overhead once for all vehicles.
"""

from __future__ import annotations

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion

STATE_SIZE = 17


def _per_vehicle(value, n: int, name: str, shape=()) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), (n, *shape)).copy()
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


class BatchedQuadrotor:
    """N quadrotors of one airframe, each with its own model-mismatch factors.

    Parameters
    ----------
    airframe : Airframe
        Geometry, nominal mass and inertia, rotor model.
    n : int
        Number of vehicles.
    mass_scale, inertia_scale, motor_lag_scale : float or array_like, shape (N,)
        Factors on the airframe's mass, inertia and motor time constant, per vehicle.
    wind_ned : array_like, shape (3,) or (N, 3)
        Steady wind [m/s].
    rotor_reaction : bool
        Include the reaction torque of accelerating rotors (as the scalar plant's default).
    """

    def __init__(self, airframe: Airframe, n: int, mass_scale=1.0, inertia_scale=1.0,
                 motor_lag_scale=1.0, wind_ned=(0.0, 0.0, 0.0), rotor_reaction: bool = True) -> None:
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, not {n!r}")
        self.airframe = airframe
        self.n = int(n)
        scales = {name: _per_vehicle(value, self.n, name) for name, value in
                  (("mass_scale", mass_scale), ("inertia_scale", inertia_scale),
                   ("motor_lag_scale", motor_lag_scale))}
        for name, value in scales.items():
            if np.any(value <= 0.0):
                raise ValueError(f"{name} must be positive")
        self.mass = airframe.mass * scales["mass_scale"]
        self.inertia = np.asarray(airframe.inertia, dtype=float)[None, :] * \
            scales["inertia_scale"][:, None]
        self.inv_tau = 1.0 / (airframe.motor_time_constant * scales["motor_lag_scale"])
        self.wind = _per_vehicle(wind_ned, self.n, "wind_ned", (3,))
        self.wind_rows = np.ascontiguousarray(self.wind.T)
        self.inertia_rows = np.ascontiguousarray(self.inertia.T)
        self.inv_mass = 1.0 / self.mass
        self.rotor_reaction = bool(rotor_reaction)
        self.rotor_x = np.array([x for x, _ in airframe.rotor_positions], dtype=float)
        self.rotor_y = np.array([y for _, y in airframe.rotor_positions], dtype=float)
        self.spin = np.array(airframe.rotor_spin, dtype=float)

    # ------------------------------------------------------------------ states
    def hover_state(self, altitude: float = 100.0, euler=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Every vehicle at rest at ``altitude`` [m], attitude ``euler`` ((3,) or (N, 3)) [rad],
        rotors at its hover speed."""
        euler = _per_vehicle(euler, self.n, "euler", (3,))
        y = np.zeros((self.n, STATE_SIZE))
        y[:, 2] = -float(altitude)
        y[:, 6:10] = np.array([euler_to_quaternion(e) for e in euler])
        speed = np.sqrt(self.mass * self.airframe.gravity / (4.0 * self.airframe.kf))
        y[:, 13:17] = np.minimum(speed, self.airframe.rotor_speed_max)[:, None]
        return y

    def speed_setpoints(self, motors) -> np.ndarray:
        """Motor commands (N, 4) in [0, 1] -> rotor speed set-points [rad/s] (thrust-linear ESC)."""
        af = self.airframe
        u = np.clip(np.asarray(motors, dtype=float), 0.0, 1.0)
        return np.clip(af.rotor_speed_max * np.sqrt(u), af.rotor_speed_min, af.rotor_speed_max)

    def below_ground(self, y: np.ndarray) -> np.ndarray:
        """(N,) bool: the vehicle is at or below the ground plane (lost in a campaign)."""
        return y[:, 2] >= 0.0

    # ------------------------------------------------------------------ stepping
    def step(self, y: np.ndarray, motors, dt: float, torque_disturbance=None,
             force_disturbance=None) -> np.ndarray:
        """Every vehicle one RK4 step of ``dt`` [s] with its motor commands (N, 4) held.

        ``torque_disturbance`` [N m] and ``force_disturbance`` [N] (body and NED, as the scalar
        plant's) are (N, 3) or ``None``.
        """
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, not {dt!r}")
        setpoints = self.speed_setpoints(motors).T                       # (4, N)
        zeros = np.zeros((3, self.n))
        tau_d = zeros if torque_disturbance is None else np.asarray(torque_disturbance, float).T
        force_d = zeros if force_disturbance is None else np.asarray(force_disturbance, float).T
        inputs = (setpoints, tau_d, force_d)
        f = self._derivative
        x = np.ascontiguousarray(np.asarray(y, dtype=float).T)     # (17, N): rows contiguous
        k1 = f(x, inputs)
        k2 = f(x + 0.5 * dt * k1, inputs)
        k3 = f(x + 0.5 * dt * k2, inputs)
        k4 = f(x + dt * k3, inputs)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x[6:10] /= np.sqrt(np.einsum("ij,ij->j", x[6:10], x[6:10]))
        np.clip(x[13:17], self.airframe.rotor_speed_min, self.airframe.rotor_speed_max,
                out=x[13:17])
        return np.ascontiguousarray(x.T)

    def _derivative(self, x: np.ndarray, inputs) -> np.ndarray:
        """:meth:`RigidBodyQuadrotor._derivative` on states by rows (17, N): every line below
        is one numpy operation on N vehicles (the rows are contiguous, hence fast)."""
        setpoints, tau_d, force_d = inputs
        af = self.airframe
        v = x[3:6]
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        p, q, r = x[10], x[11], x[12]
        w = x[13:17]
        w_dot = (setpoints - w) * self.inv_tau
        w2 = w * w
        thrusts = af.kf * w2                                  # (4, N)
        omega_s = self.spin @ w
        jr, damping = af.rotor_inertia, af.drag_angular
        tau_x = -(self.rotor_y @ thrusts) + jr * omega_s * q + tau_d[0] - damping * p
        tau_y = (self.rotor_x @ thrusts) - jr * omega_s * p + tau_d[1] - damping * q
        tau_z = af.km * (self.spin @ w2) + tau_d[2] - damping * r
        if self.rotor_reaction:
            tau_z = tau_z + jr * (self.spin @ w_dot)
        ixx, iyy, izz = self.inertia_rows
        out = np.empty_like(x)
        out[10] = (tau_x - (izz - iyy) * q * r) / ixx
        out[11] = (tau_y - (ixx - izz) * r * p) / iyy
        out[12] = (tau_z - (iyy - ixx) * p * q) / izz
        out[6] = 0.5 * (-qx * p - qy * q - qz * r)
        out[7] = 0.5 * (qw * p + qy * r - qz * q)
        out[8] = 0.5 * (qw * q - qx * r + qz * p)
        out[9] = 0.5 * (qw * r + qx * q - qy * p)
        out[13:17] = w_dot
        out[0:3] = v
        thrust = thrusts.sum(axis=0)
        inv_mass = self.inv_mass
        drag = af.drag_linear
        out[3] = (-thrust * 2.0 * (qx * qz + qw * qy) - drag * (v[0] - self.wind_rows[0])
                  + force_d[0]) * inv_mass
        out[4] = (-thrust * 2.0 * (qy * qz - qw * qx) - drag * (v[1] - self.wind_rows[1])
                  + force_d[1]) * inv_mass
        out[5] = (-thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) - drag * (v[2] - self.wind_rows[2])
                  + force_d[2]) * inv_mass + af.gravity
        return out


def euler_of(y: np.ndarray) -> np.ndarray:
    """(N, 3) ZYX Euler angles (roll, pitch, yaw) [rad] of the packed states."""
    qw, qx, qy, qz = y[:, 6], y[:, 7], y[:, 8], y[:, 9]
    roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return np.stack([roll, pitch, yaw], axis=1)


__all__ = ["BatchedQuadrotor", "STATE_SIZE", "euler_of"]
