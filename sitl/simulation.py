"""The vehicle behind the MAVLink server: plant, sensors, faults and autopilot in lockstep.

Pure and driven step by step (no sockets, no clock): :meth:`Simulation.step` advances one physics
step ``dt = 1 / physics_rate_hz`` from simulated time ``t = k dt``::

    fault     = faults.state(t)                     (+ one-shot faults such as "reboot")
    every control period (AUTOPILOT_RATE_HZ):
        gyro      = GyroSensor.read(omega, t)       (fault.gyro_fault: none, stuck, dead)
        estimate  = attitude.read(t)                (+ fault.extra_latency)
        motors    = autopilot.step(t, state, gyro, estimate)   (PX4 or ArduCopter flavour)
    state     = plant.step(state, PlantInput(motors, fault.torque_disturbance), dt)
    attitude.push_state(t + dt, state, acceleration)

``attitude`` is the attitude source (:mod:`sitl.vehicle.attitude_source`): by default PX4's
attitude estimator on the simulated IMU (the IMU sampled at every physics step, the estimator at
250 Hz; the gyro fault reaches it), or an external system (``attitude_source = "external"``).

The autopilot's loops run at :data:`AUTOPILOT_RATE_HZ` (250 Hz: the IMU rate of PX4's SITL
set-ups; its cascade is too costly in Python to run at 1 kHz in real time) and the motor
commands are held in between. Actuator set-points are not delayed by this: the autopilot mixes
them the moment they arrive, as PX4's mixer runs on each ``actuator_controls`` update.

:attr:`Simulation.gyro` and :attr:`Simulation.attitude_estimate` are what the telemetry sends:
read from the sensor models at the current time, once per step, when first asked for.
A ``reboot`` fault with a duration (``reboot@5+2``) keeps the autopilot silent for that long
(:attr:`Simulation.offline`); without one the reboot is instantaneous.
Model-mismatch faults (``mass_scale`` ...) multiply the plant config's factors while active.
``fault.attitude_stalled`` is a telemetry fault: the server stops sending ``ATTITUDE`` and
``ATTITUDE_QUATERNION`` while the autopilot's own estimate carries on.
The real-time pacing around all this is :mod:`sitl.server.mavlink_server`'s job; the offline closed
loop is :mod:`sitl.harness.harness`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ni_mav.control.angles import quaternion_to_rotation
from sitl.server.flavour import flavour_for
from sitl.vehicle.plant import PlantInput
from sitl.vehicle.plants import plant_from_config
from sitl.vehicle.attitude_source import make_attitude_source
from sitl.vehicle.imu import GRAVITY_NED, MAG_FIELD_NED
from sitl.vehicle.sensors import GyroSensor

REBOOT = "reboot"
#: Rate of the emulated autopilot's control loops [Hz].
AUTOPILOT_RATE_HZ = 250.0


class Simulation:
    """Plant + sensor models + fault schedule + emulated autopilot.

    Parameters
    ----------
    config : sitl.config.SitlConfig
        Airframe, plant, sensors, faults and autopilot settings; ``autopilot.flavour`` picks the
        emulated autopilot (:attr:`flavour`, :mod:`sitl.server.flavour`: PX4 or ArduCopter).
    seed : int, optional
        Seed of the sensor noise (overrides ``config.sensors.seed``; runs are reproducible).
    plant : Plant, optional
        Use this plant instead of ``plant_from_config(config.plant, config.airframe)``.
    """

    def __init__(self, config, seed: int | None = None, plant=None) -> None:
        self.config = config
        self.airframe = config.airframe
        if plant is None:
            plant = plant_from_config(config.plant, config.airframe)
        self.plant = plant
        self.physics_rate_hz = float(config.plant.physics_rate_hz)
        self.dt = 1.0 / self.physics_rate_hz
        self.control_every = max(1, int(round(self.physics_rate_hz / AUTOPILOT_RATE_HZ)))
        self.steps = 0
        self.faults = config.faults
        sensors = config.sensors if seed is None else dataclasses.replace(config.sensors, seed=seed)
        self.attitude_sensor = make_attitude_source(sensors, sensors.seed)
        self.gyro_sensor = GyroSensor(sensors)
        self._model_scales = None
        self.flavour = flavour_for(config.autopilot.flavour)
        self.autopilot = self.flavour.make_autopilot(config.airframe, config.autopilot,
                                                     self.physics_rate_hz / self.control_every)
        # What the autopilot has learnt of the real vehicle's hover throttle (PX4's hover-thrust
        # estimator into MPC_THR_HOVER, ArduPilot's MOT_HOVER_LEARN into MOT_THST_HOVER): the
        # plant's, with the mass mismatch of [plant] mass_scale.
        self.autopilot.params.set(self.flavour.hover_parameter,
                                  config.airframe.hover_throttle * config.plant.mass_scale)
        on_ground = config.autopilot.start == "ground"
        self.state = self.plant.initial_state(altitude=config.autopilot.start_altitude,
                                              on_ground=on_ground)
        self.attitude_sensor.push_quaternion(0.0, self.state.quaternion)
        self.acceleration = np.zeros(3)
        self.reboots = 0
        self.down_until = 0.0
        self.fault = self.faults.state(0.0)
        self._gyro = (-1, np.zeros(3))
        self.autopilot.boot(0.0, self.state)

    @property
    def time(self) -> float:
        """Simulated time [s] of the current state (``steps * dt``, no accumulated rounding)."""
        return self.steps * self.dt

    @property
    def motors(self) -> np.ndarray:
        """Motor commands in force, in [0, 1]."""
        return self.autopilot.motors

    @property
    def gyro(self) -> np.ndarray:
        """The gyro model's body rates [rad/s] at the current step."""
        if self._gyro[0] != self.steps:
            reading = self.gyro_sensor.read(self.state.angular_velocity, self.time)
            self._gyro = (self.steps, np.asarray(reading, dtype=float))
        return self._gyro[1]

    @property
    def imu(self) -> tuple:
        """The raw IMU ``(gyro [rad/s], accel [m/s^2], mag [gauss])`` for ``HIGHRES_IMU``: the
        estimator's last sample, or (external attitude source) the gyro model, the true specific
        force and the field, noise-free."""
        raw = getattr(self.attitude_sensor, "raw_imu", None)
        if raw is not None:
            return raw
        rotation_t = quaternion_to_rotation(self.state.quaternion).T
        return (self.gyro, rotation_t @ (self.acceleration - GRAVITY_NED),
                rotation_t @ MAG_FIELD_NED)

    @property
    def attitude_estimate(self) -> np.ndarray:
        """The estimator model's (roll, pitch, yaw) [rad] at the current step."""
        return self.attitude_sensor.read(self.time)

    @staticmethod
    def wall_time() -> float:
        """Unix time [s] for ``SYSTEM_TIME`` (the one clock reading the telemetry needs)."""
        return time.time()

    def step(self) -> list[str]:
        """Advance one physics step; returns the one-shot faults that fired (``["reboot"]``)."""
        t = self.time
        fault = self.fault = self.faults.state(t)
        events = self.faults.pop_oneshots(t)
        fired = [event.kind for event in events]
        for event in events:
            if event.kind == REBOOT:
                self.reboot(down_time=event.duration)
        self._apply_model_scales(fault)
        gyro_fault = fault.gyro_fault if fault.gyro_fault != "none" else self.config.sensors.gyro_fault
        self.gyro_sensor.set_fault(gyro_fault)             # scheduled, else [sensors] gyro_fault
        self.attitude_sensor.set_gyro_fault(gyro_fault)
        self.attitude_sensor.set_extra_latency(fault.extra_latency)
        if self.steps % self.control_every == 0:
            self.autopilot.step(t, self.state, self.gyro, self.attitude_estimate)
        command = PlantInput(motors=self.autopilot.motors,
                             torque_disturbance=np.asarray(fault.torque_disturbance, dtype=float))
        before = self.state
        self.state = self.plant.step(before, command, self.dt)
        self.acceleration = (self.state.velocity - before.velocity) / self.dt
        self.steps += 1
        self.attitude_sensor.push_state(self.time, self.state, self.acceleration)
        return fired

    def _apply_model_scales(self, fault) -> None:
        plant_config = self.config.plant
        scales = (plant_config.mass_scale * fault.mass_scale,
                  plant_config.inertia_scale * fault.inertia_scale,
                  plant_config.motor_lag_scale * fault.motor_lag_scale)
        if scales != self._model_scales and hasattr(self.plant, "set_model_scales"):
            self.plant.set_model_scales(mass_scale=scales[0], inertia_scale=scales[1],
                                        motor_lag_scale=scales[2])
        self._model_scales = scales

    @property
    def offline(self) -> bool:
        """True while the autopilot is rebooting: no telemetry goes out, nothing is received."""
        return self.time < self.down_until

    def reboot(self, down_time: float = 0.0) -> None:
        """Reboot the autopilot now (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN or the reboot fault).

        For ``down_time`` [s] the vehicle is silent (:attr:`offline`) while its loops keep it in
        HOLD; ``time_boot_ms`` counts from the end of the down time.
        """
        self.autopilot.reboot(self.time + down_time, self.state)
        self.down_until = self.time + down_time
        self.reboots += 1
