"""The loop ``rates`` mode really closes: the NI law driving the autopilot's own rate loop.

In ``[output] mode = "rates"`` the service sends body rates ``w_sp = (C^-1 tau) / P_svc``
(:func:`ni_mav.service.outputs.body_rates`). The autopilot turns them into torque with its gyro, so
the plant the NI law sees is the vehicle *with the autopilot's rate PID closed around it*: its gain
scales with the torque normalisation and the rate-loop gains, not with the inertia alone. The
torque-loop certificate (:mod:`ni_mav.analysis.linear`) says nothing about that loop; this module
models it, linearised at hover, per axis, for the two autopilots' controllers:

* **PX4** (``src/lib/rate_control/rate_control.cpp``, ``mc_rate_control/MulticopterRateControl.cpp``):
  gains ``K P``, ``K I``, ``K D`` (``MC_ROLLRATE_K`` multiplies all three), feed-forward ``FF``;
  ``u = K P e + integral - K D a + FF w_sp`` with ``e = w_sp - w_f``, ``a`` the angular
  acceleration differenced from the gyro and low-passed at ``IMU_DGYRO_CUTOFF``; then
  ``integral += K I e dt``. ``w_f`` is the gyro low-passed at ``IMU_GYRO_CUTOFF``
  (``sensors/vehicle_angular_velocity``; 0: unfiltered).
* **ArduCopter** (``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``
  ``input_rate_bf_roll_pitch_yaw`` and ``libraries/AC_PID/AC_PID.cpp``): the body rates move an
  attitude target (``theta_t += w_t dt``, then ``w_t = w_sp``), the angle P tracks it with the rate
  as feed-forward, ``r = ATC_ANG_P (theta_t - theta) + w_t``; then AC_PID on the gyro low-passed at
  ``INS_GYRO_FILTER``: target filter ``FLTT``, error filter ``FLTE``, derivative filter ``FLTD``,
  ``integral += I e dt`` *before* ``u = P e + integral + D d + FF r_f``.

Linearised means: no output or integrator clip, PX4's large-error integrator attenuation at 1,
ArduPilot's square-root controller in its linear region and its acceleration limits not reached,
ArduCopter 4.7+'s jerk-limited command model not modelled (4.5's first-order shaping is). Those
are exactly what holds near hover; large steps leave the linear region (the step predictions with
the torque clip show how far).

Multi-rate: the autopilot's loop runs ``N`` times per service period, ``N`` the whole number of
autopilot periods nearest to one service period (at least 1): 250 Hz service on a 1 kHz PX4 gives
``N = 4``; on ArduPilot's 400 Hz ``N = 2`` (modelled at 500 Hz, and the report says so). Within the
period the set-point changes at the autopilot tick that first sees it (the delay's fraction), the
motors' torque is held between ticks (ZOH), and every autopilot tick reads the true attitude and
rate (its own estimator's latency is not the NI law's).

:class:`RatesSampledLoop` offers the interface of :class:`ni_mav.analysis.linear.SampledLoop`
(``torque``, ``advance``, ``matrices``, ``poles``...), so the step predictions
(:mod:`ni_mav.analysis.response`), the margins and the box (:mod:`ni_mav.analysis.robustness`) run
on it unchanged; its "torque" is the NI law's output [N m] before the conversion to rates. Pure:
no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ni_mav.analysis.linear import (ProbedLoop, _matrix, _vector, _zoh, axis_filter,
                                   plant_matrices, sampled_loop, split_delay)
from ni_mav.control.px4_cascade import Biquad

FLAVOURS = ("px4", "ardupilot")


@dataclass(frozen=True)
class RateLoop:
    """The autopilot's rate loop as the vehicle reports it (per axis roll, pitch, yaw).

    Attributes
    ----------
    flavour : {"px4", "ardupilot"}
    rate_hz : float
        Rate of the autopilot's rate loop [Hz] (PX4 ``IMU_GYRO_RATEMAX``, ArduPilot
        ``SCHED_LOOP_RATE``).
    p, i, d : tuple of 3 floats
        Rate PID gains [normalised torque per rad/s, per rad, per rad/s^2] (PX4 ``MC_*RATE_P/I/D``,
        ArduPilot ``ATC_RAT_*_P/I/D``).
    k : tuple of 3 floats
        PX4 ``MC_*RATE_K`` (multiplies P, I and D); 1 on ArduPilot.
    ff : tuple of 3 floats
        Rate feed-forward (PX4 ``MC_*RATE_FF``, ArduPilot ``ATC_RAT_*_FF``).
    gyro_cutoff_hz : float
        Gyro low-pass the rate loop reads (PX4 ``IMU_GYRO_CUTOFF``, ArduPilot
        ``INS_GYRO_FILTER``) [Hz]; 0: none.
    dgyro_cutoff_hz : float
        PX4 ``IMU_DGYRO_CUTOFF``: the D term's angular-acceleration low-pass [Hz]; 0: none.
    filter_target_hz, filter_error_hz, filter_derivative_hz : tuple of 3 floats
        ArduPilot ``ATC_RAT_*_FLTT``, ``_FLTE``, ``_FLTD`` [Hz]; 0: unfiltered.
    angle_p : tuple of 3 floats
        ArduPilot ``ATC_ANG_*_P`` [1/s]: the attitude-target loop body rates pass through.
    sources : dict
        Parameter name -> ``"vehicle"``, ``"file"`` or ``"default"``: where each value came from.
    """

    flavour: str
    rate_hz: float
    p: tuple
    i: tuple
    d: tuple
    k: tuple = (1.0, 1.0, 1.0)
    ff: tuple = (0.0, 0.0, 0.0)
    gyro_cutoff_hz: float = 0.0
    dgyro_cutoff_hz: float = 0.0
    filter_target_hz: tuple = (0.0, 0.0, 0.0)
    filter_error_hz: tuple = (0.0, 0.0, 0.0)
    filter_derivative_hz: tuple = (0.0, 0.0, 0.0)
    angle_p: tuple = (0.0, 0.0, 0.0)
    sources: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.flavour not in FLAVOURS:
            raise ValueError(f"rate loop flavour must be one of {FLAVOURS}, not {self.flavour!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate loop rate must be positive, got {self.rate_hz}")

    @property
    def proportional(self) -> np.ndarray:
        """The P the loop really applies, ``K P`` [normalised torque per rad/s]."""
        return np.asarray(self.k, float) * np.asarray(self.p, float)

    def axis(self, index) -> "RateLoop":
        """The same loop restricted to some axes (``index``: list of axis numbers)."""
        pick = (lambda values: tuple(np.asarray(values, float)[index].tolist()))
        return replace(self, p=pick(self.p), i=pick(self.i), d=pick(self.d), k=pick(self.k),
                       ff=pick(self.ff), filter_target_hz=pick(self.filter_target_hz),
                       filter_error_hz=pick(self.filter_error_hz),
                       filter_derivative_hz=pick(self.filter_derivative_hz),
                       angle_p=pick(self.angle_p))

    def describe(self) -> str:
        """One line for ``ni-mav check``."""
        def three(values):
            return "/".join(f"{v:g}" for v in values)

        def cutoff(hz):
            return f"{hz:g} Hz" if hz > 0 else "off"
        text = (f"{self.flavour} rate loop at {self.rate_hz:g} Hz: P {three(self.p)}, "
                f"I {three(self.i)}, D {three(self.d)}")
        if self.flavour == "px4":
            text += (f", K {three(self.k)}, FF {three(self.ff)}, gyro LPF "
                     f"{cutoff(self.gyro_cutoff_hz)}, D LPF {cutoff(self.dgyro_cutoff_hz)}")
        else:
            text += (f", FF {three(self.ff)}, angle P {three(self.angle_p)}, gyro LPF "
                     f"{cutoff(self.gyro_cutoff_hz)}, FLTT {three(self.filter_target_hz)}, "
                     f"FLTE {three(self.filter_error_hz)}, FLTD {three(self.filter_derivative_hz)} Hz")
        return text


def default_rate_loop(flavour: str) -> RateLoop:
    """The autopilot's defaults as the project's SITL emulates them (PX4 v1.13-v1.15,
    ArduCopter 4.5): the rate loop at the SITL's 250 Hz."""
    from ni_mav.control import ardupilot_cascade as ap
    from ni_mav.control import px4_cascade as px4

    if flavour == "px4":
        return RateLoop("px4", 250.0, px4.PX4_RATE_P, px4.PX4_RATE_I, px4.PX4_RATE_D,
                        dgyro_cutoff_hz=px4.PX4_DGYRO_CUTOFF_HZ)
    return RateLoop("ardupilot", 250.0, ap.ARDUPILOT_RATE_P, ap.ARDUPILOT_RATE_I,
                    ap.ARDUPILOT_RATE_D, gyro_cutoff_hz=ap.ARDUPILOT_GYRO_FILTER_HZ,
                    filter_target_hz=ap.ARDUPILOT_FILTER_TARGET_HZ,
                    filter_error_hz=ap.ARDUPILOT_FILTER_ERROR_HZ,
                    filter_derivative_hz=ap.ARDUPILOT_FILTER_DERIVATIVE_HZ,
                    angle_p=ap.ARDUPILOT_ANGLE_P)


# ------------------------------------------------------------------------ the autopilot, linear
class _BiquadState:
    """A 2nd-order low-pass on ``m`` axes as a linear map of a (2, m) state (DF2T, as
    :class:`ni_mav.control.px4_cascade.Biquad`); the identity when there is no filter."""

    def __init__(self, cutoff_hz: float, sample_hz: float) -> None:
        biquad = Biquad.lowpass(cutoff_hz, sample_hz)
        self.b, self.a = biquad.b, biquad.a
        self.size = 0 if self.b is None else 2

    def step(self, z: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.b is None:
            return x, z
        b, a = self.b, self.a
        y = b[0] * x + z[0]
        return y, np.array([b[1] * x - a[1] * y + z[1], b[2] * x - a[2] * y])


def _alpha(dt: float, cutoff_hz) -> np.ndarray:
    """ArduPilot ``calc_lowpass_alpha_dt``: ``dt / (dt + 1/(2 pi f))``; 1 where ``f`` is 0."""
    cutoff = np.asarray(cutoff_hz, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(cutoff > 0.0, dt / (dt + 1.0 / (2.0 * np.pi * np.maximum(cutoff, 1e-300))),
                        1.0)


class _AutopilotModel:
    """One autopilot tick on ``m`` axes: ``(state, w_sp, theta, omega) -> (state, u)``, linear.

    ``u`` is the normalised torque; the state is a flat vector of :attr:`size` entries.
    """

    def __init__(self, loop: RateLoop, dt: float) -> None:
        self.loop, self.dt = loop, dt
        self.m = len(loop.p)
        self.gyro = _BiquadState(loop.gyro_cutoff_hz, 1.0 / dt)
        if loop.flavour == "px4":
            self.accel = _BiquadState(loop.dgyro_cutoff_hz, 1.0 / dt)
            # [gyro filter, last filtered rate, accel filter, integral]
            self.blocks = (self.gyro.size, 1, self.accel.size, 1)
        else:
            self.alpha_t = _alpha(dt, loop.filter_target_hz)
            self.alpha_e = _alpha(dt, loop.filter_error_hz)
            self.alpha_d = _alpha(dt, loop.filter_derivative_hz)
            # [gyro filter, attitude target, target rate, filtered target, error, derivative, integral]
            self.blocks = (self.gyro.size, 1, 1, 1, 1, 1, 1)
        self.size = sum(self.blocks) * self.m

    def _split(self, state: np.ndarray) -> list[np.ndarray]:
        parts, start = [], 0
        for rows in self.blocks:
            parts.append(state[start:start + rows * self.m].reshape(rows, self.m))
            start += rows * self.m
        return parts

    def step(self, state, rate_sp, theta, omega) -> tuple[np.ndarray, np.ndarray]:
        if self.loop.flavour == "px4":
            return self._px4(state, rate_sp, omega)
        return self._ardupilot(state, rate_sp, theta, omega)

    def _px4(self, state, rate_sp, omega):
        loop, dt = self.loop, self.dt
        gyro_z, last, accel_z, integral = self._split(state)
        rate, gyro_z = self.gyro.step(gyro_z, omega)
        accel, accel_z = self.accel.step(accel_z, (rate - last[0]) / dt)
        k = np.asarray(loop.k, float)
        error = rate_sp - rate
        u = (k * np.asarray(loop.p, float) * error + integral[0] - k * np.asarray(loop.d, float) * accel
             + np.asarray(loop.ff, float) * rate_sp)
        integral_next = integral[0] + k * np.asarray(loop.i, float) * error * dt
        return np.concatenate([gyro_z.ravel(), rate, accel_z.ravel(), integral_next]), u

    def _ardupilot(self, state, rate_sp, theta, omega):
        loop, dt = self.loop, self.dt
        gyro_z, target, target_rate, target_f, error, derivative, integral = self._split(state)
        rate, gyro_z = self.gyro.step(gyro_z, omega)
        # input_rate_bf_roll_pitch_yaw: the target moves at its old rate, then takes the input.
        target_next = target[0] + target_rate[0] * dt
        demand = np.asarray(loop.angle_p, float) * (target_next - theta) + rate_sp
        target_f_next = target_f[0] + self.alpha_t * (demand - target_f[0])
        error_next = error[0] + self.alpha_e * ((target_f_next - rate) - error[0])
        derivative_next = derivative[0] + self.alpha_d * ((error_next - error[0]) / dt - derivative[0])
        integral_next = integral[0] + np.asarray(loop.i, float) * error_next * dt
        u = (np.asarray(loop.p, float) * error_next + integral_next
             + np.asarray(loop.d, float) * derivative_next + np.asarray(loop.ff, float) * target_f_next)
        return np.concatenate([gyro_z.ravel(), target_next, rate_sp, target_f_next, error_next,
                               derivative_next, integral_next]), u


# --------------------------------------------------------------------------- the sampled loop
def substeps(service_rate_hz: float, autopilot_rate_hz: float) -> int:
    """Autopilot ticks per service period: the nearest whole number, at least 1."""
    return max(1, int(round(autopilot_rate_hz / service_rate_hz)))


@dataclass(frozen=True)
class RatesSampledLoop(ProbedLoop):
    """The sampled NI loop of ``m`` axes flying through the autopilot's rate loop (module docstring).

    State ``x = [plant (2m or 3m), past NI commands (L blocks of m), NI filter (m), NI integral
    (m, with ki > 0), autopilot rate loop]``. Same interface as
    :class:`ni_mav.analysis.linear.SampledLoop`.
    """

    period: float
    delay_s: float
    kp: np.ndarray
    filter: object
    ki: np.ndarray | None
    delay_whole: int
    held: int
    fraction: float
    ticks: int
    plant_a: np.ndarray
    plant_b: np.ndarray
    rates_per_torque: np.ndarray
    torque_per_unit: np.ndarray
    autopilot: _AutopilotModel

    @property
    def controller_states(self) -> int:
        return (1 + int(self.integrates)) * self.axes

    @property
    def states(self) -> int:
        return (self.plant_states + self.held * self.axes + self.controller_states
                + self.autopilot.size)

    def split(self, x: np.ndarray):
        """``(plant, held commands (L, m), NI controller state, autopilot state)``."""
        p, m = self.plant_states, self.axes
        held_end = p + self.held * m
        ctrl_end = held_end + self.controller_states
        return x[:p], x[p:held_end].reshape(self.held, m), x[held_end:ctrl_end], x[ctrl_end:]

    def torque(self, x: np.ndarray, reference) -> np.ndarray:
        """The NI law's unclipped torque at this sample, ``-Kp e + v (- Ki z)`` [N m]."""
        plant, _, ctrl, _ = self.split(x)
        m = self.axes
        error = plant[:m] - np.asarray(reference, dtype=float)
        tau = -self.kp * error + self.filter.c @ ctrl[:m] + self.filter.d @ error
        return tau - self.ki * ctrl[m:] if self.integrates else tau

    def advance(self, x: np.ndarray, reference, tau: np.ndarray) -> np.ndarray:
        """One service period: ``ticks`` autopilot ticks, each with the set-point it sees."""
        plant, held, ctrl, autopilot = self.split(x)
        m = self.axes
        error = plant[:m] - np.asarray(reference, dtype=float)
        commands = np.vstack([np.asarray(tau, dtype=float)[None, :], held])   # commands[j] = u_{k-j}
        newer = commands[self.delay_whole]
        older = commands[self.delay_whole + 1] if self.held > self.delay_whole else 0.0 * newer
        dt = self.period / self.ticks
        for tick in range(self.ticks):
            command = older if tick * dt < self.fraction - 1e-12 else newer
            rate_sp = self.rates_per_torque * command
            autopilot, u = self.autopilot.step(autopilot, rate_sp, plant[:m], plant[m:2 * m])
            plant = self.plant_a @ plant + self.plant_b @ (self.torque_per_unit * u)
        filt_next = self.filter.a @ ctrl[:m] + self.filter.b @ error
        parts = [plant, commands[:self.held].ravel(), filt_next]
        if self.integrates:
            parts.append(np.where(self.ki > 0.0, ctrl[m:] + self.period * error, 0.0))
        parts.append(autopilot)
        return np.concatenate(parts)


def rates_sampled_loop(kp, gamma, phi, rate_hz: float, inertia, motor_time_constant: float,
                       rate_loop: RateLoop, effectiveness, service_rate_p=None,
                       delay_samples: int = 1, extra_latency_s: float = 0.0,
                       discretisation: str = "zoh", ki=None, torque_scale: float = 1.0
                       ) -> RatesSampledLoop:
    """Build :class:`RatesSampledLoop` (arguments as :func:`ni_mav.analysis.linear.sampled_loop`).

    Parameters
    ----------
    rate_loop : RateLoop
        The autopilot's rate loop, restricted to these ``m`` axes (:meth:`RateLoop.axis`).
    effectiveness : array_like, shape (m,)
        Body torque per unit normalised torque [N m] (the airframe's mixer diagonal): both the
        service's normalisation and the vehicle's (times ``torque_scale``).
    service_rate_p : array_like, shape (m,), optional
        The rate-loop P the service divides by (``[output] rate_loop_p`` or what it read from the
        vehicle); default ``rate_loop.proportional`` (``K P``), what the service uses.
    """
    if delay_samples < 0 or extra_latency_s < 0:
        raise ValueError("delays must be non-negative")
    kp = np.atleast_1d(np.asarray(kp, dtype=float))
    m = kp.size
    period = 1.0 / rate_hz
    ticks = substeps(rate_hz, rate_loop.rate_hz)
    whole, fraction = split_delay(delay_samples * period + extra_latency_s, period)
    a_c, b_c = plant_matrices(_vector(inertia, m), motor_time_constant)
    plant_a, plant_b = _zoh(a_c, b_c, period / ticks)
    gamma_m = _matrix(gamma, m)
    filt = axis_filter(gamma_m if m > 1 else gamma_m[0, 0], _vector(phi, m), period, discretisation)
    c = _vector(effectiveness, m)
    p_svc = np.asarray(rate_loop.proportional if service_rate_p is None else service_rate_p, float)
    return RatesSampledLoop(
        period=period, delay_s=delay_samples * period + extra_latency_s, kp=kp, filter=filt,
        ki=None if ki is None else _vector(ki, m), delay_whole=whole,
        held=whole + (1 if fraction > 0 else 0), fraction=fraction, ticks=ticks,
        plant_a=plant_a, plant_b=plant_b, rates_per_torque=1.0 / (c * p_svc),
        torque_per_unit=c * float(torque_scale), autopilot=_AutopilotModel(rate_loop, period / ticks))


def flown_effectiveness(airframe, rate_loop: RateLoop) -> np.ndarray:
    """Torque per unit of ``rate_loop``'s autopilot's normalised torque [N m], per axis: the
    airframe file's frame in that autopilot's mixer units."""
    return np.diag(airframe.for_autopilot(rate_loop.flavour).control_effectiveness)


def loop_builder(rate_loop: RateLoop | None, effectiveness, rate_hz: float, service_rate_p=None):
    """``build(group, kp, gamma, phi, inertia, lag, delay_samples, latency, discretisation, ki,
    torque_scale=1)``: the sampled loop of a group of axes, the torque loop
    (:func:`ni_mav.analysis.linear.sampled_loop`) when ``rate_loop`` is None, else the rates loop
    through it (``effectiveness`` and ``service_rate_p`` for all three axes)."""
    if rate_loop is not None and effectiveness is None:
        raise ValueError("a rates-mode loop needs the mixer's effectiveness")

    def build(group, kp, gamma, phi, inertia, lag, delay_samples, latency, discretisation, ki,
              torque_scale=1.0):
        if rate_loop is None:
            return sampled_loop(kp, gamma, phi, rate_hz, inertia, lag, delay_samples, latency,
                                discretisation, ki=ki, torque_scale=torque_scale)
        rate_p = (rate_loop.proportional if service_rate_p is None
                  else np.asarray(service_rate_p, float))[group]
        return rates_sampled_loop(kp, gamma, phi, rate_hz, inertia, lag, rate_loop.axis(group),
                                  np.asarray(effectiveness, float)[group], service_rate_p=rate_p,
                                  delay_samples=delay_samples, extra_latency_s=latency,
                                  discretisation=discretisation, ki=ki, torque_scale=torque_scale)

    return build


__all__ = ["FLAVOURS", "RateLoop", "RatesSampledLoop", "default_rate_loop", "flown_effectiveness",
           "loop_builder", "rates_sampled_loop", "substeps"]
