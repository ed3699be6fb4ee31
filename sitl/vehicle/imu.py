"""The simulated IMU the autopilot's estimator reads: gyro, accelerometer and magnetometer.

Sampled from the true state as PX4 SIH does in
``Sih::reconstruct_sensors_signals`` (PX4-Autopilot ``src/modules/simulation/simulator_sih/sih.cpp``):

* gyro: the true body rates + noise + bias, with the faults of :class:`GyroSensor` (stuck, dead)
  and saturation at its full-scale range;
* accelerometer: the specific force ``R^T (a - g)`` in the body + noise + a rotor vibration
  (a sinusoid per axis at the mean rotor frequency, ``[sensors] accel_vibration``), clipped to
  its range;
* magnetometer: the Earth field at home rotated into the body + noise.

Noise levels are SIH's armed ones: accelerometer ``(0.5, 1.7, 1.4)`` m/s^2, gyro
``(0.14, 0.07, 0.03)`` rad/s, magnetometer ``(0.02, 0.02, 0.03)`` gauss (from Bulka & Nahon,
ICRA 2018). Ranges: +-2000 deg/s and +-16 g, the widest settings of the ICM-20602/ICM-42688 IMUs
of Pixhawk-class boards.

:meth:`Imu.sample` returns what the estimator gets for one of its steps: the mean over the
window since the last call (PX4's sensors module integrates the IMU into delta angles and
velocities over the estimator period, so noise above that rate averages out).
"""

from __future__ import annotations

import math

import numpy as np

from ni_mav.control.angles import quaternion_to_rotation

#: Earth magnetic field at home (PX4 SITL's Zurich) in NED [gauss].
MAG_FIELD_NED = np.array([0.216, 0.008, 0.420])
#: The declination of that field [rad]: what PX4 looks up from the GPS position.
MAG_DECLINATION = math.atan2(MAG_FIELD_NED[1], MAG_FIELD_NED[0])
GRAVITY_NED = np.array([0.0, 0.0, 9.80665])
#: Accelerometer full-scale range [m/s^2] (16 g).
ACCEL_RANGE = 16.0 * 9.80665


class Imu:
    """Gyro + accelerometer + magnetometer: means over each estimator step.

    :meth:`accumulate` runs at every physics step and only sums the true body rates and the NED
    acceleration (and advances the rotor's vibration phase); :meth:`sample` turns the window's
    means into the readings, once per estimator step. That is, in distribution, the mean of one
    noisy sample per physics step (white noise of 1-sigma ``s`` over ``n`` steps averages to
    ``s / sqrt(n)``; a sinusoid averages to its exact window mean) at a quarter of the cost: the
    SITL's 1 kHz physics loop has no time to spare.

    Parameters
    ----------
    config : sitl.vehicle.sensors.SensorConfig
        Noise, bias, vibration, ranges and the gyro fault.
    rng : numpy.random.Generator
        Noise source of the gyro, accelerometer and magnetometer and the vibration phase.
    gyro : sitl.vehicle.sensors.GyroSensor
        The gyro model without noise (its bias, faults and range apply to the noisy mean).
    """

    def __init__(self, config, rng: np.random.Generator, gyro) -> None:
        self.config = config
        self.rng = rng
        self.gyro = gyro
        self._noise = np.concatenate([config.gyro_noise, config.accel_noise, config.mag_noise])
        self._vibration = float(config.accel_vibration)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, 3)
        self._window_phase = 0.0                    # rotor phase advanced in this window [rad]
        self.last = (np.zeros(3), np.array([0.0, 0.0, -GRAVITY_NED[2]]), MAG_FIELD_NED.copy())
        self._rates = np.zeros(3)
        self._acceleration = np.zeros(3)
        self._count = 0

    def accumulate(self, state, acceleration_ned, dt: float) -> None:
        """One physics step ``dt`` [s] done: add its true rates and NED acceleration [m/s^2]."""
        self._rates += state.angular_velocity
        self._acceleration += acceleration_ned
        self._count += 1
        if self._vibration > 0.0:
            rotors = state.rotor_speeds
            self._window_phase += 0.25 * (rotors[0] + rotors[1] + rotors[2] + rotors[3]) * dt

    def sample(self, state):
        """The readings over the window since the last call: ``(gyro [rad/s], accel [m/s^2],
        mag [gauss], acceleration_ned [m/s^2])``, the field and the specific force rotated with
        the attitude of ``state`` (the window's end)."""
        n = max(self._count, 1)
        rates, acceleration = self._rates / n, self._acceleration / n
        noise = self._noise * self.rng.standard_normal(9) / math.sqrt(n)
        rotation_t = quaternion_to_rotation(state.quaternion).T
        gyro = self.gyro.read(rates + noise[0:3])
        accel = rotation_t @ (acceleration - GRAVITY_NED) + noise[3:6] + self._vibration_mean()
        accel = np.clip(accel, -ACCEL_RANGE, ACCEL_RANGE)
        mag = rotation_t @ MAG_FIELD_NED + noise[6:9]
        self.last = (gyro, accel, mag)
        self._rates = np.zeros(3)
        self._acceleration = np.zeros(3)
        self._count = 0
        return gyro, accel, mag, acceleration

    def _vibration_mean(self) -> np.ndarray:
        """Window mean of ``A sin(phase)`` per axis: ``A (cos p0 - cos p1) / (p1 - p0)``."""
        if self._vibration <= 0.0:
            return np.zeros(3)
        advance = self._window_phase
        start = self._phase
        end = start + advance
        self._phase = end % (2.0 * math.pi)
        self._window_phase = 0.0
        if advance <= 1e-12:
            return self._vibration * np.sin(start)
        return self._vibration * (np.cos(start) - np.cos(end)) / advance
