"""The attitude estimator of the emulated autopilot: PX4's ``attitude_estimator_q``.

A nonlinear complementary (Mahony) filter on the quaternion, as PX4-Autopilot
``src/modules/attitude_estimator_q/attitude_estimator_q_main.cpp`` runs it
(``AttitudeEstimatorQ::update`` and ``init_attq``). At every step ``dt``, with the gyro
``omega``, the accelerometer ``a``, the magnetometer ``m`` (body FRD) and the estimate ``q``
(body to NED)::

    heading error  e_m = wrap(atan2(m_N(1), m_N(0)) - declination),   m_N = q m q*
    correction     c   = R(q)^T (0, 0, -e_m) * ATT_W_MAG * g(|omega|)        (g: x1, up to x10
                                                                          above 50 deg/s)
                       + k x normalise(a - a_kin) * ATT_W_ACC,   k = R(q)^T (0, 0, 1)
    bias           b  += c * ATT_W_GYRO_BIAS * dt,  clipped to +-ATT_BIAS_MAX,
                                                     only while |omega| < 0.175 rad/s
    q             += 0.5 q (x) (0, omega + b + c) * dt,   normalised

``a_kin`` is the kinematic acceleration rotated into the body (PX4: ``ATT_ACC_COMP``, from the
local-position velocity); without it PX4 fuses the accelerometer only while ``|a|`` is within
10 % of g. That matters on a multirotor: its accelerometer mostly reads the thrust direction, so
with no compensation a sustained tilt is pulled towards level.

The gains are PX4's defaults (``attitude_estimator_q_params.c``): ``ATT_W_ACC`` 0.2,
``ATT_W_MAG`` 0.1, ``ATT_W_GYRO_BIAS`` 0.1, ``ATT_BIAS_MAX`` 0.05 rad/s, ``ATT_ACC_COMP`` 1.
What follows from them: the accelerometer pulls roll and pitch back with a time constant of
1 / 0.2 = 5 s, so with a dead gyro the estimate lags the truth by seconds; a gyro bias up to
0.05 rad/s is learnt (time constant about 1 / sqrt(0.1) ~ 3 s); beyond that the rest stays as a
tilt error of about ``(bias - 0.05) / 0.2`` rad.

Pure: no clock, no I/O. SI units: rad, rad/s, m/s^2, any consistent magnetometer unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ni_mav.control.angles import quaternion_multiply, wrap_pi_scalar
from sitl.vehicle.imu import MAG_DECLINATION

GRAVITY = 9.80665                      #: m/s^2 (PX4 CONSTANTS_ONE_G)
#: Above this spin rate the magnetometer weight grows, up to x10 (PX4: ``fifty_dps``) [rad/s].
FIFTY_DPS = 0.873
#: Gyro bias is learnt only below this spin rate (PX4) [rad/s].
BIAS_LEARNING_MAX_RATE = 0.175


@dataclass(frozen=True)
class EstimatorConfig:
    """The gains of :class:`AttitudeEstimator` (PX4 parameter names, PX4 defaults).

    Attributes
    ----------
    w_acc : float
        ``ATT_W_ACC``: accelerometer weight [1/s].
    w_mag : float
        ``ATT_W_MAG``: magnetometer weight [1/s]; 0 ignores the magnetometer.
    w_gyro_bias : float
        ``ATT_W_GYRO_BIAS``: bias-learning weight [1/s].
    bias_max : float
        ``ATT_BIAS_MAX``: largest learnt bias per axis [rad/s].
    acc_comp : bool
        ``ATT_ACC_COMP``: subtract the kinematic acceleration (from velocity) before fusing.
    mag_declination : float
        The declination the estimator assumes [rad]; default the simulated field's (PX4 looks
        it up from the GPS position, ``ATT_MAG_DECL_A``).
    rate_hz : float
        Update rate [Hz] (PX4 runs it on every ``sensor_combined``; 250 Hz here, the emulated
        autopilot's loop rate).
    """

    w_acc: float = 0.2
    w_mag: float = 0.1
    w_gyro_bias: float = 0.1
    bias_max: float = 0.05
    acc_comp: bool = True
    mag_declination: float = MAG_DECLINATION
    rate_hz: float = 250.0

    def __post_init__(self) -> None:
        for name in ("w_acc", "w_mag", "w_gyro_bias", "bias_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"estimator {name} must be a finite number >= 0, not {value!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"estimator rate_hz must be > 0, not {self.rate_hz!r}")
        if not math.isfinite(self.mag_declination):
            raise ValueError(f"mag_declination must be finite, not {self.mag_declination!r}")


def quaternion_from_accel_mag(accel, mag, declination: float = 0.0) -> np.ndarray:
    """The attitude ``[w, x, y, z]`` (body to NED) that explains ``accel`` and ``mag`` (PX4
    ``init_attq``): down is ``-accel``, north is ``mag`` without its down part, then the
    declination turns the magnetic north into the true one."""
    down = -np.asarray(accel, dtype=float)
    down /= np.linalg.norm(down)
    north = np.asarray(mag, dtype=float) - down * float(np.dot(mag, down))
    north /= np.linalg.norm(north)
    east = np.cross(down, north)
    body_to_world = np.vstack([north, east, down])      # rows: the NED axes seen in the body
    q = _rotation_to_quaternion(body_to_world)          # magnetic north
    half = 0.5 * declination
    return quaternion_multiply(np.array([math.cos(half), 0.0, 0.0, math.sin(half)]), q)


def _rotation_to_quaternion(body_to_world: np.ndarray) -> np.ndarray:
    """Quaternion ``[w, x, y, z]`` of a body-to-world matrix (``v_world = R v_body``)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(body_to_world).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


class AttitudeEstimator:
    """PX4's ``attitude_estimator_q`` (see the module docstring for the equations).

    Parameters
    ----------
    config : EstimatorConfig
        Gains (PX4 defaults).
    quaternion : array_like, optional
        Initial estimate ``[w, x, y, z]``; by default the first :meth:`update` initialises it
        from the accelerometer and magnetometer, as PX4 does.
    """

    def __init__(self, config: EstimatorConfig | None = None, quaternion=None) -> None:
        self.config = config or EstimatorConfig()
        self.quaternion = None if quaternion is None else _unit(quaternion)
        self.gyro_bias = np.zeros(3)
        self.rates = np.zeros(3)

    @property
    def initialised(self) -> bool:
        return self.quaternion is not None

    def update(self, gyro, accel, mag, dt: float, kinematic_accel_ned=None) -> np.ndarray:
        """One filter step; returns the estimate ``[w, x, y, z]``.

        Parameters
        ----------
        gyro : array_like, shape (3,)
            Body rates [rad/s] (the mean over ``dt``).
        accel : array_like, shape (3,)
            Specific force in the body [m/s^2] (about ``(0, 0, -g)`` level and at rest).
        mag : array_like, shape (3,)
            Magnetic field in the body (any unit).
        dt : float
            Step [s].
        kinematic_accel_ned : array_like, optional
            The vehicle's acceleration in NED [m/s^2] for ``acc_comp`` (PX4: the local-position
            velocity differentiated); ``None`` when no velocity is available.
        """
        if not self.initialised:
            self.quaternion = quaternion_from_accel_mag(np.asarray(accel, dtype=float),
                                                        np.asarray(mag, dtype=float),
                                                        self.config.mag_declination)
            return self.quaternion.copy()
        # Python floats throughout: this runs 250 times per simulated second inside the SITL's
        # real-time loop, and numpy's per-call overhead on 3-vectors would cost 4x as much.
        config = self.config
        gx, gy, gz = (float(v) for v in gyro)
        w, x, y, z = (float(v) for v in self.quaternion)
        r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)
        r10, r11, r12 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)
        r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
        spin = math.sqrt(gx * gx + gy * gy + gz * gz)
        cx = cy = cz = 0.0
        mx, my, mz = (float(v) for v in mag)
        if config.w_mag != 0.0 and (mx or my or mz):
            # heading error of the field seen in NED; back into the body: R^T (0, 0, -error)
            north, east = r00 * mx + r01 * my + r02 * mz, r10 * mx + r11 * my + r12 * mz
            error = wrap_pi_scalar(math.atan2(east, north) - config.mag_declination)
            gain = min(spin / FIFTY_DPS, 10.0) if spin > FIFTY_DPS else 1.0
            scale = -error * config.w_mag * gain
            cx, cy, cz = r20 * scale, r21 * scale, r22 * scale
        ax, ay, az = (float(v) for v in accel)
        use_accel = True
        if kinematic_accel_ned is not None and config.acc_comp:
            kn, ke, kd = (float(v) for v in kinematic_accel_ned)   # minus R^T a_kin
            ax -= r00 * kn + r10 * ke + r20 * kd
            ay -= r01 * kn + r11 * ke + r21 * kd
            az -= r02 * kn + r12 * ke + r22 * kd
        else:
            use_accel = (0.9 * GRAVITY) ** 2 < ax * ax + ay * ay + az * az < (1.1 * GRAVITY) ** 2
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if use_accel and norm > 0.0:
            # k x a / |a| with k = R^T e_z, the NED down axis seen in the body
            scale = config.w_acc / norm
            cx += (r21 * az - r22 * ay) * scale
            cy += (r22 * ax - r20 * az) * scale
            cz += (r20 * ay - r21 * ax) * scale
        bx, by, bz = (float(v) for v in self.gyro_bias)
        if spin < BIAS_LEARNING_MAX_RATE:
            limit, weight = config.bias_max, config.w_gyro_bias * dt
            bx = min(limit, max(-limit, bx + cx * weight))
            by = min(limit, max(-limit, by + cy * weight))
            bz = min(limit, max(-limit, bz + cz * weight))
        px, py, pz = gx + bx, gy + by, gz + bz
        ox, oy, oz = px + cx, py + cy, pz + cz
        half = 0.5 * dt                            # q += 0.5 q (x) (0, omega) dt, normalised
        nw = w + half * (-x * ox - y * oy - z * oz)
        nx = x + half * (w * ox + y * oz - z * oy)
        ny = y + half * (w * oy - x * oz + z * ox)
        nz = z + half * (w * oz + x * oy - y * ox)
        length = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        if not (math.isfinite(length) and length > 0.0):
            self.rates = np.zeros(3)            # PX4: back to the last good state, bias reset
            self.gyro_bias = np.zeros(3)
            return self.quaternion.copy()
        self.gyro_bias = np.array([bx, by, bz])
        self.rates = np.array([px, py, pz])
        self.quaternion = np.array([nw, nx, ny, nz]) / length
        return self.quaternion.copy()


def _unit(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / math.sqrt(float(q @ q))
