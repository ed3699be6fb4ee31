"""The offline closed loop of :mod:`sitl.harness.harness`, compiled (numba), for N vehicles.

Each vehicle is flown alone from start to end (the vehicle loop is the outer one, so that its
state stays in registers), with the actuator path of the scalar harness. Per controller sample
``k`` (``t = k T``)::

    estimate  = Euler(q of the true state `latency` physics steps ago) + bias + noise
    reference = the step (``step_at``, ``step``) through the law's own prefilter
    torque    = NI law (attitude only)  |  PX4 cascade (attitude + gyro: truth + bias + noise,
                                           stuck or dead from ``gyro_fault_at``)
    controls  = clip(C^-1 torque, -1, 1),  thrust = hover / (cos roll cos pitch), capped at 60 deg
    applied   = the controls of the previous sample (one sample of compute delay, as the service)
    motors    = PX4's mixer on ``applied`` (roll/pitch first, then collective, yaw headroom)
    n_sub RK4 steps with the disturbance torque: a step (``dist_on``..``dist_off``) plus a
    1-cosine gust pulse (``gust_at``, ``gust_s``, peak ``gust``)

A vehicle whose tilt passes 80 deg, whose rates pass 30 rad/s or whose state turns non-finite
stops there (``diverged_at``), as the scalar harness stops a run. With no noise, bias or
latency one vehicle equals :func:`sitl.harness.harness.run_closed_loop` to 1e-9
(``tests/unit/test_compiled_loop.py``).

Noise is drawn from numpy's generator inside the kernel, seeded per vehicle: the attitude
noise from ``seed``, the gyro noise from ``seed + GYRO_STREAM``, so that every controller flown
with one seed sees the same attitude noise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl.harness.compiled.laws import (NI_STATE, PX_SCRATCH, PX_STATE, euler_to_quaternion,
                                        ni_update, px4_update)
from sitl.harness.compiled.plant import STATE_SIZE, hover_speed, rk4_step, speed_setpoint

#: Columns of the per-vehicle scenario row ``sc``.
SCENARIO_COLUMNS = ("step_at", "step_roll", "step_pitch", "step_yaw",
                    "dist_on", "dist_off", "dist_x", "dist_y", "dist_z",
                    "gust_at", "gust_s", "gust_x", "gust_y", "gust_z",
                    "gyro_fault", "gyro_fault_at",
                    "att_noise_roll", "att_noise_pitch", "att_noise_yaw",
                    "att_bias_roll", "att_bias_pitch", "att_bias_yaw", "latency_steps",
                    "gyro_noise_x", "gyro_noise_y", "gyro_noise_z",
                    "gyro_bias_x", "gyro_bias_y", "gyro_bias_z")
(STEP_AT, STEP, DIST_ON, DIST_OFF, DIST, GUST_AT, GUST_S, GUST, GYRO_FAULT, GYRO_FAULT_AT,
 ATT_NOISE, ATT_BIAS, LATENCY, GYRO_NOISE, GYRO_BIAS) = (0, 1, 4, 5, 6, 9, 10, 11, 14, 15, 16, 19,
                                                        22, 23, 26)
#: Gyro faults (``gyro_fault``): none, stuck (holds the last reading), dead (reads zero).
GYRO_NONE, GYRO_STUCK, GYRO_DEAD = 0, 1, 2
#: Controller kinds.
NI, PX4 = 0, 1
#: Offset of the gyro noise seed from the run's seed.
GYRO_STREAM = 1_000_003
#: Nominal-airframe row ``nominal``: C^-1 (9), C (9), torque per motor (3x4, 12), mixer (4x4,
#: 16), hover throttle, cos of the largest compensated tilt, path torque limit (3), altitude.
N_CINV, N_C, N_EFF, N_MIX, N_HOVER, N_MIN_COS, N_LIMIT, N_ALTITUDE = 0, 9, 18, 30, 46, 47, 48, 51
NOMINAL_SIZE = 52
DIVERGENCE_COS_TILT = math.cos(math.radians(80.0))
DIVERGENCE_RATE = 30.0


@njit(cache=True)
def mix(table, controls, motors, scratch) -> None:
    """:meth:`ni_mav.mixer.Mixer.motor_commands`: (roll, pitch, yaw, thrust) -> motors in [0, 1].
    ``table`` is the nominal row from :data:`N_MIX` (4x4 row-major); ``scratch``: 8 floats."""
    rp = scratch[0:4]
    for i in range(4):
        rp[i] = table[N_MIX + 4 * i] * controls[0] + table[N_MIX + 4 * i + 1] * controls[1]
    spread = rp.max() - rp.min()
    if spread > 1.0:
        for i in range(4):
            rp[i] /= spread
    base = scratch[4:8]
    for i in range(4):
        base[i] = table[N_MIX + 4 * i + 3] * controls[3] + rp[i]
    high = base.max()
    if high > 1.0:
        for i in range(4):
            base[i] -= high - 1.0
    low = base.min()
    if low < 0.0:
        for i in range(4):
            base[i] += 0.0 - low
    scale = 1.0
    for i in range(4):
        base[i] = min(max(base[i], 0.0), 1.0)
        d = table[N_MIX + 4 * i + 2] * controls[2]
        if d > 0:
            scale = min(scale, (1.0 - base[i]) / d)
        elif d < 0:
            scale = min(scale, (0.0 - base[i]) / d)
    scale = max(0.0, scale)
    for i in range(4):
        motors[i] = min(max(base[i] + table[N_MIX + 4 * i + 2] * controls[2] * scale, 0.0), 1.0)


@njit(cache=True)
def quaternion_euler(q, out) -> None:
    """Unit-normalised ``q`` -> ZYX (roll, pitch, yaw) [rad] (:func:`quaternion_to_euler`)."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    out[1] = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def collective(nominal, estimate) -> float:
    tilt_cos = max(math.cos(estimate[0]) * math.cos(estimate[1]), nominal[N_MIN_COS])
    return min(max(nominal[N_HOVER] / tilt_cos, 0.0), 1.0)


@njit(cache=True)
def disturbance(sc, t, out) -> None:
    """Body torque [N m] at ``t``: the step plus the 1-cosine gust."""
    on = sc[DIST_ON] <= t < sc[DIST_OFF]
    gust = 0.0
    if sc[GUST_S] > 0.0 and sc[GUST_AT] <= t < sc[GUST_AT] + sc[GUST_S]:
        gust = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - sc[GUST_AT]) / sc[GUST_S]))
    for i in range(3):
        out[i] = (sc[DIST + i] if on else 0.0) + gust * sc[GUST + i]


@njit(cache=True)
def fly(kind, vp, ac, cp, nominal, sc, seeds, initial_euler, rate_hz, n_sub, samples,
        attitude_out, saturated_out, diverged_at) -> None:
    """Fly every vehicle (rows of ``vp``, ``cp``, ``sc``, ``seeds``) for ``samples`` samples.

    Writes the true attitude at each sample [rad] (``attitude_out`` (N, K, 3); NaN after a
    divergence), whether the command saturated on any axis (``saturated_out`` (N, K)) and when
    the vehicle diverged [s] (``diverged_at`` (N,), NaN: never).
    """
    dt = 1.0 / (rate_hz * n_sub)
    state_size = NI_STATE if kind == NI else PX_STATE
    for j in range(vp.shape[0]):
        fly_one(kind, vp[j], ac, cp[j], np.zeros(state_size), nominal, sc[j], seeds[j],
                initial_euler, rate_hz, n_sub, samples, dt, attitude_out[j], saturated_out[j],
                diverged_at[j:j + 1])


@njit(cache=True)
def fly_one(kind, vp, ac, cp, cs, nominal, sc, seed, initial_euler, rate_hz, n_sub, samples, dt,
            attitude_out, saturated_out, diverged_at) -> None:
    y = np.zeros(STATE_SIZE)
    y[2] = -nominal[N_ALTITUDE]
    q = np.empty(4)
    euler_to_quaternion(initial_euler[0], initial_euler[1], initial_euler[2], q)
    y[6:10] = q
    w0 = hover_speed(vp, ac)
    y[13:17] = w0
    latency = int(sc[LATENCY])
    history = np.empty((latency + 1, 4))            # ring of the true quaternion per step
    for i in range(latency + 1):
        history[i] = y[6:10]
    head = 0
    np.random.seed(seed)
    noise = np.zeros((samples, 3))
    for i in range(3):
        if sc[ATT_NOISE + i] > 0.0:
            for k in range(samples):
                noise[k, i] = sc[ATT_NOISE + i] * np.random.standard_normal()
    np.random.seed(seed + GYRO_STREAM)
    estimate, reference, torque, gyro, stuck = (np.empty(3), np.empty(3), np.empty(3),
                                                np.empty(3), np.zeros(3))
    has_reading = False
    controls, applied, motors, c, tau_d = np.empty(4), np.zeros(4), np.empty(4), np.empty(4), \
        np.empty(3)
    truth = np.empty(3)
    scratch = np.empty(PX_SCRATCH)
    applied[3] = collective(nominal, initial_euler)
    diverged_at[0] = np.nan
    for k in range(samples):
        t = k / rate_hz
        # --- the attitude source: the truth `latency` steps ago, + bias + noise
        quaternion_euler(history[(head + 1) % (latency + 1)] if latency > 0 else y[6:10], estimate)
        for i in range(3):
            estimate[i] += sc[ATT_BIAS + i] + noise[k, i]
        estimate[0] = wrap_angle(estimate[0])
        estimate[1] = min(max(estimate[1], -0.5 * math.pi), 0.5 * math.pi)
        estimate[2] = wrap_angle(estimate[2])
        for i in range(3):
            reference[i] = sc[STEP + i] if t >= sc[STEP_AT] else 0.0
        if kind == NI:
            ni_update(estimate, reference, cp, cs, torque)
        else:
            has_reading = read_gyro(y, sc, t, gyro, stuck, has_reading)
            px4_update(estimate, reference, gyro, cp, cs, torque, scratch)
        # --- encode (C^-1, clip, collective), one sample of compute delay, mix
        for i in range(3):
            value = (nominal[N_CINV + 3 * i] * torque[0] + nominal[N_CINV + 3 * i + 1] * torque[1]
                     + nominal[N_CINV + 3 * i + 2] * torque[2])
            controls[i] = min(max(value, -1.0), 1.0)
        controls[3] = collective(nominal, estimate)
        mix(nominal, applied, motors, scratch)
        saturated_out[k] = saturated(nominal, applied, motors, torque)
        quaternion_euler(y[6:10], truth)
        for i in range(3):
            attitude_out[k, i] = truth[i]
        applied[:] = controls
        for i in range(4):
            c[i] = speed_setpoint(motors[i], ac)
        for sub in range(n_sub):
            disturbance(sc, t + sub * dt, tau_d)
            rk4_step(y, c, tau_d, dt, vp, ac)
            if latency > 0:
                head = (head + 1) % (latency + 1)
                history[head] = y[6:10]
        if lost(y):
            diverged_at[0] = t + 1.0 / rate_hz
            for kk in range(k + 1, samples):
                saturated_out[kk] = 0
                for i in range(3):
                    attitude_out[kk, i] = np.nan
            return


@njit(cache=True)
def wrap_angle(angle: float) -> float:
    """Wrap to (-pi, pi] as :func:`ni_mav.control.angles.wrap_pi` (numpy's ``mod``)."""
    wrapped = (angle + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if wrapped == -math.pi else wrapped


@njit(cache=True)
def read_gyro(y, sc, t, gyro, stuck, has_reading) -> bool:
    """The gyro model of :class:`sitl.vehicle.sensors.GyroSensor` into ``gyro``: truth + bias +
    noise; ``stuck`` holds the last reading before the onset (the first after it if there was
    none), ``dead`` reads zero. Returns whether a reading has been taken."""
    fault = sc[GYRO_FAULT] if t >= sc[GYRO_FAULT_AT] else GYRO_NONE
    if fault == GYRO_DEAD:
        gyro[:] = 0.0
        return has_reading
    if fault == GYRO_STUCK and has_reading:
        gyro[:] = stuck
        return True
    for i in range(3):
        noise = sc[GYRO_NOISE + i] * np.random.standard_normal() if sc[GYRO_NOISE + i] > 0 else 0.0
        gyro[i] = y[10 + i] + sc[GYRO_BIAS + i] + noise
    stuck[:] = gyro
    return True


@njit(cache=True)
def saturated(nominal, controls, motors, torque) -> np.uint8:
    """Any axis saturated: the mixer could not realise it, a control hit +-1, or the commanded
    torque hit the path's limit (the scalar harness's ``saturated``)."""
    for i in range(3):
        requested = (nominal[N_C + 3 * i] * controls[0] + nominal[N_C + 3 * i + 1] * controls[1]
                     + nominal[N_C + 3 * i + 2] * controls[2])
        realised = 0.0
        for m in range(4):
            realised += nominal[N_EFF + 4 * i + m] * motors[m]
        scale = nominal[N_C + 4 * i]
        limit = nominal[N_LIMIT + i] * (1.0 - 1e-9)
        if abs(realised - requested) > 1e-6 * scale or abs(controls[i]) >= 1.0 \
                or abs(torque[i]) >= limit:
            return np.uint8(1)
    return np.uint8(0)


@njit(cache=True)
def lost(y) -> bool:
    for i in range(STATE_SIZE):
        if not math.isfinite(y[i]):
            return True
    cos_tilt = 1.0 - 2.0 * (y[7] * y[7] + y[8] * y[8])
    fastest = max(abs(y[10]), abs(y[11]), abs(y[12]))
    return cos_tilt < DIVERGENCE_COS_TILT or fastest > DIVERGENCE_RATE
