"""Sensor models of the SITL: the sensor settings, an external attitude, a rate gyro with faults.

:class:`SensorConfig` holds every sensor setting. Where ``ATTITUDE`` comes from is its
``attitude_source`` (:mod:`sitl.vehicle.attitude_source`): the autopilot's estimator on the
simulated IMU (default), or :class:`AttitudeSensor`, an external system independent of the gyro
(motion capture, vision): the truth late, with noise and bias. :class:`GyroSensor` is the rate
gyro (the autopilot's rate loop and baselines read it; the NI law never does).

Defaults (:class:`SensorConfig`)
--------------------------------
* Gyro noise ``(0.14, 0.07, 0.03)`` rad/s (1 sigma, x/y/z): PX4 SIH's armed gyro noise
  (``sih.cpp``, ``reconstruct_sensors_signals``: ``noiseGauss3f(0.14f, 0.07f, 0.03f)`` while
  thrust is non-zero, from Bulka & Nahon, ICRA 2018; 0.01 rad/s on each axis when disarmed).
  Gyro bias 0, range +-2000 deg/s.
* Accelerometer noise ``(0.5, 1.7, 1.4)`` m/s^2 and magnetometer noise ``(0.02, 0.02, 0.03)``
  gauss: SIH's too. No vibration beyond that noise.
* External attitude (``attitude_source = "external"``): noise 0.1 deg (1 sigma per axis),
  bias 0, latency 10 ms, continuous. A motion-capture system is about 0.05 deg, 15 ms, 120 Hz.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from ni_mav.control.angles import euler_to_quaternion, quaternion_to_euler, wrap_pi
from sitl.vehicle.estimator import EstimatorConfig

GYRO_FAULTS = ("none", "stuck", "dead")
ATTITUDE_SOURCES = ("estimator", "external")

DEFAULT_ATTITUDE_NOISE = math.radians(0.1)       #: rad, 1 sigma
DEFAULT_ATTITUDE_LATENCY = 0.010                 #: s
DEFAULT_GYRO_NOISE = (0.14, 0.07, 0.03)          #: rad/s, 1 sigma; PX4 SIH (armed)
DEFAULT_ACCEL_NOISE = (0.5, 1.7, 1.4)            #: m/s^2, 1 sigma; PX4 SIH (armed)
DEFAULT_MAG_NOISE = (0.02, 0.02, 0.03)           #: gauss, 1 sigma; PX4 SIH
DEFAULT_GYRO_RANGE = math.radians(2000.0)        #: rad/s, full scale


def _triple(value, name: str, non_negative: bool) -> tuple[float, float, float]:
    values = np.broadcast_to(np.asarray(value, dtype=float), (3,)) if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float)
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{name} must be one number or 3 finite numbers, not {value!r}")
    if non_negative and np.any(values < 0):
        raise ValueError(f"{name} must be non-negative, not {value!r}")
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class SensorConfig:
    """Noise, bias, latency and fault settings of the simulated sensors (SI units).

    Attributes
    ----------
    attitude_source : {"estimator", "external"}
        Where ``ATTITUDE`` comes from (:mod:`sitl.vehicle.attitude_source`).
    attitude_noise : float or 3 floats
        External source: 1-sigma Gaussian noise on (roll, pitch, yaw) [rad] (a scalar is used
        on every axis).
    attitude_bias : 3 floats
        External source: constant error of the estimate [rad].
    attitude_latency : float
        External source: delay of the estimate behind the truth [s].
    attitude_rate_hz : float
        External source: sample rate [Hz]; 0 is continuous (a new sample at every read).
    gyro_noise : float or 3 floats
        1-sigma Gaussian rate noise [rad/s].
    gyro_bias : 3 floats
        Constant rate bias [rad/s].
    gyro_fault : {"none", "stuck", "dead"}
        Gyro fault present from the start.
    gyro_range : float
        Full-scale range [rad/s]: readings saturate there.
    accel_noise : float or 3 floats
        1-sigma accelerometer noise [m/s^2] (the estimator's IMU).
    accel_vibration : float
        Amplitude of a rotor-frequency sinusoid on each accelerometer axis [m/s^2].
    mag_noise : float or 3 floats
        1-sigma magnetometer noise [gauss].
    estimator : EstimatorConfig
        The estimator's gains and rate (PX4 ``ATT_*`` defaults).
    seed : int
        Seed of the noise generator (runs are reproducible).
    """

    attitude_source: str = "estimator"
    attitude_noise: tuple[float, float, float] = (DEFAULT_ATTITUDE_NOISE,) * 3
    attitude_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_latency: float = DEFAULT_ATTITUDE_LATENCY
    attitude_rate_hz: float = 0.0
    gyro_noise: tuple[float, float, float] = DEFAULT_GYRO_NOISE
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_fault: str = "none"
    gyro_range: float = DEFAULT_GYRO_RANGE
    accel_noise: tuple[float, float, float] = DEFAULT_ACCEL_NOISE
    accel_vibration: float = 0.0
    mag_noise: tuple[float, float, float] = DEFAULT_MAG_NOISE
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        for name, non_negative in (("attitude_noise", True), ("attitude_bias", False),
                                   ("gyro_noise", True), ("gyro_bias", False),
                                   ("accel_noise", True), ("mag_noise", True)):
            object.__setattr__(self, name, _triple(getattr(self, name), name, non_negative))
        if self.attitude_source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source must be one of {ATTITUDE_SOURCES}, "
                             f"not {self.attitude_source!r}")
        for name in ("attitude_latency", "attitude_rate_hz", "accel_vibration"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, not {value!r}")
        if not (math.isfinite(self.gyro_range) and self.gyro_range > 0):
            raise ValueError(f"gyro_range must be > 0 rad/s, not {self.gyro_range!r}")
        if self.gyro_fault not in GYRO_FAULTS:
            raise ValueError(f"gyro_fault must be one of {GYRO_FAULTS}, not {self.gyro_fault!r}")
        if not isinstance(self.estimator, EstimatorConfig):
            raise ValueError(f"estimator must be an EstimatorConfig, not {self.estimator!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"seed must be an integer, not {self.seed!r}")

    @classmethod
    def ideal(cls, seed: int = 0) -> "SensorConfig":
        """Perfect sensors: the true attitude (an external source with no noise, bias or
        latency), a perfect gyro, no fault (for tests and analysis)."""
        return cls(attitude_source="external", attitude_noise=0.0, attitude_latency=0.0,
                   gyro_noise=0.0, accel_noise=0.0, mag_noise=0.0, seed=seed)


def _rng(config: SensorConfig, rng, salt: int) -> np.random.Generator:
    if rng is not None:
        return rng
    return np.random.default_rng([config.seed, salt])


def _slerp(a: np.ndarray, b: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions ``a`` and ``b`` (shortest path)."""
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + fraction * (b - a)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    s = math.sin(theta)
    return (math.sin((1.0 - fraction) * theta) * a + math.sin(fraction * theta) * b) / s


@dataclass
class AttitudeSensor:
    """External attitude: the truth delayed by the latency, plus bias and noise.

    Feed it the true attitude with :meth:`push` (every physics step, or at least faster than it
    is read); :meth:`read` returns the estimate at a time. The delayed truth is interpolated
    (quaternion slerp) between pushed samples, so the delay is exact in simulated time. Reads at
    the same time (and extra latency) return the same estimate, so ``ATTITUDE`` and
    ``ATTITUDE_QUATERNION`` sent together agree.

    Parameters
    ----------
    config : SensorConfig
        Noise, bias and latency.
    rng : numpy.random.Generator, optional
        Noise source; by default one seeded from ``config.seed``.
    history : float
        Seconds of truth kept beyond the largest latency asked for [s].
    """

    config: SensorConfig
    rng: np.random.Generator | None = None
    history: float = 1.0
    extra_latency: float = 0.0
    _times: list = field(default_factory=list, repr=False)
    _quaternions: list = field(default_factory=list, repr=False)
    _cache: tuple | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.rng = _rng(self.config, self.rng, 1)
        self._noise = np.asarray(self.config.attitude_noise)
        self._bias = np.asarray(self.config.attitude_bias)

    @property
    def latency(self) -> float:
        """Total delay [s]: configured latency plus any fault latency."""
        return self.config.attitude_latency + self.extra_latency

    def set_extra_latency(self, seconds: float) -> None:
        """Add ``seconds`` [s] of latency on top of the configured one (a fault)."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"extra latency must be >= 0 s, not {seconds!r}")
        self.extra_latency = float(seconds)

    def push_state(self, time: float, state, acceleration_ned=None) -> None:
        """Record one physics step's true state (the attitude-source interface)."""
        self.push_quaternion(time, state.quaternion)

    def set_gyro_fault(self, kind: str) -> None:
        """An external source does not use the gyro: nothing changes."""

    def push(self, time: float, true_euler) -> None:
        """Record the true attitude (roll, pitch, yaw) [rad] at ``time`` [s] (non-decreasing)."""
        self.push_quaternion(time, euler_to_quaternion(true_euler))

    def push_quaternion(self, time: float, true_quaternion) -> None:
        """Record the true attitude as a quaternion ``[w, x, y, z]`` at ``time`` [s]."""
        time = float(time)
        if self._times and time < self._times[-1]:
            raise ValueError(f"attitude samples must arrive in time order ({time} < {self._times[-1]})")
        q = np.asarray(true_quaternion, dtype=float)
        self._times.append(time)
        self._quaternions.append(q / np.linalg.norm(q))
        self._prune(time)

    def _prune(self, now: float) -> None:
        horizon = now - self.latency - self.history
        cut = bisect.bisect_left(self._times, horizon)
        if cut > 1:
            del self._times[:cut - 1]
            del self._quaternions[:cut - 1]

    def true_delayed_quaternion(self, time: float) -> np.ndarray:
        """The truth at ``time - latency`` (the oldest sample if history does not reach back)."""
        if not self._times:
            raise LookupError("AttitudeSensor.read before any push: no attitude yet")
        target = float(time) - self.latency
        times = self._times
        index = bisect.bisect_right(times, target)
        if index == 0:
            return self._quaternions[0].copy()
        if index == len(times):
            return self._quaternions[-1].copy()
        t0, t1 = times[index - 1], times[index]
        fraction = 0.0 if t1 == t0 else (target - t0) / (t1 - t0)
        return _slerp(self._quaternions[index - 1], self._quaternions[index], fraction)

    def read(self, time: float, extra_latency: float | None = None) -> np.ndarray:
        """The attitude estimate (roll, pitch, yaw) [rad] at ``time`` [s]: delayed + bias + noise.

        ``extra_latency`` [s], when given, is :meth:`set_extra_latency` first (a latency fault).
        """
        if extra_latency is not None:
            self.set_extra_latency(extra_latency)
        rate = self.config.attitude_rate_hz
        if rate > 0.0:              # sample and hold at the source's rate
            time = math.floor(float(time) * rate + 1e-9) / rate
        key = (float(time), self.extra_latency)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1].copy()
        truth = quaternion_to_euler(self.true_delayed_quaternion(time))
        estimate = truth + self._bias + self._noise * self.rng.standard_normal(3)
        estimate[0] = wrap_pi(estimate[0])
        estimate[1] = float(np.clip(estimate[1], -math.pi / 2, math.pi / 2))
        estimate[2] = wrap_pi(estimate[2])
        self._cache = (key, estimate)
        return estimate.copy()

    def read_quaternion(self, time: float, extra_latency: float | None = None) -> np.ndarray:
        """The same estimate as :meth:`read`, as a quaternion ``[w, x, y, z]``."""
        return euler_to_quaternion(self.read(time, extra_latency))


@dataclass
class GyroSensor:
    """Rate gyro with Gaussian noise, constant bias, saturation at its range and run-time faults.

    Faults: ``"stuck"`` holds the last output before the fault onset (the first reading after
    the onset if there was none); ``"dead"`` returns zeros, like a dead IMU reporting 0.

    Parameters
    ----------
    config : SensorConfig
        Noise, bias and the initial fault.
    rng : numpy.random.Generator, optional
        Noise source; by default one seeded from ``config.seed``.
    """

    config: SensorConfig
    rng: np.random.Generator | None = None
    fault: str = field(init=False)
    _last: np.ndarray | None = field(default=None, init=False, repr=False)
    _stuck: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = _rng(self.config, self.rng, 2)
        self._noise = np.asarray(self.config.gyro_noise)
        self._bias = np.asarray(self.config.gyro_bias)
        self.fault = "none"
        self.set_fault(self.config.gyro_fault)

    def set_fault(self, kind: str) -> None:
        """Change the fault state (``"none"``, ``"stuck"``, ``"dead"``); repeating one is a no-op."""
        if kind not in GYRO_FAULTS:
            raise ValueError(f"gyro fault must be one of {GYRO_FAULTS}, not {kind!r}")
        if kind == self.fault:
            return
        self.fault = kind
        self._stuck = None if self._last is None else self._last.copy()

    def read(self, true_rates, time: float | None = None, fault: str | None = None) -> np.ndarray:
        """Measured body rates (3,) [rad/s] for the true rates ``true_rates`` [rad/s] at ``time``.

        ``fault``, when given, is :meth:`set_fault` first (the schedule's current gyro fault).
        """
        if fault is not None:
            self.set_fault(fault)
        if self.fault == "dead":
            return np.zeros(3)
        if self.fault == "stuck" and self._stuck is not None:
            return self._stuck.copy()
        rates = np.asarray(true_rates, dtype=float) + self._bias + self._noise * self.rng.standard_normal(3)
        rates = np.clip(rates, -self.config.gyro_range, self.config.gyro_range)
        if self.fault == "stuck":
            self._stuck = rates.copy()
        self._last = rates
        return rates.copy()
