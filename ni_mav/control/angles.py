"""Attitude kinematics shared by the controllers and the SITL.

Euler angles are ZYX intrinsic (yaw psi, then pitch theta, then roll phi), as MAVLink ``ATTITUDE``
gives them; quaternions are ``[w, x, y, z]`` (Hamilton, body-to-world), as in MAVLink.
All angles in radians.
"""

from __future__ import annotations

import math

import numpy as np

#: Largest |pitch| [rad] used when inverting the Euler-rate map; W(eta) is singular at +-90 deg.
PITCH_SINGULARITY_GUARD = np.deg2rad(85.0)


def wrap_pi(angle):
    """Wrap an angle (or array of angles) to (-pi, pi] [rad]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return wrapped if np.ndim(wrapped) else float(wrapped)


def wrap_pi_scalar(angle: float) -> float:
    """:func:`wrap_pi` for one float, without numpy (the per-sample paths): (-pi, pi] [rad]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def attitude_error(attitude, reference) -> np.ndarray:
    """Error ``e = eta - eta_ref`` with the yaw component wrapped to (-pi, pi] [rad].

    Roll and pitch are not wrapped: ``ATTITUDE`` keeps them in (-pi, pi] and (-pi/2, pi/2], and a
    roll error beyond pi is a failsafe matter, not something to wrap away.
    """
    error = np.asarray(attitude, dtype=float) - np.asarray(reference, dtype=float)
    error[2] = wrap_pi(error[2])
    return error


def euler_rate_matrix(euler) -> np.ndarray:
    """W(eta): body rates from Euler-angle rates, ``omega = W(eta) eta_dot``.

    Parameters
    ----------
    euler : array_like, shape (3,)
        (roll, pitch, yaw) [rad].

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    roll, pitch, _ = euler
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    return np.array([
        [1.0, 0.0, -sp],
        [0.0, cr, sr * cp],
        [0.0, -sr, cr * cp],
    ])


def euler_torque_to_body(euler, torque_euler) -> np.ndarray:
    """Map generalised Euler-coordinate torques to body torques, ``tau_B = W(eta)^-T tau_eta``.

    The Euler-Lagrange model of the paper (Section 3.2) has ``J(eta) = W^T I W``; the power
    ``eta_dot^T tau_eta = omega^T tau_B`` then fixes ``tau_B = W^-T tau_eta``. Pitch is limited to
    +-85 deg inside W so the map stays finite near the singularity.
    """
    roll, pitch, yaw = euler
    pitch = float(np.clip(pitch, -PITCH_SINGULARITY_GUARD, PITCH_SINGULARITY_GUARD))
    w = euler_rate_matrix((roll, pitch, yaw))
    return np.linalg.solve(w.T, np.asarray(torque_euler, dtype=float))


def euler_to_quaternion(euler) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) [rad] -> unit quaternion ``[w, x, y, z]``."""
    roll, pitch, yaw = (0.5 * np.asarray(euler, dtype=float))
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def quaternion_to_euler(q) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` -> ZYX Euler angles (roll, pitch, yaw) [rad]."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def quaternion_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``[w, x, y, z]``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quaternion_conjugate(q) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion) ``[w, -x, -y, -z]``."""
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quaternion_to_rotation(q) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` -> rotation matrix R (body to world)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def tilt_angle(euler) -> float:
    """Angle between body z and world z [rad], from roll and pitch."""
    roll, pitch = euler[0], euler[1]
    return float(np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0)))
