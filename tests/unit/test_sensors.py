"""Sensor models (sitl.vehicle.sensors): latency in simulated time, noise statistics, gyro faults."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ni_mav.control.angles import quaternion_to_euler, wrap_pi
from sitl.vehicle.sensors import AttitudeSensor, GyroSensor, SensorConfig

RATE = 1000.0


def truth(t: float) -> np.ndarray:
    """A smooth attitude whose yaw crosses +-pi (roll, pitch, yaw) [rad]."""
    return np.array([0.3 * math.sin(2.0 * t), -0.2 * math.cos(1.5 * t), wrap_pi(3.0 + 1.5 * t)])


def fed(config: SensorConfig, until: float = 1.0) -> AttitudeSensor:
    sensor = AttitudeSensor(config)
    for k in range(int(until * RATE) + 1):
        sensor.push(k / RATE, truth(k / RATE))
    return sensor


def test_defaults_are_the_documented_ones():
    config = SensorConfig()
    assert config.attitude_noise == pytest.approx((math.radians(0.1),) * 3)
    assert config.attitude_latency == 0.010 and config.attitude_bias == (0.0, 0.0, 0.0)
    assert config.gyro_noise == (0.14, 0.07, 0.03) and config.gyro_bias == (0.0, 0.0, 0.0)
    assert config.gyro_fault == "none"


@pytest.mark.parametrize("latency", [0.0, 0.010, 0.0125, 0.1])
def test_estimate_is_truth_delayed_by_the_latency(latency):
    sensor = fed(SensorConfig(attitude_noise=0.0, gyro_noise=0.0, attitude_latency=latency))
    for t in (0.3, 0.5004, 0.9):
        error = sensor.read(t) - truth(t - latency)
        error[2] = wrap_pi(error[2])
        assert np.max(np.abs(error)) < 2e-6, t       # slerp between 1 ms samples of a smooth path


def test_fault_latency_adds_to_the_configured_one():
    sensor = fed(dataclasses.replace(SensorConfig.ideal(), attitude_latency=0.01))
    sensor.set_extra_latency(0.05)
    assert sensor.latency == pytest.approx(0.06)
    error = sensor.read(0.8) - truth(0.74)
    assert np.max(np.abs(wrap_pi(error))) < 2e-6
    assert np.allclose(sensor.read(0.8, extra_latency=0.0), truth(0.79), atol=2e-6)
    with pytest.raises(ValueError):
        sensor.set_extra_latency(-0.1)


def test_estimate_before_enough_history_is_the_oldest_sample_and_none_is_an_error():
    sensor = AttitudeSensor(SensorConfig.ideal())
    with pytest.raises(LookupError):
        sensor.read(0.0)
    sensor = AttitudeSensor(dataclasses.replace(SensorConfig.ideal(), attitude_latency=0.5))
    sensor.push(0.0, [0.1, 0.2, 0.3])
    sensor.push(0.1, [0.2, 0.2, 0.3])
    assert np.allclose(sensor.read(0.2), [0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        sensor.push(0.05, [0.0, 0.0, 0.0])


def test_noise_and_bias_statistics():
    noise = np.radians([0.1, 0.2, 0.5])
    bias = np.radians([1.0, -0.5, 0.2])
    sensor = AttitudeSensor(SensorConfig(attitude_noise=tuple(noise), attitude_bias=tuple(bias),
                                         attitude_latency=0.0, seed=7))
    errors = []
    for k in range(5000):
        t = k / RATE
        sensor.push(t, truth(t))
        errors.append(wrap_pi(sensor.read(t) - truth(t)))
    errors = np.array(errors)
    assert np.allclose(errors.std(axis=0), noise, rtol=0.10)
    assert np.all(np.abs(errors.mean(axis=0) - bias) < 4 * noise / math.sqrt(len(errors)))


def test_yaw_stays_wrapped_and_reads_at_one_time_agree():
    sensor = AttitudeSensor(SensorConfig(attitude_bias=(0.0, 0.0, 0.2), attitude_latency=0.0, seed=3))
    sensor.push(0.0, [0.0, 0.0, math.pi - 0.05])
    estimate = sensor.read(0.0)
    assert -math.pi < estimate[2] <= math.pi and estimate[2] < 0
    assert np.allclose(quaternion_to_euler(sensor.read_quaternion(0.0)), estimate)
    assert np.array_equal(sensor.read(0.0), estimate)           # same time, same estimate


def test_seed_makes_runs_reproducible():
    def readings(seed):
        sensor = AttitudeSensor(SensorConfig(seed=seed))
        sensor.push(0.0, [0.0, 0.0, 0.0])
        return np.array([sensor.read(k * 0.004) for k in range(10)])
    assert np.array_equal(readings(1), readings(1))
    assert not np.allclose(readings(1), readings(2))


def test_gyro_noise_and_bias_statistics():
    config = SensorConfig(gyro_noise=(0.14, 0.07, 0.03), gyro_bias=(0.01, -0.02, 0.005), seed=11)
    gyro = GyroSensor(config)
    rates = np.array([0.5, -1.0, 2.0])
    errors = np.array([gyro.read(rates, k / RATE) - rates for k in range(5000)])
    assert np.allclose(errors.std(axis=0), config.gyro_noise, rtol=0.10)
    assert np.all(np.abs(errors.mean(axis=0) - config.gyro_bias) < 4 * 0.14 / math.sqrt(len(errors)))


def test_gyro_stuck_holds_the_value_at_onset_and_dead_reads_zero():
    gyro = GyroSensor(SensorConfig(seed=5))
    last = gyro.read([1.0, 2.0, 3.0], 0.0)
    gyro.set_fault("stuck")
    assert np.array_equal(gyro.read([-5.0, 0.0, 9.0], 0.001), last)
    assert np.array_equal(gyro.read([7.0, 7.0, 7.0], 0.002), last)
    assert np.array_equal(gyro.read([1.0, 1.0, 1.0], 0.003, fault="dead"), np.zeros(3))
    live = gyro.read([1.0, 1.0, 1.0], 0.004, fault="none")
    assert np.all(np.abs(live - 1.0) < 1.0) and not np.array_equal(live, last)
    with pytest.raises(ValueError):
        gyro.set_fault("melted")


def test_gyro_stuck_from_the_start_holds_the_first_reading():
    gyro = GyroSensor(SensorConfig(gyro_fault="stuck", seed=2))
    first = gyro.read([0.3, 0.0, 0.0], 0.0)
    assert np.array_equal(gyro.read([2.0, 2.0, 2.0], 0.1), first)


@pytest.mark.parametrize("changes", [{"attitude_noise": -0.1}, {"gyro_noise": (0.1, 0.2)},
                                     {"attitude_latency": -0.01}, {"gyro_fault": "flaky"},
                                     {"attitude_bias": (0.0, math.nan, 0.0)}, {"seed": 1.5}])
def test_config_validation(changes):
    with pytest.raises(ValueError):
        SensorConfig(**changes)


def test_scalar_noise_is_used_on_every_axis():
    assert SensorConfig(attitude_noise=0.01, gyro_noise=0.2).gyro_noise == (0.2, 0.2, 0.2)
    assert SensorConfig(attitude_noise=0.01).attitude_noise == (0.01, 0.01, 0.01)
