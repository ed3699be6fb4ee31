"""The simulated IMU the autopilot's estimator reads: gyro, accelerometer and magnetometer.

Sampled at every physics step from the true state, as PX4 SIH does in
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

:meth:`Imu.mean` returns what the estimator gets for one of its steps: the mean of the samples
since the last call (PX4's sensors module integrates the IMU into delta angles and velocities over
the estimator period, so noise above that rate averages out).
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
    """Gyro + accelerometer + magnetometer sampled from the true state, with running means.

    Parameters
    ----------
    config : sitl.vehicle.sensors.SensorConfig
        Noise, bias, vibration, ranges and the gyro fault.
    rng : numpy.random.Generator
        Noise source of the accelerometer, magnetometer and vibration phase.
    gyro : sitl.vehicle.sensors.GyroSensor
        The gyro model (its own noise stream, faults and range).
    """

    def __init__(self, config, rng: np.random.Generator, gyro) -> None:
        self.config = config
        self.rng = rng
        self.gyro = gyro
        self._accel_noise = np.asarray(config.accel_noise)
        self._mag_noise = np.asarray(config.mag_noise)
        self._vibration = float(config.accel_vibration)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, 3)
        self.last = (np.zeros(3), np.array([0.0, 0.0, -GRAVITY_NED[2]]), MAG_FIELD_NED.copy())
        self._reset_sums()

    def _reset_sums(self) -> None:
        self._sums = [np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)]
        self._count = 0

    def sample(self, time: float, state, acceleration_ned, dt: float) -> None:
        """Sample every sensor at ``time`` [s] from ``state`` (a VehicleState) and the
        vehicle's NED acceleration [m/s^2] over the last physics step ``dt`` [s]."""
        rotation_t = quaternion_to_rotation(state.quaternion).T
        gyro = self.gyro.read(state.angular_velocity, time)
        accel = rotation_t @ (np.asarray(acceleration_ned, dtype=float) - GRAVITY_NED)
        accel = accel + self._accel_noise * self.rng.standard_normal(3)
        if self._vibration > 0.0:
            rotor_hz = float(np.mean(state.rotor_speeds)) / (2.0 * math.pi)
            self._phase = (self._phase + 2.0 * math.pi * rotor_hz * dt) % (2.0 * math.pi)
            accel = accel + self._vibration * np.sin(self._phase)
        accel = np.clip(accel, -ACCEL_RANGE, ACCEL_RANGE)
        mag = rotation_t @ MAG_FIELD_NED + self._mag_noise * self.rng.standard_normal(3)
        self.last = (gyro, accel, mag)
        for total, value in zip(self._sums, (gyro, accel, mag, acceleration_ned)):
            total += value
        self._count += 1

    def mean(self):
        """``(gyro, accel, mag, acceleration_ned)``: the means since the last call (the last
        sample again if there was none)."""
        if self._count == 0:
            gyro, accel, mag = self.last
            return gyro, accel, mag, np.zeros(3)
        means = tuple(total / self._count for total in self._sums)
        self._reset_sums()
        return means
