"""The offline closed loop for N vehicles at once: the NI law's actuator path, batched.

What :func:`sitl.harness.harness.run_closed_loop` does for one vehicle and the NI law
(``actuator`` path, external attitude source), done for N vehicles with numpy
(:class:`sitl.vehicle.batched_dynamics.BatchedQuadrotor`,
:class:`ni_mav.control.batched_ni.BatchedNIController`, :func:`mix`). Per controller sample::

    estimate  = truth late by the latency (whole physics steps) + Gaussian noise
    torque    = law.update(estimate, reference(t))
    controls  = clip(C^-1 torque, -1, 1),  thrust = hover / (cos roll cos pitch), capped at 60 deg
    applied   = the controls of the previous sample (one sample of compute delay)
    motors    = the mixer's desaturated allocation of ``applied``, held for n_sub physics steps

With no noise and no latency one batched vehicle equals the scalar harness
(``tests/unit/test_batched_loop.py``). A vehicle whose tilt passes 80 deg, whose rates pass
30 rad/s or whose state turns non-finite is frozen and counted as diverged, as the scalar
harness stops such a run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sitl.harness.harness import DIVERGENCE_RATE, DIVERGENCE_TILT, MAX_TILT_COMPENSATION
from sitl.vehicle.batched_dynamics import BatchedQuadrotor, euler_of


def mix(table: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """:meth:`ni_mav.mixer.Mixer.motor_commands` for N rows of (roll, pitch, yaw, thrust).

    Roll and pitch keep priority: their differential is scaled down only if it alone spans more
    than the motor range, the collective shifts to make room, yaw gets the headroom left.
    """
    roll_pitch = controls[:, 0:2] @ table[:, 0:2].T                   # (N, 4)
    yaw = controls[:, 2:3] * table[:, 2][None, :]
    spread = roll_pitch.max(axis=1) - roll_pitch.min(axis=1)
    roll_pitch = np.where((spread > 1.0)[:, None], roll_pitch / np.maximum(spread, 1.0)[:, None],
                          roll_pitch)
    base = controls[:, 3:4] * table[:, 3][None, :] + roll_pitch
    high = base.max(axis=1, keepdims=True)
    base = np.where(high > 1.0, base - (high - 1.0), base)
    low = base.min(axis=1, keepdims=True)
    base = np.where(low < 0.0, base + (0.0 - low), base)
    base = np.clip(base, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        limits = np.where(yaw > 0, (1.0 - base) / yaw, np.where(yaw < 0, (0.0 - base) / yaw, np.inf))
    scale = np.clip(np.min(limits, axis=1, initial=1.0), 0.0, 1.0)
    return np.clip(base + yaw * scale[:, None], 0.0, 1.0)


@dataclass
class BatchedRun:
    """What a batched run returns, per vehicle.

    Attributes
    ----------
    t : numpy.ndarray, shape (K,)
        Controller sample times [s].
    attitude : numpy.ndarray, shape (K, N, 3)
        True attitude at each sample [rad] (a diverged vehicle's last attitude repeats).
    reference : numpy.ndarray, shape (K, 3) or (K, N, 3)
        Reference [rad].
    diverged_at : numpy.ndarray, shape (N,)
        When each vehicle diverged [s] (NaN: never).
    wall_time : float
        Wall-clock seconds the run took.
    """

    t: np.ndarray
    attitude: np.ndarray
    reference: np.ndarray
    diverged_at: np.ndarray
    wall_time: float

    @property
    def diverged(self) -> np.ndarray:
        return np.isfinite(self.diverged_at)


def run_batched(law, plant: BatchedQuadrotor, airframe, reference, duration: float,
                physics_rate_hz: float = 1000.0, initial_euler=(0.0, 0.0, 0.0),
                attitude_noise=0.0, latency_steps: int = 0, seed: int = 0,
                torque_disturbance=None) -> BatchedRun:
    """Fly N vehicles with the batched NI law for ``duration`` [s] of simulated time.

    Parameters
    ----------
    law : BatchedNIController
        One law per vehicle (its ``rate_hz`` sets the sample rate).
    plant : BatchedQuadrotor
        The N vehicles (their mass, inertia and motor lag may differ from ``airframe``'s).
    airframe : Airframe
        The nominal airframe the service assumes: torque scale, hover throttle, mixer.
    reference : callable
        ``reference(t) -> (3,)`` or ``(N, 3)`` [rad].
    attitude_noise : float or array_like (N, 1) / (N, 3)
        1-sigma noise on the estimate [rad].
    latency_steps : int
        Estimate latency in physics steps.
    torque_disturbance : callable, optional
        ``f(t) -> (N, 3)`` external body torque [N m] at physics time ``t``.
    """
    started = time.perf_counter()
    n, rate = plant.n, law.rate_hz
    n_sub = max(1, int(round(physics_rate_hz / rate)))
    dt = 1.0 / (rate * n_sub)
    samples = int(round(duration * rate))
    rng = np.random.default_rng(seed)
    noise = np.broadcast_to(np.asarray(attitude_noise, dtype=float), (n, 3)) \
        if np.ndim(attitude_noise) else np.full((n, 3), float(attitude_noise))
    to_controls = np.linalg.inv(airframe.control_effectiveness)
    table = np.asarray(airframe.mixer.table, dtype=float)
    min_cos = math.cos(MAX_TILT_COMPENSATION)
    y = plant.hover_state(altitude=100.0, euler=initial_euler)
    history = [euler_of(y)] * (latency_steps + 1)
    law.reset()
    applied = np.zeros((n, 4))
    applied[:, 3] = _collective(airframe.hover_throttle, history[0], min_cos)
    attitudes = np.empty((samples, n, 3))
    references = []
    diverged_at = np.full(n, np.nan)
    times = np.arange(samples) / rate
    for k, t in enumerate(times):
        truth = euler_of(y)
        estimate = history[0] + noise * rng.standard_normal((n, 3))
        ref = np.broadcast_to(np.asarray(reference(t), dtype=float), (n, 3))
        references.append(np.array(ref))
        torque = law.update(estimate, ref)
        controls = np.empty((n, 4))
        controls[:, :3] = np.clip(torque @ to_controls.T, -1.0, 1.0)
        controls[:, 3] = _collective(airframe.hover_throttle, estimate, min_cos)
        motors = mix(table, applied)
        applied = controls
        attitudes[k] = truth
        for sub in range(n_sub):
            disturbance = None if torque_disturbance is None else torque_disturbance(t + sub * dt)
            moving = ~np.isfinite(diverged_at)
            y_next = plant.step(y, motors, dt, torque_disturbance=disturbance)
            y = np.where(moving[:, None], y_next, y)
            history = history[1:] + [euler_of(y)]
        lost = _diverged(y) & ~np.isfinite(diverged_at)
        diverged_at[lost] = t + 1.0 / rate
    reference_array = np.array(references)
    return BatchedRun(t=times, attitude=attitudes, reference=reference_array,
                      diverged_at=diverged_at, wall_time=time.perf_counter() - started)


def _collective(hover_throttle: float, estimate: np.ndarray, min_cos: float) -> np.ndarray:
    tilt_cos = np.maximum(np.cos(estimate[:, 0]) * np.cos(estimate[:, 1]), min_cos)
    return np.clip(hover_throttle / tilt_cos, 0.0, 1.0)


def _diverged(y: np.ndarray) -> np.ndarray:
    finite = np.all(np.isfinite(y), axis=1)
    qx, qy = y[:, 7], y[:, 8]
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
    too_fast = np.max(np.abs(y[:, 10:13]), axis=1) > DIVERGENCE_RATE
    return ~finite | (cos_tilt < math.cos(DIVERGENCE_TILT)) | too_fast
