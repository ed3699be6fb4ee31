"""The NI law and PX4's cascade as compiled (numba) kernels, one vehicle per call.

* :func:`ni_update` -- :class:`ni_mav.control.ni.NIAttitudeController` on its scalar path
  (diagonal Gamma, zero-order hold) behind the service's zero-cancelling reference prefilter
  (:class:`ni_mav.control.prefilter.ReferencePrefilter`), paper eq. ``control_law``, with the
  optional integral of :class:`ni_mav.control.integral.AttitudeIntegral` (beyond the paper)::

      r_s    <- r_s + (1 - p)(r - r_s)          (yaw on the circle; p = exp(-z T), 0 = unshaped)
      e       = eta - r_s                       (yaw wrapped)
      tau_B   = clip(W(eta)^-T (-Kp e + v - Ki z), +-limit)
      v      <- a v + b e,  a = exp(-Gamma phi T),  b = (1 - a) / phi
      z      <- clip(z + T e, +-limit_i / Ki)   (held on an axis clipped the way e would push)

* :func:`px4_update` -- :class:`ni_mav.control.px4_cascade.Px4Cascade`: PX4's
  ``AttitudeControl`` (tilt-priority quaternion P, yaw weight, rate limits) and ``RateControl``
  (P, I with the large-error attenuation, anti-windup on the previous output's saturation, and
  clamp; D on the 2nd-order Butterworth-filtered angular acceleration; feed-forward), then
  ``torque = C @ output``.

Gains come in a float row ``cp`` and the law's memory in a float row ``cs`` (layouts below,
filled by :mod:`sitl.harness.compiled.engine` from the very controller objects the scalar
harness flies, so both fly the same gains). Pure: no I/O, no clock. They equal the scalar
classes to 1e-12 (``tests/unit/test_compiled_laws.py``).
"""

from __future__ import annotations

import math

from numba import njit

TWO_PI = 2.0 * math.pi
#: ``cp`` of the NI law: kp(3), a(3), b(3), limit(3), prefilter pole(3), prefilter on, guard,
#: ki(3), integral bound on z(3), period.
NI_KP, NI_A, NI_B, NI_LIMIT, NI_POLE, NI_PREFILTER, NI_GUARD = 0, 3, 6, 9, 12, 15, 16
NI_KI, NI_Z_LIMIT, NI_PERIOD = 17, 20, 23
NI_PARAMS = 24
#: ``cs`` of the NI law: v(3), prefilter state(3), prefilter started, integral z(3).
NI_V, NI_REF, NI_STARTED, NI_Z = 0, 3, 6, 7
NI_STATE = 10
#: ``cp`` of the cascade: attitude gain(3, yaw already divided by the weight), yaw weight,
#: rate limit(3), P(3), I(3), D(3), FF(3), integrator limit(3), output limit(3), period,
#: biquad b0 b1 b2 a1 a2, biquad on, C (3x3 row-major).
PX_GAIN, PX_YAW_WEIGHT, PX_RATE_LIMIT, PX_P, PX_I, PX_D, PX_FF = 0, 3, 4, 7, 10, 13, 16
PX_INT_LIMIT, PX_OUT_LIMIT, PX_PERIOD, PX_BIQUAD, PX_BIQUAD_ON, PX_C = 19, 22, 25, 26, 31, 32
PX_PARAMS = 41
#: ``cs`` of the cascade: integral(3), last rate(3), has last rate, biquad z(2x3),
#: saturated positive(3), saturated negative(3).
PX_INTEGRAL, PX_LAST_RATE, PX_HAS_LAST, PX_Z, PX_SAT_POS, PX_SAT_NEG = 0, 3, 6, 7, 13, 16
PX_STATE = 19
#: Work space of :func:`px4_update` [floats].
PX_SCRATCH = 40
#: PX4 RateControl: the integrator gain falls to zero at this rate error [rad/s].
I_FACTOR_RATE_ERROR = math.radians(400.0)


@njit(cache=True)
def wrap_pi(angle: float) -> float:
    """``angle`` wrapped to (-pi, pi] (:func:`ni_mav.control.angles.wrap_pi_scalar`)."""
    # math.remainder is not in numba; the float modulo is exact too, and folding (pi, 2 pi) down
    # by 2 pi is exact (Sterbenz), so this is the same IEEE remainder.
    wrapped = angle % TWO_PI
    if wrapped > math.pi:
        wrapped -= TWO_PI
    return math.pi if wrapped == -math.pi else wrapped


# --------------------------------------------------------------------------------------- NI
@njit(cache=True)
def ni_update(attitude, reference, cp, cs, torque) -> None:
    """One sample of the prefiltered NI law: ``torque`` (3,) [N m] from angles (3,) [rad]."""
    roll, pitch, yaw = attitude[0], attitude[1], attitude[2]
    r0, r1, r2 = reference[0], reference[1], reference[2]
    if cp[NI_PREFILTER] != 0.0:
        if cs[NI_STARTED] == 0.0:
            cs[NI_REF], cs[NI_REF + 1], cs[NI_REF + 2] = roll, pitch, yaw
            cs[NI_STARTED] = 1.0
        s0, s1, s2 = cs[NI_REF], cs[NI_REF + 1], cs[NI_REF + 2]
        step2 = wrap_pi(r2 - s2)
        r0 = s0 + (1.0 - cp[NI_POLE]) * (r0 - s0)
        r1 = s1 + (1.0 - cp[NI_POLE + 1]) * (r1 - s1)
        r2 = wrap_pi(s2 + (1.0 - cp[NI_POLE + 2]) * step2)
        cs[NI_REF], cs[NI_REF + 1], cs[NI_REF + 2] = r0, r1, r2
    e0, e1, e2 = roll - r0, pitch - r1, wrap_pi(yaw - r2)
    v0, v1, v2 = cs[NI_V], cs[NI_V + 1], cs[NI_V + 2]
    t0 = v0 - cp[NI_KP] * e0
    t1 = v1 - cp[NI_KP + 1] * e1
    t2 = v2 - cp[NI_KP + 2] * e2
    integral = cp[NI_KI] > 0.0 or cp[NI_KI + 1] > 0.0 or cp[NI_KI + 2] > 0.0
    if integral:
        t0 += -cp[NI_KI] * cs[NI_Z]
        t1 += -cp[NI_KI + 1] * cs[NI_Z + 1]
        t2 += -cp[NI_KI + 2] * cs[NI_Z + 2]
    guard = cp[NI_GUARD]
    pitch_w = min(max(pitch, -guard), guard)
    sr, cr = math.sin(roll), math.cos(roll)
    u = (t2 + math.sin(pitch_w) * t0) / math.cos(pitch_w)
    torque[0], torque[1], torque[2] = t0, cr * t1 + sr * u, -sr * t1 + cr * u
    for i in range(3):
        limit = cp[NI_LIMIT + i]
        saturated = torque[i] > limit or torque[i] < -limit
        if saturated:
            torque[i] = limit if torque[i] > 0.0 else -limit
        if integral:
            e = e0 if i == 0 else (e1 if i == 1 else e2)
            if cp[NI_KI + i] == 0.0:
                cs[NI_Z + i] = 0.0
            else:
                z = cs[NI_Z + i] if (saturated and e * torque[i] < 0.0) \
                    else cs[NI_Z + i] + cp[NI_PERIOD] * e
                bound = cp[NI_Z_LIMIT + i]
                cs[NI_Z + i] = min(max(z, -bound), bound)
    cs[NI_V] = cp[NI_A] * v0 + cp[NI_B] * e0
    cs[NI_V + 1] = cp[NI_A + 1] * v1 + cp[NI_B + 1] * e1
    cs[NI_V + 2] = cp[NI_A + 2] * v2 + cp[NI_B + 2] * e2


# --------------------------------------------------------------------------------- quaternions
@njit(cache=True)
def euler_to_quaternion(roll, pitch, yaw, q) -> None:
    """ZYX Euler angles [rad] -> ``q = [w, x, y, z]`` (:func:`ni_mav.control.angles`)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@njit(cache=True)
def multiply(a, b, out) -> None:
    """Hamilton product ``out = a b`` (``out`` may not alias ``a`` or ``b``)."""
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@njit(cache=True)
def conjugate_multiply(a, b, out) -> None:
    """``out = conj(a) b`` (``out`` may not alias ``a`` or ``b``)."""
    out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    out[1] = a[0] * b[1] - a[1] * b[0] - a[2] * b[3] + a[3] * b[2]
    out[2] = a[0] * b[2] + a[1] * b[3] - a[2] * b[0] - a[3] * b[1]
    out[3] = a[0] * b[3] - a[1] * b[2] + a[2] * b[1] - a[3] * b[0]


@njit(cache=True)
def normalise(q) -> None:
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= norm


@njit(cache=True)
def body_z(q, out) -> None:
    """Third column of the rotation of ``q`` (body z in NED), normalised first as
    :func:`ni_mav.control.angles.quaternion_to_rotation`."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    out[0] = 2.0 * (x * z + w * y)
    out[1] = 2.0 * (y * z - w * x)
    out[2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def shortest_rotation(src, dst, out) -> None:
    """PX4 ``Quaternion(src, dst)`` (:func:`ni_mav.control.px4_cascade.shortest_rotation`)."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
        ax, ay, az = abs(src[0]), abs(src[1]), abs(src[2])
        if ax < ay:
            axis = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            axis = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        out[0] = 0.0
        out[1] = src[1] * axis[2] - src[2] * axis[1]
        out[2] = src[2] * axis[0] - src[0] * axis[2]
        out[3] = src[0] * axis[1] - src[1] * axis[0]
    else:
        out[0] = dot + math.sqrt((src[0] * src[0] + src[1] * src[1] + src[2] * src[2])
                                 * (dst[0] * dst[0] + dst[1] * dst[1] + dst[2] * dst[2]))
        out[1], out[2], out[3] = cx, cy, cz
    normalise(out)


# --------------------------------------------------------------------------------- PX4 cascade
@njit(cache=True)
def px4_attitude(q, qd, cp, rate_setpoint, scratch) -> None:
    """PX4 ``AttitudeControl::update``: body-rate set-point [rad/s] from unit ``q`` to ``qd``
    (``scratch``: 26 floats of work space, so that nothing is allocated per sample)."""
    e_z, e_z_d = scratch[0:3], scratch[3:6]
    body_z(q, e_z)
    body_z(qd, e_z_d)
    red, tmp, q_dyaw = scratch[6:10], scratch[10:14], scratch[14:18]
    scaled, target = scratch[18:22], scratch[22:26]
    shortest_rotation(e_z, e_z_d, tmp)
    if abs(tmp[1]) > 1.0 - 1e-5 or abs(tmp[2]) > 1.0 - 1e-5:
        red[:] = qd
    else:
        multiply(tmp, q, red)
    conjugate_multiply(red, qd, q_dyaw)
    if q_dyaw[0] < 0.0:
        for i in range(4):
            q_dyaw[i] = -q_dyaw[i]
    weight = cp[PX_YAW_WEIGHT]
    w = min(max(q_dyaw[0], -1.0), 1.0)
    z = min(max(q_dyaw[3], -1.0), 1.0)
    scaled[0], scaled[1], scaled[2] = math.cos(weight * math.acos(w)), 0.0, 0.0
    scaled[3] = math.sin(weight * math.asin(z))
    multiply(red, scaled, target)
    conjugate_multiply(q, target, tmp)
    sign = -1.0 if tmp[0] < 0.0 else 1.0
    for i in range(3):
        value = 2.0 * sign * tmp[1 + i] * cp[PX_GAIN + i]
        limit = cp[PX_RATE_LIMIT + i]
        rate_setpoint[i] = min(max(value, -limit), limit)


@njit(cache=True)
def px4_rates(rate_setpoint, gyro, cp, cs, output) -> None:
    """PX4 ``RateControl::update`` (not landed): normalised torque ``output`` (3,)."""
    period = cp[PX_PERIOD]
    b0, b1, b2 = cp[PX_BIQUAD], cp[PX_BIQUAD + 1], cp[PX_BIQUAD + 2]
    a1, a2 = cp[PX_BIQUAD + 3], cp[PX_BIQUAD + 4]
    for i in range(3):
        derivative = 0.0 if cs[PX_HAS_LAST] == 0.0 else (gyro[i] - cs[PX_LAST_RATE + i]) / period
        cs[PX_LAST_RATE + i] = gyro[i]
        if cp[PX_BIQUAD_ON] != 0.0:
            accel = b0 * derivative + cs[PX_Z + i]
            cs[PX_Z + i] = b1 * derivative - a1 * accel + cs[PX_Z + 3 + i]
            cs[PX_Z + 3 + i] = b2 * derivative - a2 * accel
        else:
            accel = derivative
        error = rate_setpoint[i] - gyro[i]
        raw = (cp[PX_P + i] * error + cs[PX_INTEGRAL + i] - cp[PX_D + i] * accel
               + cp[PX_FF + i] * rate_setpoint[i])
        limit = cp[PX_OUT_LIMIT + i]
        output[i] = min(max(raw, -limit), limit)
        # updateIntegral with the previous cycle's saturation flags
        e = error
        if cs[PX_SAT_POS + i] != 0.0:
            e = min(e, 0.0)
        if cs[PX_SAT_NEG + i] != 0.0:
            e = max(e, 0.0)
        i_factor = max(0.0, 1.0 - (e / I_FACTOR_RATE_ERROR) ** 2)
        candidate = cs[PX_INTEGRAL + i] + i_factor * cp[PX_I + i] * e * period
        if math.isfinite(candidate):
            lim = cp[PX_INT_LIMIT + i]
            cs[PX_INTEGRAL + i] = min(max(candidate, -lim), lim)
        cs[PX_SAT_POS + i] = 1.0 if raw >= limit else 0.0
        cs[PX_SAT_NEG + i] = 1.0 if raw <= -limit else 0.0
    cs[PX_HAS_LAST] = 1.0


@njit(cache=True)
def px4_update(attitude, reference, gyro, cp, cs, torque, scratch) -> None:
    """The whole cascade from Euler angles [rad] and gyro [rad/s] to body ``torque`` [N m]
    (``scratch``: :data:`PX_SCRATCH` floats of work space)."""
    q, qd = scratch[0:4], scratch[4:8]
    euler_to_quaternion(attitude[0], attitude[1], attitude[2], q)
    euler_to_quaternion(reference[0], reference[1], reference[2], qd)
    normalise(q)
    normalise(qd)
    rate_setpoint, output = scratch[8:11], scratch[11:14]
    px4_attitude(q, qd, cp, rate_setpoint, scratch[14:40])
    px4_rates(rate_setpoint, gyro, cp, cs, output)
    for i in range(3):
        torque[i] = (cp[PX_C + 3 * i] * output[0] + cp[PX_C + 3 * i + 1] * output[1]
                     + cp[PX_C + 3 * i + 2] * output[2])
