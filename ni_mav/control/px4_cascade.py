"""A PX4-style attitude cascade: ``mc_att_control`` (quaternion P) + ``mc_rate_control`` (rate PID).

A faithful re-implementation of the maths of PX4's ``AttitudeControl.cpp`` and ``RateControl.cpp``
(``src/modules/mc_att_control/AttitudeControl``, ``src/lib/rate_control``) with PX4's default
parameters, so that the NI law can be compared with the controller most PX4 vehicles fly today.

* :class:`AttitudeControl` -- attitude error -> body-rate set-point [rad/s]. Reduced attitude
  first (tilt priority), the yaw error weighted by ``MC_YAW_WEIGHT``, then
  ``rate_sp = 2 sign(qe_w) qe_xyz * P`` per axis, clipped at ``MC_*RATE_MAX``.
* :class:`RateControl` -- body-rate error -> normalised torque (``controls[0..2]``, -1..1): P on the
  error, I with PX4's large-error attenuation and clamp, D on the *measured* angular acceleration
  (not on the error), and anti-windup that stops integrating towards a saturated output.
* :class:`Px4Cascade` -- both stages behind the common baseline interface
  (:mod:`ni_mav.control.baselines`); the rate stage can also run alone
  (:meth:`Px4Cascade.update_rates`), as PX4 does for body-rate set-points.

What is deliberately left out: the attitude reference model / feed-forward added to PX4 in 2025
(``MC_REF_FF``; with it off PX4 is exactly the legacy controller modelled here) and thrust
handling. The rate gain ``MC_*RATE_K`` and feed-forward ``MC_*RATE_FF`` (defaults 1 and 0) are
in. Gyro low-pass filtering (``IMU_GYRO_CUTOFF``) belongs to the sensor model, not here. This module uses the gyro: it is a
baseline, never part of the NI path.
"""

from __future__ import annotations

import math

import numpy as np

from ni_mav.airframe import as_control_effectiveness
from ni_mav.control.angles import (
    euler_to_quaternion,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_rotation,
)

#: PX4 v1.13-v1.15 defaults (src/modules/mc_att_control/mc_att_control_params.c:
#: PARAM_DEFINE_FLOAT(MC_ROLL_P, 6.5f), MC_PITCH_P 6.5, MC_YAW_P 2.8) [1/s]. Later PX4 lowered
#: roll and pitch to 4.0; 6.5 is what the PX4 versions users fly (and the SITL emulates) ship.
PX4_ATTITUDE_P = (6.5, 6.5, 2.8)
#: MC_YAW_WEIGHT: share of the yaw error kept in the full attitude command.
PX4_YAW_WEIGHT = 0.4
#: MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [deg/s].
PX4_RATE_MAX_DPS = (220.0, 220.0, 200.0)
#: MC_ROLLRATE_P/I/D, MC_PITCHRATE_P/I/D, MC_YAWRATE_P/I/D (normalised torque per rad/s, ...).
PX4_RATE_P = (0.15, 0.15, 0.2)
PX4_RATE_I = (0.2, 0.2, 0.1)
PX4_RATE_D = (0.003, 0.003, 0.0)
#: MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM (normalised torque).
PX4_INTEGRATOR_LIMIT = (0.3, 0.3, 0.3)
#: IMU_DGYRO_CUTOFF: low-pass cut-off of the angular acceleration used by the D term [Hz].
PX4_DGYRO_CUTOFF_HZ = 30.0
#: Rate error at which the integrator gain has fallen to zero (RateControl.cpp) [rad/s].
I_FACTOR_RATE_ERROR = np.deg2rad(400.0)


def as_vector3(values, name: str, positive: bool = False) -> np.ndarray:
    """One or three finite non-negative (or positive) values as a float array of shape (3,)."""
    values = np.array(values, dtype=float)
    values = np.full(3, float(values)) if values.ndim == 0 else values
    bad = values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values < 0)
    if bad or (positive and np.any(values <= 0)):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be one or 3 finite {kind} values, got {values.tolist()}")
    return values


def canonical(q) -> np.ndarray:
    """The representative of ``+-q`` with ``w >= 0`` (PX4 ``Quaternion::canonical``)."""
    q = np.asarray(q, dtype=float)
    return -q if q[0] < 0.0 else q.copy()


def shortest_rotation(src, dst) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` of the shortest rotation taking vector ``src`` to ``dst``.

    PX4 ``Quaternion(const Vector3 &src, const Vector3 &dst)``, including its choice of axis for
    opposite vectors.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    cross = np.cross(src, dst)
    dot = float(src @ dst)
    if np.linalg.norm(cross) < 1e-5 and dot < 0.0:
        axis = np.abs(src)
        if axis[0] < axis[1]:
            axis = np.array([1.0, 0.0, 0.0]) if axis[0] < axis[2] else np.array([0.0, 0.0, 1.0])
        else:
            axis = np.array([0.0, 1.0, 0.0]) if axis[1] < axis[2] else np.array([0.0, 0.0, 1.0])
        q = np.concatenate([[0.0], np.cross(src, axis)])
    else:
        q = np.concatenate([[dot + np.sqrt((src @ src) * (dst @ dst))], cross])
    return q / np.linalg.norm(q)


class AttitudeControl:
    """PX4 ``AttitudeControl``: quaternion attitude P controller with tilt priority.

    Parameters
    ----------
    proportional_gain : array_like, shape (3,)
        ``MC_ROLL_P, MC_PITCH_P, MC_YAW_P`` [1/s].
    yaw_weight : float
        ``MC_YAW_WEIGHT`` in [0, 1]: the share of the yaw error that the full-attitude step keeps.
        As in PX4 the yaw gain is divided by it, so that small yaw errors still see ``MC_YAW_P``.
    rate_limit : array_like, shape (3,)
        ``MC_*RATE_MAX`` [rad/s].
    """

    def __init__(self, proportional_gain=PX4_ATTITUDE_P, yaw_weight: float = PX4_YAW_WEIGHT,
                 rate_limit=np.deg2rad(PX4_RATE_MAX_DPS)) -> None:
        self.proportional_gain = as_vector3(proportional_gain, "proportional_gain")
        if not (np.isfinite(yaw_weight) and 0.0 <= yaw_weight <= 1.0):
            raise ValueError(f"yaw_weight must be in [0, 1], got {yaw_weight}")
        self.yaw_weight = float(yaw_weight)
        self.rate_limit = as_vector3(rate_limit, "rate_limit", positive=True)
        self._gain = self.proportional_gain.copy()
        if self.yaw_weight > 1e-4:
            self._gain[2] /= self.yaw_weight

    def update(self, q, q_setpoint) -> np.ndarray:
        """Body-rate set-point [rad/s] that turns attitude ``q`` towards ``q_setpoint``.

        Parameters
        ----------
        q, q_setpoint : array_like, shape (4,)
            Current and desired attitude, unit quaternions ``[w, x, y, z]`` (body to NED).
        """
        q = np.asarray(q, dtype=float) / np.linalg.norm(q)
        qd = np.asarray(q_setpoint, dtype=float) / np.linalg.norm(q_setpoint)
        qd = self._yaw_weighted_setpoint(q, qd)
        qe = quaternion_multiply(quaternion_conjugate(q), qd)
        error = 2.0 * canonical(qe)[1:]
        rate_setpoint = error * self._gain
        return np.clip(rate_setpoint, -self.rate_limit, self.rate_limit)

    def _yaw_weighted_setpoint(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``qd_red * (delta yaw scaled by yaw_weight)``: PX4's reduced-attitude construction."""
        e_z = quaternion_to_rotation(q)[:, 2]
        e_z_d = quaternion_to_rotation(qd)[:, 2]
        qd_red = shortest_rotation(e_z, e_z_d)
        if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
            # Thrust exactly reversed: full attitude control gives the right answer anyway.
            qd_red = qd
        else:
            qd_red = quaternion_multiply(qd_red, q)
        q_dyaw = canonical(quaternion_multiply(quaternion_conjugate(qd_red), qd))
        w = np.clip(q_dyaw[0], -1.0, 1.0)
        z = np.clip(q_dyaw[3], -1.0, 1.0)
        scaled = np.array([np.cos(self.yaw_weight * np.arccos(w)), 0.0, 0.0,
                           np.sin(self.yaw_weight * np.arcsin(z))])
        return quaternion_multiply(qd_red, scaled)


class RateControl:
    """PX4 ``RateControl``: body-rate PID on normalised torque, sampled at ``rate_hz``.

    ``torque = P (rate_sp - rate) + I - D * angular_acceleration`` per axis, clipped to
    ``+-output_limit``. The angular acceleration is the backward difference of the measured rate,
    low-passed by a 2nd-order Butterworth at ``dgyro_cutoff_hz`` (PX4 ``IMU_DGYRO_CUTOFF``).

    Parameters
    ----------
    rate_hz : float
        Update rate [Hz]; ``update`` is called once per period ``1/rate_hz``.
    gain_p, gain_i, gain_d : array_like, shape (3,)
        ``MC_*RATE_P`` [1/(rad/s)], ``MC_*RATE_I`` [1/rad], ``MC_*RATE_D`` [1/(rad/s^2)].
    integrator_limit : array_like, shape (3,)
        ``MC_*_INT_LIM``: clamp of the integral term (normalised torque).
    output_limit : array_like, shape (3,)
        Normalised torque the actuators can deliver (1.0 = the allocator's range). An output at
        this limit sets the saturation flag of its direction, like PX4's allocator does.
    dgyro_cutoff_hz : float or None
        Cut-off of the D-term low-pass [Hz]; ``None`` (or at/above Nyquist) uses the raw difference.
    gain_ff : array_like, shape (3,)
        ``MC_*RATE_FF``: rate feed-forward, ``+ FF rate_sp`` (default 0, as PX4).

    Notes
    -----
    Anti-windup follows ``RateControl::updateIntegral``: with the positive (negative) saturation
    flag set the integrator only moves down (up); the gain is attenuated by
    ``max(0, 1 - (e / 400 deg/s)^2)``; the result is clamped at ``integrator_limit``. As in PX4 the
    flags are those of the previous cycle's output (PX4 gets them from the allocator; here they
    come from this stage's own clip at ``output_limit``), OR-ed with any flags the caller's
    allocator reports through :meth:`set_saturation_status`.
    """

    def __init__(self, rate_hz: float, gain_p=PX4_RATE_P, gain_i=PX4_RATE_I, gain_d=PX4_RATE_D,
                 integrator_limit=PX4_INTEGRATOR_LIMIT, output_limit=1.0,
                 dgyro_cutoff_hz: float | None = PX4_DGYRO_CUTOFF_HZ, gain_ff=0.0) -> None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.gain_p = as_vector3(gain_p, "gain_p")
        self.gain_i = as_vector3(gain_i, "gain_i")
        self.gain_d = as_vector3(gain_d, "gain_d")
        self.gain_ff = as_vector3(gain_ff, "gain_ff")
        self.integrator_limit = as_vector3(integrator_limit, "integrator_limit")
        self.output_limit = as_vector3(output_limit, "output_limit", positive=True)
        self._accel_filter = Biquad.lowpass(dgyro_cutoff_hz, self.rate_hz)
        self._external_positive = np.zeros(3, dtype=bool)
        self._external_negative = np.zeros(3, dtype=bool)
        self.reset()

    def reset(self) -> None:
        """Clear the integrator and the D-term history (PX4 ``resetIntegral`` plus filter reset)."""
        self._integral = np.zeros(3)
        self._last_rate = None
        self._accel_filter.reset()
        self._angular_accel = np.zeros(3)
        self._last_output = np.zeros(3)
        self._saturated_positive = np.zeros(3, dtype=bool)
        self._saturated_negative = np.zeros(3, dtype=bool)

    def set_saturation_status(self, positive, negative) -> None:
        """Saturation flags reported by an external allocator (PX4 ``setSaturationStatus``).

        They stay in force until set again and are OR-ed with the flags of this stage's own clip.
        """
        self._external_positive = np.asarray(positive, dtype=bool).reshape(3).copy()
        self._external_negative = np.asarray(negative, dtype=bool).reshape(3).copy()

    def update(self, rate_setpoint, rate, landed: bool = False) -> np.ndarray:
        """One period of the rate PID.

        Parameters
        ----------
        rate_setpoint : array_like, shape (3,)
            Body-rate set-point (p, q, r) [rad/s].
        rate : array_like, shape (3,)
            Measured body rates from the gyro [rad/s].
        landed : bool
            PX4 freezes the integrator while landed.

        Returns
        -------
        numpy.ndarray, shape (3,)
            Normalised torque, clipped to ``+-output_limit``.
        """
        rate_setpoint = np.asarray(rate_setpoint, dtype=float)
        rate = np.asarray(rate, dtype=float)
        self._angular_accel = self._filtered_angular_accel(rate)
        error = rate_setpoint - rate
        raw = (self.gain_p * error + self._integral - self.gain_d * self._angular_accel
               + self.gain_ff * rate_setpoint)
        output = np.clip(raw, -self.output_limit, self.output_limit)
        if not landed:
            self._update_integral(error)
        self._saturated_positive = raw >= self.output_limit
        self._saturated_negative = raw <= -self.output_limit
        self._last_output = output
        return output.copy()

    def _filtered_angular_accel(self, rate: np.ndarray) -> np.ndarray:
        if self._last_rate is None:
            derivative = np.zeros(3)
        else:
            derivative = (rate - self._last_rate) / self.period
        self._last_rate = rate.copy()
        return self._accel_filter.step(derivative)

    def _update_integral(self, error: np.ndarray) -> None:
        error = error.copy()
        positive = self._saturated_positive | self._external_positive
        negative = self._saturated_negative | self._external_negative
        error[positive] = np.minimum(error[positive], 0.0)
        error[negative] = np.maximum(error[negative], 0.0)
        i_factor = np.maximum(0.0, 1.0 - (error / I_FACTOR_RATE_ERROR) ** 2)
        candidate = self._integral + i_factor * self.gain_i * error * self.period
        finite = np.isfinite(candidate)
        clamped = np.clip(candidate, -self.integrator_limit, self.integrator_limit)
        self._integral = np.where(finite, clamped, self._integral)

    @property
    def integral(self) -> np.ndarray:
        """The integral term (normalised torque), a copy."""
        return self._integral.copy()

    def status(self) -> dict:
        """Integrator, filtered angular acceleration [rad/s^2], last output and saturation flags."""
        return {
            "integral": self._integral.copy(),
            "angular_accel": self._angular_accel.copy(),
            "output": self._last_output.copy(),
            "saturated_positive": self._saturated_positive.copy(),
            "saturated_negative": self._saturated_negative.copy(),
        }


class Px4Cascade:
    """PX4 attitude + rate cascade behind the baseline interface (body torque in N m).

    Parameters
    ----------
    rate_hz : float
        Rate at which both loops run [Hz] (PX4 runs them at the gyro rate; the offline harness
        and the SITL run them at the service rate).
    torque_scale : array_like, shape (3,) or (3, 3)
        Body torque [N m] per unit normalised torque: per-axis scales or the whole
        :attr:`ni_mav.airframe.Airframe.control_effectiveness` (the SITL passes the matrix).
    torque_limit : float or array_like, shape (3,), optional
        Symmetric body-torque limit [N m]; the rate loop's normalised output limit becomes
        ``min(1, torque_limit / torque_scale)``. ``None``: the allocator range (1.0).
    attitude_gain, yaw_weight, rate_limit_dps
        See :class:`AttitudeControl` (``rate_limit_dps`` in deg/s, as PX4's parameters).
    rate_p, rate_i, rate_d, integrator_limit, dgyro_cutoff_hz
        See :class:`RateControl`.
    rate_k, rate_ff : array_like, shape (3,)
        ``MC_*RATE_K`` (multiplies P, I and D, as ``MulticopterRateControl::parameters_updated``)
        and ``MC_*RATE_FF``.
    """

    uses_gyro = True

    def __init__(self, rate_hz: float, torque_scale, torque_limit=None,
                 attitude_gain=PX4_ATTITUDE_P, yaw_weight: float = PX4_YAW_WEIGHT,
                 rate_limit_dps=PX4_RATE_MAX_DPS, rate_p=PX4_RATE_P, rate_i=PX4_RATE_I,
                 rate_d=PX4_RATE_D, integrator_limit=PX4_INTEGRATOR_LIMIT,
                 dgyro_cutoff_hz: float | None = PX4_DGYRO_CUTOFF_HZ, rate_k=1.0,
                 rate_ff=0.0) -> None:
        self.effectiveness = as_control_effectiveness(torque_scale)
        self.torque_scale = as_vector3(np.diag(self.effectiveness), "torque_scale", positive=True)
        self.torque_limit = (None if torque_limit is None
                             else as_vector3(torque_limit, "torque_limit", positive=True))
        output_limit = (np.ones(3) if self.torque_limit is None
                        else np.minimum(1.0, self.torque_limit / self.torque_scale))
        rate_limit = np.deg2rad(as_vector3(rate_limit_dps, "rate_limit_dps"))
        self.attitude_control = AttitudeControl(attitude_gain, yaw_weight, rate_limit)
        k = as_vector3(rate_k, "rate_k")
        self.rate_control = RateControl(rate_hz, k * as_vector3(rate_p, "rate_p"),
                                        k * as_vector3(rate_i, "rate_i"),
                                        k * as_vector3(rate_d, "rate_d"), integrator_limit,
                                        output_limit, dgyro_cutoff_hz, gain_ff=rate_ff)
        self.rate_hz = self.rate_control.rate_hz
        self._rate_setpoint = np.zeros(3)
        self._torque = np.zeros(3)
        self._updates = 0

    @classmethod
    def from_airframe(cls, airframe, rate_hz: float, torque_limit=None, **gains) -> "Px4Cascade":
        """Build with ``airframe.control_effectiveness`` (and optionally its torque authority)."""
        return cls(rate_hz, airframe.control_effectiveness, torque_limit=torque_limit, **gains)

    def reset(self) -> None:
        """Clear the rate integrator and D-term filter."""
        self.rate_control.reset()
        self._rate_setpoint = np.zeros(3)
        self._torque = np.zeros(3)
        self._updates = 0

    def update(self, attitude, reference, gyro=None) -> np.ndarray:
        """Attitude + rate cascade from ZYX Euler angles [rad] and gyro rates [rad/s] -> N m."""
        return self.update_quaternion(euler_to_quaternion(attitude), euler_to_quaternion(reference),
                                      gyro)

    def update_quaternion(self, q, q_setpoint, gyro) -> np.ndarray:
        """Cascade from quaternions ``[w, x, y, z]`` (as SET_ATTITUDE_TARGET) -> torque [N m]."""
        rate_setpoint = self.attitude_control.update(q, q_setpoint)
        return self.update_rates(rate_setpoint, gyro)

    def update_rates(self, rate_setpoint, gyro, landed: bool = False) -> np.ndarray:
        """The rate loop alone (body-rate set-points [rad/s]) -> body torque [N m]."""
        gyro = require_gyro(gyro)
        self._rate_setpoint = np.asarray(rate_setpoint, dtype=float).copy()
        normalised = self.rate_control.update(self._rate_setpoint, gyro, landed)
        self._torque = self.effectiveness @ normalised
        self._updates += 1
        return self._torque.copy()

    def status(self) -> dict:
        """Rate set-point [rad/s], torque [N m] and the rate loop's state."""
        return {"rate_setpoint": self._rate_setpoint.copy(), "torque": self._torque.copy(),
                "updates": self._updates, **self.rate_control.status()}


def require_gyro(gyro) -> np.ndarray:
    """The gyro rates as a (3,) array; a cascade cannot run without them."""
    if gyro is None:
        raise ValueError("this cascade closes a rate loop: it needs the gyro (p, q, r) [rad/s]")
    gyro = np.asarray(gyro, dtype=float)
    if gyro.shape != (3,):
        raise ValueError(f"gyro must be 3 body rates [rad/s], got shape {gyro.shape}")
    return gyro


class Biquad:
    """Per-axis 2nd-order section (direct form II transposed); identity when ``b`` is ``None``."""

    def __init__(self, b, a) -> None:
        self.b, self.a = b, a
        self.reset()

    @classmethod
    def lowpass(cls, cutoff_hz: float | None, sample_hz: float) -> "Biquad":
        """2nd-order Butterworth low-pass with the autopilots' own coefficients.

        PX4's ``src/lib/mathlib/math/filter/LowPassFilter2p.hpp`` and ArduPilot's
        ``libraries/Filter/LowPassFilter2p.cpp`` compute them in closed form (the bilinear
        transform with pre-warping, ``ohm = tan(pi fc / fs)``); they equal scipy's
        ``butter(2, fc, fs=fs)`` to 1e-12 (``tests/unit/test_px4_cascade.py``). Written out here
        because importing ``scipy.signal`` costs about a second at every SITL start.
        """
        if cutoff_hz is None or cutoff_hz <= 0.0 or cutoff_hz >= 0.5 * sample_hz:
            return cls(None, None)
        ohm = math.tan(math.pi * cutoff_hz / sample_hz)
        damping = 2.0 * math.cos(math.pi / 4.0) * ohm
        c = 1.0 + damping + ohm * ohm
        b0 = ohm * ohm / c
        b = np.array([b0, 2.0 * b0, b0])
        a = np.array([1.0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - damping + ohm * ohm) / c])
        return cls(b, a)

    def reset(self) -> None:
        self._z = np.zeros((2, 3))

    def step(self, x: np.ndarray) -> np.ndarray:
        if self.b is None:
            return x.copy()
        b, a, z = self.b, self.a, self._z
        y = b[0] * x + z[0]
        z[0] = b[1] * x - a[1] * y + z[1]
        z[1] = b[2] * x - a[2] * y
        return y
