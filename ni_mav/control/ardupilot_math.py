"""ArduPilot's small maths (``AP_Math``): the square-root controller and quaternion helpers.

Shared by the attitude cascade (:mod:`ni_mav.control.ardupilot_cascade`) and its input shaping
(:mod:`ni_mav.control.ardupilot_input_shaping`); pure, numpy only.
"""

from __future__ import annotations

import numpy as np

from ni_mav.control.angles import quaternion_multiply, wrap_pi


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """ArduPilot ``sqrt_controller``: P near zero, ``sqrt(2 a (|e| - a/(2 p^2)))`` beyond ``a/p^2``.

    Parameters
    ----------
    error : float
        Error (e.g. angle [rad]).
    p : float
        Linear gain [1/s].
    second_ord_lim : float
        Limit on the second derivative (e.g. angular acceleration [rad/s^2]); <= 0 disables the
        square-root section.
    dt : float
        Period [s]; the output is capped at ``|error| / dt`` so it never overshoots in one step.

    Returns
    -------
    float
        Correction rate (e.g. [rad/s]). Value and slope are continuous at ``|e| = a/p^2``.
    """
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = np.sign(error) * np.sqrt(2.0 * second_ord_lim * abs(error))
    else:
        linear_dist = second_ord_lim / p**2
        if abs(error) > linear_dist:
            rate = np.sign(error) * np.sqrt(2.0 * second_ord_lim * (abs(error) - 0.5 * linear_dist))
        else:
            rate = error * p
    if dt > 0.0:
        rate = float(np.clip(rate, -abs(error) / dt, abs(error) / dt))
    return float(rate)


def inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """ArduPilot ``inv_sqrt_controller``: the error for which ``sqrt_controller`` is ``output``."""
    if d_max > 0.0 and p == 0.0:
        return output**2 / (2.0 * d_max)
    if d_max <= 0.0:
        return output / p if p != 0.0 else 0.0
    if abs(output) < d_max / p:
        return output / p
    stopping = 0.5 * d_max / p**2 + output**2 / (2.0 * d_max)
    return float(np.copysign(stopping, output))


def quaternion_to_rotation_vector(q) -> np.ndarray:
    """ArduPilot ``Quaternion::to_axis_angle``: axis * angle [rad], angle wrapped to (-pi, pi]."""
    q = np.asarray(q, dtype=float)
    length = np.linalg.norm(q[1:])
    if length == 0.0:
        return np.zeros(3)
    return q[1:] / length * wrap_pi(2.0 * np.arctan2(length, q[0]))


def axis_angle_to_quaternion(axis, angle: float) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle`` [rad] about the unit vector ``axis``."""
    if angle == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(0.5 * angle)], np.asarray(axis, float) * np.sin(0.5 * angle)])


def rotate_by_body_rates(q, body_rates, dt: float) -> np.ndarray:
    """``q`` advanced by body rates [rad/s] for ``dt`` [s] (``q * from_axis_angle(w dt)``), unit."""
    rotation = np.asarray(body_rates, dtype=float) * dt
    angle = float(np.linalg.norm(rotation))
    if angle == 0.0:
        return np.asarray(q, dtype=float)
    result = quaternion_multiply(q, axis_angle_to_quaternion(rotation / angle, angle))
    return result / np.linalg.norm(result)
