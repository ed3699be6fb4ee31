"""The built-in rigid-body plant as a compiled (numba) kernel: one vehicle, one RK4 step.

The same equations as :class:`sitl.vehicle.dynamics.RigidBodyQuadrotor` (6-DOF rigid body,
first-order motors, rotor gyroscopic and reaction torques, linear and angular drag, steady wind,
free flight), the same fixed-step RK4, quaternion normalisation and rotor-speed clip. It is
written out because the campaign's closed loop steps it about 10^9 times: in Python each step
costs about 100 us, compiled about 0.1 us, and no library offers a quadrotor RK4 to call into.
``tests/unit/test_compiled_plant.py`` holds it to the scalar plant at 1e-9.

Two per-vehicle quantities go beyond the scalar plant, for Monte Carlo draws: a centre-of-gravity
offset (the rotor arms are measured from the true centre of gravity) and a per-motor thrust
coefficient (motor mismatch; the rotor's drag torque scales with it). At zero offset and equal
coefficients the kernel is the scalar plant.

State ``y`` (17,): ``[p(3), v(3), q(4), omega(3), w(4)]`` as :func:`sitl.vehicle.dynamics._pack`.
Per-vehicle parameters ``vp`` (:data:`VEHICLE_PARAMS` columns) and airframe constants ``ac``
(:data:`AIRFRAME_CONSTANTS`) are float arrays so that the kernel takes few arguments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Columns of the per-vehicle parameter row ``vp``.
VEHICLE_PARAMS = ("mass", "ixx", "iyy", "izz", "inv_tau", "wind_n", "wind_e", "wind_d",
                  "kf1", "kf2", "kf3", "kf4", "cg_x", "cg_y")
#: Entries of the airframe constant row ``ac``.
AIRFRAME_CONSTANTS = ("km_per_kf", "rotor_inertia", "drag_angular", "drag_linear", "gravity",
                      "rotor_speed_min", "rotor_speed_max", "rotor_reaction",
                      "x1", "x2", "x3", "x4", "y1", "y2", "y3", "y4", "s1", "s2", "s3", "s4")
STATE_SIZE = 17
(MASS, IXX, IYY, IZZ, INV_TAU, WIND_N, WIND_E, WIND_D, KF1, KF2, KF3, KF4, CG_X, CG_Y) = range(14)
(KM_PER_KF, JR, DRAG_ANGULAR, DRAG_LINEAR, GRAVITY, W_MIN, W_MAX, REACTION) = range(8)
ROTOR_X, ROTOR_Y, SPIN = 8, 12, 16


def airframe_constants(airframe, rotor_reaction: bool = True) -> np.ndarray:
    """The ``ac`` row of an :class:`ni_mav.airframe.Airframe`."""
    xs = [x for x, _ in airframe.rotor_positions]
    ys = [y for _, y in airframe.rotor_positions]
    return np.array([airframe.km / airframe.kf, airframe.rotor_inertia, airframe.drag_angular,
                     airframe.drag_linear, airframe.gravity, airframe.rotor_speed_min,
                     airframe.rotor_speed_max, 1.0 if rotor_reaction else 0.0,
                     *xs, *ys, *[float(s) for s in airframe.rotor_spin]], dtype=float)


def vehicle_params(airframe, n: int, mass_scale=1.0, inertia_scale=1.0, motor_lag_scale=1.0,
                   wind_ned=(0.0, 0.0, 0.0), motor_thrust_scale=1.0, cg_offset=(0.0, 0.0)) -> np.ndarray:
    """(N, 14) ``vp`` rows: the airframe with per-vehicle factors (scalars or arrays of N, or
    (N, 3) wind, (4,) or (N, 4) motor thrust scales, (2,) or (N, 2) centre-of-gravity offsets
    [m])."""
    vp = np.empty((n, len(VEHICLE_PARAMS)))
    vp[:, MASS] = airframe.mass * np.broadcast_to(mass_scale, (n,))
    vp[:, IXX:IZZ + 1] = np.asarray(airframe.inertia, float)[None, :] * \
        np.broadcast_to(inertia_scale, (n,))[:, None]
    vp[:, INV_TAU] = 1.0 / (airframe.motor_time_constant * np.broadcast_to(motor_lag_scale, (n,)))
    vp[:, WIND_N:WIND_D + 1] = np.broadcast_to(np.asarray(wind_ned, float), (n, 3))
    vp[:, KF1:KF4 + 1] = airframe.kf * np.broadcast_to(np.asarray(motor_thrust_scale, float), (n, 4))
    vp[:, CG_X:CG_Y + 1] = np.broadcast_to(np.asarray(cg_offset, float), (n, 2))
    if not np.all(np.isfinite(vp)) or np.any(vp[:, [MASS, IXX, IYY, IZZ, INV_TAU, KF1, KF2, KF3, KF4]] <= 0):
        raise ValueError("vehicle parameters must be finite, and mass, inertia, motor lag and "
                         "thrust coefficients positive")
    return vp


@njit(cache=True)
def hover_speed(vp: np.ndarray, ac: np.ndarray) -> float:
    """Rotor speed [rad/s] at which the four rotors carry the vehicle (mean coefficient)."""
    kf = 0.25 * (vp[KF1] + vp[KF2] + vp[KF3] + vp[KF4])
    return min(math.sqrt(vp[MASS] * ac[GRAVITY] / (4.0 * kf)), ac[W_MAX])


@njit(cache=True)
def speed_setpoint(motor: float, ac: np.ndarray) -> float:
    """Motor command in [0, 1] -> rotor speed set-point [rad/s] (thrust-linear ESC)."""
    u = min(1.0, max(0.0, motor))
    return min(ac[W_MAX], max(ac[W_MIN], ac[W_MAX] * math.sqrt(u)))


@njit(cache=True, inline="always")
def derivative(y, c, tau_d, vp, ac):
    """``dy/dt`` (a 17-tuple) of the state tuple ``y`` under rotor-speed set-points ``c`` (4,)
    [rad/s] and body torque ``tau_d`` (3,) [N m]. Tuples, not arrays: they stay in registers."""
    vn, ve, vd = y[3], y[4], y[5]
    qw, qx, qy, qz = y[6], y[7], y[8], y[9]
    p, q, r = y[10], y[11], y[12]
    w1, w2, w3, w4 = y[13], y[14], y[15], y[16]
    inv_tau = vp[INV_TAU]
    wd1, wd2 = (c[0] - w1) * inv_tau, (c[1] - w2) * inv_tau
    wd3, wd4 = (c[2] - w3) * inv_tau, (c[3] - w4) * inv_tau
    f1, f2 = vp[KF1] * w1 * w1, vp[KF2] * w2 * w2
    f3, f4 = vp[KF3] * w3 * w3, vp[KF4] * w4 * w4
    s1, s2, s3, s4 = ac[SPIN], ac[SPIN + 1], ac[SPIN + 2], ac[SPIN + 3]
    cg_x, cg_y = vp[CG_X], vp[CG_Y]
    jr = ac[JR]
    damping = ac[DRAG_ANGULAR]
    omega_s = s1 * w1 + s2 * w2 + s3 * w3 + s4 * w4
    roll_arm = ((ac[ROTOR_Y] - cg_y) * f1 + (ac[ROTOR_Y + 1] - cg_y) * f2
                + (ac[ROTOR_Y + 2] - cg_y) * f3 + (ac[ROTOR_Y + 3] - cg_y) * f4)
    pitch_arm = ((ac[ROTOR_X] - cg_x) * f1 + (ac[ROTOR_X + 1] - cg_x) * f2
                 + (ac[ROTOR_X + 2] - cg_x) * f3 + (ac[ROTOR_X + 3] - cg_x) * f4)
    tau_x = -roll_arm + jr * omega_s * q + tau_d[0] - damping * p
    tau_y = pitch_arm - jr * omega_s * p + tau_d[1] - damping * q
    tau_z = ac[KM_PER_KF] * (s1 * f1 + s2 * f2 + s3 * f3 + s4 * f4) + tau_d[2] - damping * r
    if ac[REACTION] != 0.0:
        tau_z += jr * (s1 * wd1 + s2 * wd2 + s3 * wd3 + s4 * wd4)
    ixx, iyy, izz = vp[IXX], vp[IYY], vp[IZZ]
    thrust = f1 + f2 + f3 + f4
    m = vp[MASS]
    drag = ac[DRAG_LINEAR]
    return (vn, ve, vd,
            (-thrust * 2.0 * (qx * qz + qw * qy) - drag * (vn - vp[WIND_N])) / m,
            (-thrust * 2.0 * (qy * qz - qw * qx) - drag * (ve - vp[WIND_E])) / m,
            (-thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) - drag * (vd - vp[WIND_D])) / m
            + ac[GRAVITY],
            0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
            (tau_x - (izz - iyy) * q * r) / ixx, (tau_y - (ixx - izz) * r * p) / iyy,
            (tau_z - (iyy - ixx) * p * q) / izz,
            wd1, wd2, wd3, wd4)


@njit(cache=True, inline="always")
def _shifted(y, h, k):
    """``y + h k`` on 17-tuples."""
    return (y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3], y[4] + h * k[4], y[5] + h * k[5], y[6] + h * k[6], y[7] + h * k[7], y[8] + h * k[8], y[9] + h * k[9], y[10] + h * k[10], y[11] + h * k[11], y[12] + h * k[12], y[13] + h * k[13], y[14] + h * k[14], y[15] + h * k[15], y[16] + h * k[16])


@njit(cache=True)
def rk4_step(y, c, tau_d, dt, vp, ac) -> None:
    """Advance the state array ``y`` (17,) in place by one RK4 step of ``dt`` [s], then
    normalise the quaternion and clip the rotor speeds."""
    y0 = (y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9], y[10], y[11], y[12], y[13], y[14], y[15], y[16])
    k1 = derivative(y0, c, tau_d, vp, ac)
    k2 = derivative(_shifted(y0, 0.5 * dt, k1), c, tau_d, vp, ac)
    k3 = derivative(_shifted(y0, 0.5 * dt, k2), c, tau_d, vp, ac)
    k4 = derivative(_shifted(y0, dt, k3), c, tau_d, vp, ac)
    h6 = dt / 6.0
    y[0] = y0[0] + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    y[1] = y0[1] + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    y[2] = y0[2] + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    y[3] = y0[3] + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    y[4] = y0[4] + h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
    y[5] = y0[5] + h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
    y[6] = y0[6] + h6 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
    y[7] = y0[7] + h6 * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7])
    y[8] = y0[8] + h6 * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8])
    y[9] = y0[9] + h6 * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9])
    y[10] = y0[10] + h6 * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10])
    y[11] = y0[11] + h6 * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11])
    y[12] = y0[12] + h6 * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12])
    y[13] = y0[13] + h6 * (k1[13] + 2.0 * k2[13] + 2.0 * k3[13] + k4[13])
    y[14] = y0[14] + h6 * (k1[14] + 2.0 * k2[14] + 2.0 * k3[14] + k4[14])
    y[15] = y0[15] + h6 * (k1[15] + 2.0 * k2[15] + 2.0 * k3[15] + k4[15])
    y[16] = y0[16] + h6 * (k1[16] + 2.0 * k2[16] + 2.0 * k3[16] + k4[16])
    norm = math.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
    for i in range(6, 10):
        y[i] /= norm
    for i in range(13, 17):
        y[i] = min(ac[W_MAX], max(ac[W_MIN], y[i]))


@njit(cache=True)
def step_many(y, motors, tau_d, dt, vp, ac, steps) -> None:
    """``steps`` RK4 steps of every vehicle ``y`` (N, 17) with motors (N, 4) and torques (N, 3)
    held: the plant alone (its tests and ``ni-mav bench sim``)."""
    c = np.empty(4)
    for j in range(y.shape[0]):
        for i in range(4):
            c[i] = speed_setpoint(motors[j, i], ac)
        for _ in range(steps):
            rk4_step(y[j], c, tau_d[j], dt, vp[j], ac)
