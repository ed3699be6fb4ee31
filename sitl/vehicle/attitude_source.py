"""Where ``ATTITUDE`` comes from: the autopilot's estimator, or an external system.

``[sensors] attitude_source`` picks one (:func:`make_attitude_source`):

``"estimator"`` (default)
    :class:`EstimatedAttitude`: PX4's ``attitude_estimator_q`` (:mod:`sitl.vehicle.estimator`)
    fed by the simulated IMU (:mod:`sitl.vehicle.imu`: window means) at 250 Hz, as on a real flight
    controller. A gyro fault reaches the attitude: a bias beyond what the estimator learns
    tilts it, a dead or stuck gyro leaves only the slow accelerometer correction.
``"external"``
    :class:`sitl.vehicle.sensors.AttitudeSensor`: the attitude of a system independent of the
    gyro (motion capture, vision): the truth, late by ``attitude_latency``, with
    ``attitude_noise`` and ``attitude_bias``, sampled at ``attitude_rate_hz`` (0: continuous).
    Gyro faults cannot reach it.

Both have the same interface, used by the SITL (:mod:`sitl.simulation`) and the offline harness
(:mod:`sitl.harness.harness`): :meth:`push_state` at every physics step, :meth:`read` (roll,
pitch, yaw) and :meth:`read_quaternion` at any later time, :meth:`set_extra_latency` (a latency
fault) and :meth:`set_gyro_fault`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ni_mav.control.angles import euler_to_quaternion
from sitl.vehicle.estimator import AttitudeEstimator
from sitl.vehicle.imu import Imu
from sitl.vehicle.sensors import AttitudeSensor, GyroSensor, SensorConfig




def make_attitude_source(config: SensorConfig, seed: int):
    """The attitude source ``config.attitude_source`` asks for, its noise seeded by ``seed``.

    The streams are ``[seed, 1]`` (external attitude noise), ``[seed, 3]`` (the estimator's
    gyro) and ``[seed, 4]`` (accelerometer, magnetometer); the autopilot's own gyro reads
    ``[seed, 2]``.
    """
    if config.attitude_source == "external":
        return AttitudeSensor(config, np.random.default_rng([seed, 1]))
    return EstimatedAttitude(config, seed)


class EstimatedAttitude:
    """PX4's attitude estimator on the simulated IMU.

    The estimator starts aligned with the truth (a vehicle that booted and levelled on the
    ground before the run), then runs on the sensors alone. Its outputs pass through a delay
    line, so that a latency fault delays them as it delays an external source.

    Parameters
    ----------
    config : SensorConfig
        Sensor levels, faults, and ``estimator`` (the filter's gains and rate).
    seed : int
        Noise seed.
    """

    def __init__(self, config: SensorConfig, seed: int) -> None:
        self.config = config
        # The gyro's noise is drawn with the window's mean (Imu.sample); bias, faults, range here.
        gyro = GyroSensor(dataclasses.replace(config, gyro_noise=0.0),
                          np.random.default_rng([seed, 3]))
        self.imu = Imu(config, np.random.default_rng([seed, 4]), gyro)
        self.estimator = AttitudeEstimator(config.estimator)
        self.period = 1.0 / config.estimator.rate_hz
        self._next_update = None
        self._last_time = None
        self._delay = AttitudeSensor(SensorConfig.ideal())

    # ---------------------------------------------------------------- inputs
    def push_quaternion(self, time: float, true_quaternion) -> None:
        """Start (the first call): align the estimate with ``true_quaternion``; later calls
        without a full state are not accepted (use :meth:`push_state`)."""
        if self.estimator.initialised:
            raise RuntimeError("EstimatedAttitude needs the full state: call push_state")
        self.estimator.quaternion = np.asarray(true_quaternion, dtype=float) / np.linalg.norm(
            true_quaternion)
        self._start(time)

    def _start(self, time: float) -> None:
        self._delay.push_quaternion(time, self.estimator.quaternion)
        self._next_update = time + self.period
        self._last_time = time

    def push_state(self, time: float, state, acceleration_ned) -> None:
        """One physics step done: sample the IMU at ``time`` [s]; run the estimator when its
        period is up."""
        if not self.estimator.initialised:
            self.push_quaternion(time, state.quaternion)
            return
        dt = time - self._last_time
        self._last_time = time
        self.imu.accumulate(state, acceleration_ned, dt)
        if time + 1e-9 >= self._next_update:
            gyro, accel, mag, kinematic = self.imu.sample(state)
            q = self.estimator.update(gyro, accel, mag, self.period, kinematic_accel_ned=kinematic)
            self._delay.push_quaternion(time, q)
            self._next_update += self.period

    def set_extra_latency(self, seconds: float) -> None:
        self._delay.set_extra_latency(seconds)

    def set_gyro_fault(self, kind: str) -> None:
        self.imu.gyro.set_fault(kind)

    # ---------------------------------------------------------------- outputs
    def read(self, time: float, extra_latency: float | None = None) -> np.ndarray:
        """The estimate (roll, pitch, yaw) [rad] in force at ``time`` [s]."""
        return self._delay.read(time, extra_latency)

    def read_quaternion(self, time: float, extra_latency: float | None = None) -> np.ndarray:
        return euler_to_quaternion(self.read(time, extra_latency))

    @property
    def raw_imu(self):
        """The last IMU sample ``(gyro [rad/s], accel [m/s^2], mag [gauss])`` (HIGHRES_IMU)."""
        return self.imu.last
