"""Fly batches of vehicles through the compiled closed loop (:mod:`sitl.harness.compiled.loop`).

:func:`fly_batch` takes the very controller objects the scalar harness flies (the service's
prefiltered NI law, :class:`ni_mav.control.px4_cascade.Px4Cascade` with default or tuned gains)
and turns their gains into the kernels' rows, so that a campaign and ``ni-mav bench control``
fly the same laws. Per-vehicle plant factors come from
:func:`sitl.harness.compiled.plant.vehicle_params`, per-vehicle scenarios from
:func:`scenario_rows`.

numba compiles the kernels on first use (about 10 s) and caches them next to the sources, so
later processes start at once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ni_mav.control.angles import PITCH_SINGULARITY_GUARD
from sitl.harness.compiled import laws, loop
from sitl.harness.compiled.plant import airframe_constants, vehicle_params
from sitl.harness.harness import MAX_TILT_COMPENSATION, START_ALTITUDE

#: Controllers the compiled loop flies, by the class of the controller object.
SUPPORTED = "the NI law (NIAttitudeController, zoh, diagonal Gamma, with or without its " \
            "integral, optionally prefiltered) and Px4Cascade"


@dataclass
class CompiledRun:
    """What :func:`fly_batch` returns, per vehicle.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Controller sample times [s].
    attitude : numpy.ndarray, shape (N, K, 3)
        True attitude [rad] at each sample (NaN after a divergence).
    reference : numpy.ndarray, shape (N, K, 3)
        The unshaped reference [rad] (the step of each vehicle's scenario row).
    saturated : numpy.ndarray of bool, shape (N, K)
        The command saturated on some axis at that sample.
    diverged_at : numpy.ndarray, shape (N,)
        When the vehicle diverged [s]; NaN: it did not.
    wall_time : float
        Wall-clock seconds of the batch.
    """

    t: np.ndarray
    attitude: np.ndarray
    reference: np.ndarray
    saturated: np.ndarray
    diverged_at: np.ndarray
    wall_time: float

    @property
    def diverged(self) -> np.ndarray:
        return np.isfinite(self.diverged_at)


def scenario_rows(n: int, **columns) -> np.ndarray:
    """(N, S) scenario rows: every column of :data:`loop.SCENARIO_COLUMNS` at its default (no
    step, no disturbance, no gust, no fault, no noise) unless given (a scalar or N values).

    ``step`` (3,) or (N, 3), ``dist`` and ``gust`` [N m], noises and biases (3,) or (N, 3) may be
    given as vectors; ``gyro_fault`` as ``"none"``, ``"stuck"``, ``"dead"`` or its code.
    """
    rows = np.zeros((n, len(loop.SCENARIO_COLUMNS)))
    rows[:, loop.STEP_AT] = math.inf
    rows[:, loop.DIST_ON] = rows[:, loop.DIST_OFF] = math.inf
    rows[:, loop.GUST_AT] = math.inf
    rows[:, loop.GYRO_FAULT_AT] = math.inf
    vectors = {"step": loop.STEP, "dist": loop.DIST, "gust": loop.GUST,
               "att_noise": loop.ATT_NOISE, "att_bias": loop.ATT_BIAS,
               "gyro_noise": loop.GYRO_NOISE, "gyro_bias": loop.GYRO_BIAS}
    faults = {"none": loop.GYRO_NONE, "stuck": loop.GYRO_STUCK, "dead": loop.GYRO_DEAD}
    for name, value in columns.items():
        if name in vectors:
            start = vectors[name]
            rows[:, start:start + 3] = np.broadcast_to(np.asarray(value, float), (n, 3))
        elif name == "gyro_fault":
            rows[:, loop.GYRO_FAULT] = np.vectorize(lambda v: faults.get(v, v), otypes=[float])(
                np.broadcast_to(np.asarray(value, dtype=object), (n,)))
        elif name in loop.SCENARIO_COLUMNS:
            rows[:, loop.SCENARIO_COLUMNS.index(name)] = np.broadcast_to(np.asarray(value, float),
                                                                        (n,))
        else:
            raise ValueError(f"unknown scenario column {name!r}; known: {loop.SCENARIO_COLUMNS}")
    if np.any(rows[:, loop.LATENCY] < 0) or np.any(rows[:, loop.LATENCY] != np.round(rows[:, loop.LATENCY])):
        raise ValueError("latency_steps must be whole non-negative numbers of physics steps")
    return rows


def controller_rows(controller, n: int) -> tuple[int, np.ndarray]:
    """(kind, cp (N, P)) of a controller object (every vehicle flies the same gains)."""
    from ni_mav.control.ni import NIAttitudeController
    from ni_mav.control.prefilter import PrefilteredController
    from ni_mav.control.px4_cascade import Px4Cascade

    if isinstance(controller, Px4Cascade):
        row = _px4_row(controller)
        return loop.PX4, np.tile(row, (n, 1))
    prefilter = None
    law = controller
    if isinstance(controller, PrefilteredController):
        prefilter, law = controller.prefilter, controller.controller
    if not isinstance(law, NIAttitudeController) or not law.scalar_path:
        raise ValueError(f"the compiled loop flies {SUPPORTED}; not {type(controller).__name__}")
    row = np.zeros(laws.NI_PARAMS)
    row[laws.NI_KP:laws.NI_KP + 3] = law._kp
    a = np.exp(-np.asarray(law._poles) * law.period)
    row[laws.NI_A:laws.NI_A + 3] = a
    row[laws.NI_B:laws.NI_B + 3] = (1.0 - a) / np.asarray(law._phi)
    row[laws.NI_LIMIT:laws.NI_LIMIT + 3] = math.inf if law._limit is None else law._limit
    if prefilter is not None:
        row[laws.NI_POLE:laws.NI_POLE + 3] = prefilter.pole
        row[laws.NI_PREFILTER] = 1.0
    row[laws.NI_GUARD] = PITCH_SINGULARITY_GUARD
    row[laws.NI_PERIOD] = law.period
    if law.integral is not None:
        row[laws.NI_KI:laws.NI_KI + 3] = law.integral.ki
        row[laws.NI_Z_LIMIT:laws.NI_Z_LIMIT + 3] = law.integral._z_limit
    return loop.NI, np.tile(row, (n, 1))


def _px4_row(cascade) -> np.ndarray:
    att, rate = cascade.attitude_control, cascade.rate_control
    row = np.zeros(laws.PX_PARAMS)
    row[laws.PX_GAIN:laws.PX_GAIN + 3] = att._gain
    row[laws.PX_YAW_WEIGHT] = att.yaw_weight
    row[laws.PX_RATE_LIMIT:laws.PX_RATE_LIMIT + 3] = att.rate_limit
    for start, values in ((laws.PX_P, rate.gain_p), (laws.PX_I, rate.gain_i),
                          (laws.PX_D, rate.gain_d), (laws.PX_FF, rate.gain_ff),
                          (laws.PX_INT_LIMIT, rate.integrator_limit),
                          (laws.PX_OUT_LIMIT, rate.output_limit)):
        row[start:start + 3] = values
    row[laws.PX_PERIOD] = rate.period
    biquad = rate._accel_filter
    if biquad.b is not None:
        row[laws.PX_BIQUAD:laws.PX_BIQUAD + 5] = (*biquad.b, biquad.a[1], biquad.a[2])
        row[laws.PX_BIQUAD_ON] = 1.0
    row[laws.PX_C:laws.PX_C + 9] = np.asarray(cascade.effectiveness, float).reshape(9)
    return row


def nominal_row(airframe, controller) -> np.ndarray:
    """The service's view of the airframe (:data:`loop.NOMINAL_SIZE` entries)."""
    effectiveness = np.asarray(airframe.control_effectiveness, dtype=float)
    row = np.zeros(loop.NOMINAL_SIZE)
    row[loop.N_CINV:loop.N_CINV + 9] = np.linalg.inv(effectiveness).reshape(9)
    row[loop.N_C:loop.N_C + 9] = effectiveness.reshape(9)
    row[loop.N_EFF:loop.N_EFF + 12] = (airframe.effectiveness[1:] * airframe.max_rotor_thrust).reshape(12)
    row[loop.N_MIX:loop.N_MIX + 16] = np.asarray(airframe.mixer.table, dtype=float).reshape(16)
    row[loop.N_HOVER] = airframe.hover_throttle
    row[loop.N_MIN_COS] = math.cos(MAX_TILT_COMPENSATION)
    limit = getattr(controller, "torque_limit", None)
    scale = airframe.torque_scale
    row[loop.N_LIMIT:loop.N_LIMIT + 3] = scale if limit is None else \
        np.minimum(np.broadcast_to(limit, (3,)), scale)
    row[loop.N_ALTITUDE] = START_ALTITUDE
    return row


def fly_batch(controller, airframe, n: int, duration: float, vehicles=None, scenarios=None,
              seeds=0, physics_rate_hz: float = 1000.0, initial_euler=(0.0, 0.0, 0.0),
              rotor_reaction: bool = True) -> CompiledRun:
    """Fly ``n`` vehicles for ``duration`` [s] of simulated time with ``controller``.

    Parameters
    ----------
    controller : object
        See :data:`SUPPORTED`; its ``rate_hz`` is the sample rate.
    airframe : Airframe
        The nominal airframe (what the service assumes and the plant's baseline).
    vehicles : numpy.ndarray, shape (N, 14), optional
        :func:`sitl.harness.compiled.plant.vehicle_params` rows (default: the nominal airframe).
    scenarios : numpy.ndarray, shape (N, S), optional
        :func:`scenario_rows` (default: hold level, nothing happens).
    seeds : int or array_like of N ints
        Noise seeds per vehicle.
    """
    started = time.perf_counter()
    rate_hz = float(controller.rate_hz)
    n_sub = max(1, int(round(physics_rate_hz / rate_hz)))
    samples = int(round(duration * rate_hz))
    vp = vehicle_params(airframe, n) if vehicles is None else np.ascontiguousarray(vehicles, float)
    sc = scenario_rows(n) if scenarios is None else np.ascontiguousarray(scenarios, float)
    if vp.shape[0] != n or sc.shape[0] != n:
        raise ValueError(f"{n} vehicles but {vp.shape[0]} vehicle rows and {sc.shape[0]} scenario rows")
    kind, cp = controller_rows(controller, n)
    seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (n,)).copy()
    attitude = np.empty((n, samples, 3))
    saturated = np.zeros((n, samples), dtype=np.uint8)
    diverged_at = np.full(n, np.nan)
    loop.fly(kind, vp, airframe_constants(airframe, rotor_reaction), cp,
             nominal_row(airframe, controller), sc, seeds, np.asarray(initial_euler, float),
             rate_hz, n_sub, samples, attitude, saturated, diverged_at)
    t = np.arange(samples) / rate_hz
    reference = np.where(t[None, :, None] >= sc[:, None, loop.STEP_AT, None],
                         sc[:, None, loop.STEP:loop.STEP + 3], 0.0)
    return CompiledRun(t=t, attitude=attitude, reference=reference,
                       saturated=saturated.astype(bool), diverged_at=diverged_at,
                       wall_time=time.perf_counter() - started)
