"""Offline closed loop in simulated time: a controller, a plant and the sensor model, no sockets.

The same law and the same plant as the MAVLink SITL, stepped as fast as Python allows, for
benchmarks, tuning and Monte Carlo work. One controller sample ``k`` (period ``T = 1/rate_hz``)::

    t_k = k T
    estimate  = attitude.read(t_k)             the attitude source (sitl.vehicle.attitude_source):
                                               PX4's estimator on the simulated IMU, or an
                                               external one (noise, bias, latency); + fault extra
                                               latency; a stalled stream repeats the last estimate
    torque_k  = controller.update(estimate, reference(t_k))          NI law: never a gyro
              | controller.update(estimate, reference(t_k), gyro)    baselines with uses_gyro
    controls  = clip(C^-1 torque, -1, 1), thrust = m g / (cos roll cos pitch)   (C: the mixer's
                                               control effectiveness, Airframe)
    applied   = controls of sample k - compute_delay_samples        (the service's compute delay)
    motors    = airframe.allocate_normalised(applied)                held (ZOH) over [t_k, t_k+1)
    plant.step(...) n_sub times with dt = T / n_sub, fault torque disturbance added;
                                               attitude.push_state(...) after each (the IMU)

Faults (:mod:`sitl.vehicle.faults`) that have a meaning without a link act as in the SITL: torque
disturbances (evaluated at every physics step), estimator latency, attitude stalls (the
controller keeps the last estimate), gyro faults, model-scale changes. Link faults (packet loss,
link latency) and reboots need the MAVLink server and are ignored here.

This is exactly the service's actuator path (``SET_ACTUATOR_CONTROL_TARGET`` into the PX4 mixer).
The ``rates`` path (:class:`RateSetpointAdapter`) instead holds a body-rate set-point and closes
an emulated autopilot rate loop on the gyro at its own rate inside the physics sub-steps, as PX4
does with ``SET_ATTITUDE_TARGET`` body rates.

All angles rad, rates rad/s, torques N m, times s.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np

from ni_mav.airframe import Airframe, as_control_effectiveness
from ni_mav.bench import metrics
from ni_mav.control.angles import wrap_pi
from sitl.vehicle.faults import FaultSchedule
from sitl.vehicle.plant import PlantInput, VehicleState
from sitl.harness.scenarios import AXES, Scenario
from sitl.vehicle.attitude_source import make_attitude_source
from sitl.vehicle.sensors import GyroSensor, SensorConfig

#: Tilt beyond which a run counts as diverged and stops [rad].
DIVERGENCE_TILT = math.radians(80.0)
#: Body rate beyond which a run counts as diverged and stops [rad/s].
DIVERGENCE_RATE = 30.0
#: Largest tilt the hover thrust compensates for (``1 / cos`` grows without bound) [rad].
MAX_TILT_COMPENSATION = math.radians(60.0)
#: Disturbance runs: ``late_error`` is the largest error from this long after the event on [s].
LATE_ERROR_AFTER_S = 2.0
#: Start height of offline runs [m]: high enough that no run reaches the ground.
START_ALTITUDE = 100.0


# ------------------------------------------------------------------------------------- trace
@dataclass
class Trace:
    """Everything recorded at the controller sample instants ``t_k`` of one run.

    Attributes
    ----------
    t : numpy.ndarray, shape (N,)
        Sample times [s].
    reference : numpy.ndarray, shape (N, 3)
        Reference (roll, pitch, yaw) [rad].
    attitude_true : numpy.ndarray, shape (N, 3)
        True attitude of the plant at ``t_k`` [rad].
    attitude_measured : numpy.ndarray, shape (N, 3)
        The estimate the controller received at ``t_k`` [rad].
    torque_cmd : numpy.ndarray, shape (N, 3)
        Body torque the controller computed at ``t_k`` [N m] (rates path: the NI torque).
    torque_applied : numpy.ndarray, shape (N, 3)
        Body torque the mixer realised over ``[t_k, t_k+1)`` [N m]: after the compute delay, the
        normalised clip and the allocation's saturation (``B f``).
    motors : numpy.ndarray, shape (N, 4)
        Motor commands over ``[t_k, t_k+1)``, in [0, 1].
    rates_true : numpy.ndarray, shape (N, 3)
        True body rates at ``t_k`` [rad/s].
    saturated : numpy.ndarray, shape (N, 3) of bool
        The controller's clip, the normalised clip or the allocator limited that axis.
    disturbance : numpy.ndarray, shape (N, 3)
        External body torque at ``t_k`` [N m].
    torque_limit : numpy.ndarray, shape (3,)
        The tightest torque limit of the path (controller clip or ``torque_scale``) [N m].
    scenario : Scenario
        What was flown.
    rate_hz, physics_rate_hz : float
        Controller rate and the physics rate actually used [Hz].
    compute_delay_samples : int
        Samples between a measurement and the torque it produces taking effect.
    inertia : tuple of float
        Nominal principal inertia of the airframe [kg m^2] (for the time-optimal bound).
    motor_lag : float
        Nominal motor time constant [s] (for the time-optimal bound).
    diverged : bool
        The run stopped early: tilt beyond :data:`DIVERGENCE_TILT`, rates beyond
        :data:`DIVERGENCE_RATE`, a crash or a non-finite state.
    wall_time : float
        Wall-clock seconds the run took (for reports only).
    """

    t: np.ndarray
    reference: np.ndarray
    attitude_true: np.ndarray
    attitude_measured: np.ndarray
    torque_cmd: np.ndarray
    torque_applied: np.ndarray
    motors: np.ndarray
    rates_true: np.ndarray
    saturated: np.ndarray
    disturbance: np.ndarray
    torque_limit: np.ndarray
    scenario: Scenario
    rate_hz: float
    physics_rate_hz: float
    compute_delay_samples: int
    inertia: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    motor_lag: float = 0.0
    diverged: bool = False
    wall_time: float = 0.0

    ARRAYS = ("t", "reference", "attitude_true", "attitude_measured", "torque_cmd",
              "torque_applied", "motors", "rates_true", "saturated", "disturbance")

    @property
    def error(self) -> np.ndarray:
        """True tracking error ``attitude_true - reference``, yaw wrapped [rad], shape (N, 3)."""
        error = self.attitude_true - self.reference
        error[:, 2] = wrap_pi(error[:, 2])
        return error

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        simulated = self.t[-1] + 1.0 / self.rate_hz if len(self.t) else 0.0
        return simulated / self.wall_time if self.wall_time > 0 else math.inf

    def axis_signals(self, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(reference, true, measured) of one axis as continuous curves [rad].

        Yaw is unwrapped: the reference by :func:`numpy.unwrap`, the attitudes as the reference
        plus their wrapped error, so a turn across +-180 deg stays a 20 deg turn on a plot.
        """
        reference = self.reference[:, axis]
        if axis != 2:
            return reference, self.attitude_true[:, axis], self.attitude_measured[:, axis]
        reference = np.unwrap(reference)
        return (reference, reference + wrap_pi(self.attitude_true[:, 2] - reference),
                reference + wrap_pi(self.attitude_measured[:, 2] - reference))

    def metrics(self, axis: int | None = None) -> "RunMetrics":
        """Metrics of one axis (default: the scenario's), see :class:`RunMetrics`."""
        return RunMetrics.of(self, self.scenario.axis if axis is None else axis)

    def to_npz(self, path: str | Path) -> Path:
        """Save every array plus the run's metadata to a compressed ``.npz`` file."""
        path = Path(path)
        meta = {"scenario": self.scenario.name, "axis": self.scenario.axis,
                "kind": self.scenario.kind, "event_time": self.scenario.event_time,
                "rate_hz": self.rate_hz, "physics_rate_hz": self.physics_rate_hz,
                "compute_delay_samples": self.compute_delay_samples,
                "diverged": self.diverged, "torque_limit": self.torque_limit}
        np.savez_compressed(path, **{name: getattr(self, name) for name in self.ARRAYS}, **meta)
        return path


# ----------------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class RunMetrics:
    """Metrics of one axis of a run, from the true attitude (with :mod:`ni_mav.bench.metrics`).

    Everything is measured from the scenario's ``event_time`` on. Angles rad, times s, torques
    N m (of the axis' commanded torque); ``None`` where a metric does not apply or did not happen.

    * ``step`` scenarios: :func:`ni_mav.bench.metrics.step_metrics` -- 10-90 % rise, 2 % settling,
      overshoot (fraction of the step), steady-state error (mean of the last 10 %), RMS error,
      and the time-optimal bound for the axis' inertia, torque limit and motor lag.
    * ``tracking``: RMS and peak of the error; no step times, no steady state.
    * ``disturbance``: peak deviation, steady-state error (mean of the last 10 %), as
      ``settling_time`` the time after which ``|e - e_ss|`` stays within 2 % of the peak deviation,
      and ``late_error`` the largest ``|e|`` from :data:`LATE_ERROR_AFTER_S` after the event on.
    * ``hold`` (every axis other than the scenario's): peak, RMS and steady-state error of the
      regulation, i.e. how much the manoeuvre disturbed it.
    """

    axis: str
    kind: str
    rise_time: float | None
    settling_time: float | None
    overshoot: float | None
    steady_state_error: float | None
    rms_error: float | None
    peak_error: float | None
    peak_torque: float | None
    time_in_saturation: float | None
    control_effort: float | None
    diverged: bool
    time_optimal_bound: float | None = None
    settling_ratio: float | None = None
    late_error: float | None = None

    def to_dict(self) -> dict:
        """Plain, JSON-ready dictionary."""
        return {name: (float(value) if isinstance(value, (float, np.floating)) else value)
                for name, value in ((f.name, getattr(self, f.name)) for f in fields(self))}

    @classmethod
    def of(cls, trace: "Trace", axis: int) -> "RunMetrics":
        """Compute the metrics of ``axis`` (0 roll, 1 pitch, 2 yaw) of ``trace``."""
        kind = trace.scenario.kind if axis == trace.scenario.axis else "hold"
        start = int(np.searchsorted(trace.t, trace.scenario.event_time - 1e-9))
        reference, true, _ = trace.axis_signals(axis)
        t, y, r = trace.t[start:], true[start:], reference[start:]
        torque = trace.torque_cmd[start:, axis]
        if t.size < 2:
            return cls._stopped(axis, kind)
        common = dict(axis=AXES[axis], kind=kind,
                      peak_torque=metrics.peak_abs(torque),
                      time_in_saturation=metrics.time_in_saturation(t, torque,
                                                                    trace.torque_limit[axis]),
                      control_effort=metrics.control_effort(t, torque))
        if kind == "step":
            return cls._step(trace, axis, t, y, r, torque, common)
        error = y - r
        peak = float(np.max(np.abs(error)))
        diverged = trace.diverged or not np.all(np.isfinite(y)) or peak > math.pi
        if kind == "tracking":
            return cls(rise_time=None, settling_time=None, overshoot=None, steady_state_error=None,
                       rms_error=metrics.rms_error(t, y, r), peak_error=peak, diverged=diverged,
                       **common)
        steady = metrics.steady_state_error(t, y, r)
        recovery = _recovery_time(t, error, steady, peak) if kind == "disturbance" else None
        late = t >= t[0] + LATE_ERROR_AFTER_S
        late_error = (float(np.max(np.abs(error[late])))
                      if kind == "disturbance" and late.any() else None)
        return cls(rise_time=None, settling_time=recovery,
                   overshoot=None, steady_state_error=steady, rms_error=metrics.rms_error(t, y, r),
                   peak_error=peak, diverged=diverged, late_error=late_error, **common)

    @classmethod
    def _step(cls, trace, axis, t, y, r, torque, common) -> "RunMetrics":
        step = metrics.step_metrics(t, y, r, torque=torque, torque_limit=trace.torque_limit[axis],
                                    inertia=trace.inertia[axis], motor_lag=trace.motor_lag)
        return cls(rise_time=step.rise_time, settling_time=step.settling_time,
                   overshoot=step.overshoot, steady_state_error=step.steady_state_error,
                   rms_error=step.rms_error, peak_error=float(np.max(np.abs(y - r))),
                   diverged=trace.diverged or step.diverged,
                   time_optimal_bound=step.time_optimal_bound, settling_ratio=step.settling_ratio,
                   **common)

    @classmethod
    def _stopped(cls, axis: int, kind: str) -> "RunMetrics":
        return cls(axis=AXES[axis], kind=kind, rise_time=None, settling_time=None,
                   overshoot=None, steady_state_error=None, rms_error=None, peak_error=None,
                   peak_torque=None, time_in_saturation=None, control_effort=None, diverged=True)


def _recovery_time(t: np.ndarray, error: np.ndarray, steady: float, peak: float,
                   band: float = metrics.SETTLING_BAND) -> float | None:
    """Time from ``t[0]`` after which ``|error - steady| <= band * peak`` for good [s]."""
    outside = np.flatnonzero(np.abs(error - steady) > band * peak)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    return None if last == t.size - 1 else float(t[last + 1] - t[0])


# ------------------------------------------------------------------------------- rates path
class RateSetpointAdapter:
    """The NI law flying through an autopilot rate loop (``output.mode = "rates"``).

    ``omega_sp = clip((C^-1 tau_NI) / rate_loop_p, +-max_rate)`` (``C`` the airframe's control
    effectiveness): the body-rate
    set-point for which the autopilot's rate P term asks for the NI torque at zero rate
    (the service's rates encoder). The NI law itself still sees attitude only; the emulated
    autopilot rate loop (``rate_control``, e.g. PX4's
    :class:`ni_mav.control.px4_cascade.RateControl`)
    closes the loop on the gyro inside :func:`run_closed_loop`, at its own rate.

    Parameters
    ----------
    ni_controller : NIAttitudeController
        The attitude law; ``update(attitude, reference)`` only.
    torque_scale : array_like, shape (3,) or (3, 3)
        ``Airframe.control_effectiveness`` [N m per unit normalised torque], or its diagonal.
    rate_loop_p : array_like, shape (3,)
        The autopilot's rate-loop P [normalised torque per rad/s].
    max_rate : array_like, shape (3,)
        Clip of the rate set-points [rad/s].
    rate_control : object
        ``update(rate_setpoint [rad/s], gyro [rad/s]) -> normalised torque``, ``reset()``,
        ``rate_hz``.
    """

    output = "rates"
    uses_gyro = False      # the NI part never does; the autopilot's rate loop is the harness's

    def __init__(self, ni_controller, torque_scale, rate_loop_p, max_rate, rate_control) -> None:
        self.ni = ni_controller
        self.torque_to_controls = np.linalg.inv(as_control_effectiveness(torque_scale))
        self.rate_loop_p = np.broadcast_to(np.asarray(rate_loop_p, dtype=float), (3,)).copy()
        self.max_rate = np.broadcast_to(np.asarray(max_rate, dtype=float), (3,)).copy()
        self.rate_control = rate_control
        self.rate_hz = ni_controller.rate_hz
        self.torque_limit = getattr(ni_controller, "torque_limit", None)
        self.last_torque = np.zeros(3)

    @classmethod
    def px4(cls, ni_controller, airframe: Airframe, rate_loop_p=(0.15, 0.15, 0.2),
            max_rate=np.deg2rad((220.0, 220.0, 200.0)), rate_loop_hz: float = 1000.0,
            **rate_gains) -> "RateSetpointAdapter":
        """With PX4's rate loop (``MC_*RATE_P/I/D``, ``MC_*RATE_MAX`` defaults) at ``rate_loop_hz``."""
        from ni_mav.control.px4_cascade import RateControl

        rate_control = RateControl(rate_loop_hz, gain_p=rate_loop_p, **rate_gains)
        return cls(ni_controller, airframe.control_effectiveness, rate_loop_p, max_rate,
                   rate_control)

    @classmethod
    def through(cls, ni_controller, airframe: Airframe, rate_loop, max_rate,
                physics_rate_hz: float = 1000.0, service_rate_p=None) -> "RateSetpointAdapter":
        """Through an autopilot's rate loop as a :class:`ni_mav.analysis.rate_loop.RateLoop` says
        it is (PX4 or ArduPilot; :class:`sitl.harness.autopilot_rate_loop.AutopilotRateLoop`),
        the set-points scaled as the service scales them: by that autopilot's mixer units and
        ``service_rate_p`` (default the loop's ``K P``)."""
        from sitl.harness.autopilot_rate_loop import AutopilotRateLoop

        rate_control = AutopilotRateLoop(rate_loop, airframe, physics_rate_hz)
        rate_p = rate_loop.proportional if service_rate_p is None else service_rate_p
        return cls(ni_controller, rate_control.effectiveness, rate_p, max_rate, rate_control)

    def update(self, attitude, reference) -> np.ndarray:
        """NI torque -> body-rate set-point [rad/s]."""
        self.last_torque = self.ni.update(attitude, reference)
        normalised = self.torque_to_controls @ self.last_torque
        return np.clip(normalised / self.rate_loop_p, -self.max_rate, self.max_rate)

    def reset(self) -> None:
        """Reset the NI filter and the rate loop."""
        self.ni.reset()
        self.rate_control.reset()
        self.last_torque = np.zeros(3)

    def status(self) -> dict:
        """The NI law's status plus the rate loop's."""
        return {**self.ni.status(), "rate_loop": self.rate_control.status()}


# ------------------------------------------------------------------------------- the loop
@dataclass
class _Recorder:
    """Preallocated arrays, one row per controller sample."""

    n: int
    arrays: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        shapes = {"t": (), "reference": (3,), "attitude_true": (3,), "attitude_measured": (3,),
                  "torque_cmd": (3,), "torque_applied": (3,), "motors": (4,), "rates_true": (3,),
                  "disturbance": (3,)}
        self.arrays = {name: np.zeros((self.n, *shape)) for name, shape in shapes.items()}
        self.arrays["saturated"] = np.zeros((self.n, 3), dtype=bool)

    def trimmed(self, count: int) -> dict:
        return {name: array[:count] for name, array in self.arrays.items()}


def run_closed_loop(controller, plant, airframe: Airframe, scenario: Scenario,
                    sensors: SensorConfig | None = None, faults: FaultSchedule | None = None,
                    rate_hz: float | None = None, physics_rate_hz: float = 1000.0,
                    duration: float | None = None, thrust: str | float = "hover",
                    seed: int | None = None,
                    compute_delay_samples: int = 1,
                    progress: Callable[[float], None] | None = None) -> Trace:
    """Fly ``scenario`` with ``controller`` on ``plant`` in simulated time.

    Parameters
    ----------
    controller : object
        ``update(attitude, reference) -> body torque [N m]`` (the NI law), or with
        ``uses_gyro = True`` ``update(attitude, reference, gyro=...)`` (baselines), or a
        :class:`RateSetpointAdapter` (``output = "rates"``). Must have ``rate_hz``; it is reset
        before the run.
    plant : Plant or str
        A plant object, or a kind for :func:`sitl.vehicle.plants.make_plant` (``"builtin"``, ``"jsbsim"``,
        ``"paper"``), which is then built with the scenario's plant overrides.
        A plant object is used as given (reusing one saves its set-up in batches); it must
        already have the scenario's overrides (checked where the plant exposes them).
    airframe : Airframe
        The *nominal* airframe of the service: torque scale, hover thrust and allocation.
    scenario : Scenario
        Reference, initial attitude, duration, faults, sensor and rate overrides.
    sensors : SensorConfig, optional
        The base sensor model (default :meth:`SensorConfig.ideal`: no noise, bias or latency);
        the scenario's overrides apply on top.
    faults : FaultSchedule, optional
        Extra fault events, added to the scenario's.
    rate_hz : float, optional
        Controller rate [Hz]; default the scenario's override or ``controller.rate_hz``. It must
        equal ``controller.rate_hz`` (the discrete law is designed for its period).
    physics_rate_hz : float
        Nominal physics rate [Hz]; each control period is split into
        ``n_sub = max(1, round(physics_rate_hz / rate_hz))`` equal steps so that sample
        instants fall exactly on physics steps.
    duration : float, optional
        Simulated time [s]; default the scenario's.
    thrust : "hover" or float
        ``"hover"``: ``m g / (cos roll cos pitch)`` from the estimate (tilt compensation capped at
        :data:`MAX_TILT_COMPENSATION`); a number: fixed normalised collective in [0, 1].
    seed : int, optional
        Seed of the sensor noise (default ``sensors.seed``); a run is reproducible. Attitude and
        gyro noise are separate streams, so every controller sees the same attitude noise.
    compute_delay_samples : int
        The torque computed at sample ``k`` takes effect at sample ``k + compute_delay_samples``
        (1, like the real service: compute after the sample arrives, send, the mixer applies it).
    progress : callable, optional
        Called with the completed fraction in [0, 1] about every 1 % of the run.

    Returns
    -------
    Trace
    """
    started = time.perf_counter()
    loop = _ClosedLoop(controller, _resolve_plant(plant, airframe, scenario), airframe, scenario,
                       scenario.apply_sensors(sensors or SensorConfig.ideal()),
                       _combined_faults(scenario, faults),
                       _resolve_rate(controller, scenario, rate_hz), physics_rate_hz,
                       thrust, seed, compute_delay_samples)
    samples = int(round((scenario.duration if duration is None else duration) * loop.rate_hz))
    recorded, diverged = loop.run(samples, progress)
    return Trace(**recorded, torque_limit=loop.torque_limit, scenario=scenario,
                 inertia=tuple(airframe.inertia), motor_lag=airframe.motor_time_constant,
                 rate_hz=loop.rate_hz, physics_rate_hz=loop.rate_hz * loop.n_sub,
                 compute_delay_samples=compute_delay_samples, diverged=diverged,
                 wall_time=time.perf_counter() - started)


def run_batch(jobs, processes: int | None = None) -> list[Trace]:
    """Many :func:`run_closed_loop` calls, spread over worker processes (benchmarks, tuning).

    Parameters
    ----------
    jobs : iterable of dict
        Keyword arguments of :func:`run_closed_loop`, one dict per run. Everything in them must
        pickle: pass plants by kind (``plant="jsbsim"``), not as objects, and no ``progress``.
    processes : int, optional
        Worker processes; default one per CPU (at most one per job). ``1`` runs in this process.

    Returns
    -------
    list of Trace
        In the order of ``jobs``.
    """
    jobs = [dict(job) for job in jobs]
    workers = min(len(jobs), processes or os.cpu_count() or 1)
    if workers <= 1:
        return [run_closed_loop(**job) for job in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_run_job, jobs))


def _run_job(job: dict) -> Trace:
    return run_closed_loop(**job)


def _resolve_plant(plant, airframe: Airframe, scenario: Scenario):
    if isinstance(plant, str):
        from sitl.vehicle.plants import make_plant

        return make_plant(plant, airframe, **scenario.plant)
    for key, wanted in scenario.plant.items():
        actual = getattr(plant, key, wanted)
        if actual != wanted:
            raise ValueError(f"scenario {scenario.name!r} asks for {key} = {wanted!r} but the plant "
                             f"given has {actual!r}; pass the plant kind (e.g. 'builtin') or "
                             "build it with make_plant(kind, airframe, **scenario.plant)")
    return plant


def _resolve_rate(controller, scenario: Scenario, rate_hz: float | None) -> float:
    wanted = rate_hz if rate_hz is not None else (scenario.rate_hz or controller.rate_hz)
    if not math.isclose(wanted, controller.rate_hz, rel_tol=1e-9):
        raise ValueError(f"the controller was built for {controller.rate_hz:g} Hz but the run asks "
                         f"for {wanted:g} Hz (scenario {scenario.name!r}); build it at that rate")
    return float(wanted)


def _combined_faults(scenario: Scenario, extra: FaultSchedule | None) -> FaultSchedule | None:
    events = list(scenario.faults) + (list(extra.events) if extra is not None else [])
    return FaultSchedule(events) if events else None


class _ClosedLoop:
    """The state of one run; :meth:`run` steps it through all samples."""

    def __init__(self, controller, plant, airframe, scenario, sensor_config, schedule, rate_hz,
                 physics_rate_hz, thrust, seed, delay) -> None:
        if delay < 0 or int(delay) != delay:
            raise ValueError(f"compute_delay_samples must be a non-negative integer, got {delay}")
        self.controller, self.plant, self.airframe = controller, plant, airframe
        self.scenario, self.schedule, self.thrust = scenario, schedule, thrust
        self.rate_hz = rate_hz
        self.n_sub = max(1, int(round(physics_rate_hz / rate_hz)))
        self.dt = 1.0 / (rate_hz * self.n_sub)
        seed = sensor_config.seed if seed is None else int(seed)
        # Separate noise streams: the attitude noise is the same whether or not a gyro is read,
        # so a gyro baseline and the NI law see identical attitude estimates for one seed.
        self.attitude_sensor = make_attitude_source(sensor_config, seed)
        self.gyro_sensor = GyroSensor(sensor_config, np.random.default_rng([seed, 2]))
        self.is_rates = getattr(controller, "output", "torque") == "rates"
        self.inner_every = self._inner_loop_divider() if self.is_rates else 0
        self.effectiveness_torque = airframe.effectiveness[1:] * airframe.max_rotor_thrust
        self.torque_scale = airframe.torque_scale            # properties recompute: cache them
        self.effectiveness = airframe.control_effectiveness
        self.torque_to_controls = np.linalg.inv(self.effectiveness)
        self.hover_throttle = airframe.hover_throttle
        self.torque_limit = self._path_torque_limit()
        hold = np.append(np.zeros(3), self._collective(np.asarray(scenario.initial_euler)))
        self.pending = deque([hold] * int(delay))
        self.applied = hold
        self.estimate = None
        self.gyro_fault = sensor_config.gyro_fault
        self.base_scales = {name: getattr(plant, name, 1.0)
                            for name in ("mass_scale", "inertia_scale", "motor_lag_scale")}
        self.scales = dict(self.base_scales)

    def _inner_loop_divider(self) -> int:
        inner_hz = self.controller.rate_control.rate_hz
        every = max(1, int(round(1.0 / (inner_hz * self.dt))))
        if not math.isclose(every * self.dt * inner_hz, 1.0, rel_tol=0.02):
            raise ValueError(f"the rate loop's {inner_hz:g} Hz does not fit the physics step "
                             f"{self.dt:g} s; choose physics_rate_hz as a multiple of it")
        return every

    def _path_torque_limit(self) -> np.ndarray:
        limit = getattr(self.controller, "torque_limit", None)
        scale = self.torque_scale
        return scale.copy() if limit is None else np.minimum(np.broadcast_to(limit, (3,)), scale)

    # ----------------------------------------------------------------------- one sample
    def run(self, samples: int, progress) -> tuple[dict, bool]:
        try:
            return self._run(samples, progress)
        finally:                    # a reused plant must not keep a fault's model scales
            if self.scales != self.base_scales:
                self.plant.set_model_scales(**self.base_scales)

    def _run(self, samples: int, progress) -> tuple[dict, bool]:
        self.controller.reset()
        state = self.plant.initial_state(altitude=START_ALTITUDE,
                                         euler=tuple(self.scenario.initial_euler))
        self.attitude_sensor.push_quaternion(state.time, state.quaternion)
        recorder = _Recorder(samples)
        every = max(1, samples // 100)
        for k in range(samples):
            t = k / self.rate_hz
            state = self._sample(k, t, state, recorder.arrays)
            if _diverged(state):
                return recorder.trimmed(k + 1), True
            if progress is not None and (k + 1) % every == 0:
                progress((k + 1) / samples)
        return recorder.trimmed(samples), False

    def _sample(self, k: int, t: float, state: VehicleState, out: dict) -> VehicleState:
        fault = self.schedule.state(t) if self.schedule is not None else None
        self._apply_model_scales(fault)
        estimate = self._read_attitude(t, fault)
        reference = np.asarray(self.scenario.reference(t), dtype=float)
        command = self._controller_output(estimate, reference, state, t, fault)
        self.pending.append(self._encode(command, estimate))
        self.applied = self.pending.popleft()
        out["t"][k] = t
        out["reference"][k] = reference
        out["attitude_true"][k] = state.euler
        out["attitude_measured"][k] = estimate
        out["rates_true"][k] = state.angular_velocity
        out["torque_cmd"][k] = self.controller.last_torque if self.is_rates else command
        out["disturbance"][k] = _disturbance(fault)
        return self._advance(k, t, state, out)

    def _read_attitude(self, t: float, fault) -> np.ndarray:
        if fault is not None and fault.attitude_stalled and self.estimate is not None:
            return self.estimate
        if fault is not None:
            self.attitude_sensor.set_extra_latency(fault.extra_latency)
            self.attitude_sensor.set_gyro_fault(self._gyro_fault(fault))
        self.estimate = self.attitude_sensor.read(t)
        return self.estimate

    def _controller_output(self, estimate, reference, state, t, fault) -> np.ndarray:
        if getattr(self.controller, "uses_gyro", False):
            gyro = self._read_gyro(state, t, fault)
            return np.asarray(self.controller.update(estimate, reference, gyro=gyro), dtype=float)
        return np.asarray(self.controller.update(estimate, reference), dtype=float)

    def _read_gyro(self, state, t, fault) -> np.ndarray:
        if fault is not None:
            self.gyro_sensor.set_fault(self._gyro_fault(fault))
        return self.gyro_sensor.read(state.angular_velocity, t)

    def _gyro_fault(self, fault) -> str:
        """A scheduled gyro fault, else the sensor config's own."""
        return fault.gyro_fault if fault.gyro_fault != "none" else self.gyro_fault

    def _apply_model_scales(self, fault) -> None:
        """Scheduled model-mismatch faults (``inertia_scale``...) on top of the plant's own."""
        if fault is None or not hasattr(self.plant, "set_model_scales"):
            return
        scales = {name: self.base_scales[name] * value
                  for name, value in fault.model_scales.items()}
        if scales != self.scales:
            self.plant.set_model_scales(**scales)
            self.scales = scales

    def _encode(self, command: np.ndarray, estimate: np.ndarray) -> np.ndarray:
        """Controller output -> what the link carries: normalised torque or a rate set-point,
        plus the normalised collective."""
        thrust = self._collective(estimate)
        if self.is_rates:
            return np.append(command, thrust)
        return np.append(np.clip(self.torque_to_controls @ command, -1.0, 1.0), thrust)

    def _collective(self, estimate: np.ndarray) -> float:
        if self.thrust != "hover":
            return float(np.clip(float(self.thrust), 0.0, 1.0))
        tilt_cos = max(math.cos(estimate[0]) * math.cos(estimate[1]),
                       math.cos(MAX_TILT_COMPENSATION))
        return float(np.clip(self.hover_throttle / tilt_cos, 0.0, 1.0))

    # ----------------------------------------------------------------------- physics
    def _advance(self, k, t, state, out) -> VehicleState:
        motors = None if self.is_rates else self._mix(self.applied, k, out)
        for sub in range(self.n_sub):
            t_sub = t + sub * self.dt
            if self.is_rates and sub % self.inner_every == 0:
                motors = self._rate_loop(state, t_sub, k if sub == 0 else None, out)
            disturbance = self._physics_disturbance(t_sub)
            command = PlantInput(motors=motors, torque_disturbance=disturbance)
            before = state
            state = self.plant.step(before, command, self.dt)
            self.attitude_sensor.push_state(state.time, state,
                                            (state.velocity - before.velocity) / self.dt)
        return state

    def _rate_loop(self, state, t, k, out) -> np.ndarray:
        fault = self.schedule.state(t) if self.schedule is not None else None
        gyro = self._read_gyro(state, t, fault)
        rate_control = self.controller.rate_control
        if getattr(rate_control, "uses_attitude", False):      # ArduPilot's rate input
            normalised = rate_control.update(self.applied[:3], gyro, state.quaternion)
        else:
            normalised = rate_control.update(self.applied[:3], gyro)
        controls = np.append(np.clip(normalised, -1.0, 1.0), self.applied[3])
        return self._mix(controls, k, out)

    def _mix(self, controls: np.ndarray, k, out) -> np.ndarray:
        scale = self.scenario.torque_scale
        if scale != 1.0:             # the vehicle's torque per unit differs from the model's
            controls = np.append(np.clip(controls[:3] * scale, -1.0, 1.0), controls[3:])
        motors = self.airframe.allocate_normalised(controls)
        if k is not None:
            requested = self.effectiveness @ controls[:3]
            realised = self.effectiveness_torque @ motors
            limit = self.torque_limit * (1.0 - 1e-9)
            out["torque_applied"][k] = realised
            out["motors"][k] = motors
            out["saturated"][k] = ((np.abs(realised - requested) > 1e-6 * self.torque_scale)
                                   | (np.abs(controls[:3]) >= 1.0)
                                   | (np.abs(out["torque_cmd"][k]) >= limit))
        return motors

    def _physics_disturbance(self, t: float) -> np.ndarray:
        if self.schedule is None:
            return np.zeros(3)
        return _disturbance(self.schedule.state(t))


def _disturbance(fault) -> np.ndarray:
    return np.zeros(3) if fault is None else np.asarray(fault.torque_disturbance, dtype=float)


def _diverged(state: VehicleState) -> bool:
    finite = np.all(np.isfinite(state.quaternion)) and np.all(np.isfinite(state.angular_velocity))
    if not finite or state.crashed:
        return True
    q = state.quaternion
    cos_tilt = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)        # R[2, 2]: body z against world z
    too_fast = np.max(np.abs(state.angular_velocity)) > DIVERGENCE_RATE
    return cos_tilt < math.cos(DIVERGENCE_TILT) or bool(too_fast)
