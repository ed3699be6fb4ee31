"""Linearised closed-loop models of the NI attitude loop, continuous and sampled (DESIGN.md section 2).

Near hover each Euler axis is a double integrator ``J theta'' = tau`` (``W(eta) = I`` at small
angles, so Euler and body torques agree). Closed with the NI law of paper eqs. ``control_law`` and
``SNI_controller`` (``tau = -Kp e + v``, ``v' = -Gamma Phi v + Gamma e``) it gives, per axis, the
characteristic polynomial ``J s^3 + J Gamma phi s^2 + kp s + Gamma (kp phi - 1)``.

The sampled model is what the service actually runs: the plant ``1/(J s^2)`` behind the airframe's
first-order motor lag ``1/(tau_m s + 1)``, driven through a zero-order hold at the loop rate, with
the controller's exact discrete filter (:func:`ni_mav.control.ni.discretise_filter`) plus ``-kp e``
and a pure input delay (by default one sample of computation delay; an extra latency, such as an
estimator's, may be any fraction of a sample and is discretised exactly).

Every function here works for ``m`` axes at once (``m = 1`` for one axis, ``m = 3`` for the
coupled 3-axis loop with a full ``Gamma``). Pure: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ni_mav.control.discretise import zoh
from ni_mav.control.ni import DiscreteFilter, discretise_filter

#: Below this fraction of a sample a latency is treated as a whole number of samples.
_DELAY_ROUNDING = 1e-9


def _vector(values, m: int) -> np.ndarray:
    values = np.atleast_1d(np.asarray(values, dtype=float))
    return np.full(m, float(values[0])) if values.shape == (1,) and m > 1 else values


def _matrix(gamma, m: int) -> np.ndarray:
    gamma = np.asarray(gamma, dtype=float)
    return np.diag(_vector(gamma, m)) if gamma.ndim < 2 else gamma


def characteristic_polynomial(kp: float, gamma: float, phi: float, inertia: float) -> np.ndarray:
    """Coefficients ``[J, J Gamma phi, kp, Gamma (kp phi - 1)]`` of the continuous loop of one axis.

    Parameters
    ----------
    kp : float
        Inner-loop stiffness [N m/rad].
    gamma : float
        Outer-loop gain Gamma (this axis's diagonal entry).
    phi : float
        Outer-loop Phi [rad/(N m)].
    inertia : float
        Axis moment of inertia J [kg m^2].

    Returns
    -------
    numpy.ndarray, shape (4,)
        Highest power first (``numpy.roots`` order).
    """
    return np.array([inertia, inertia * gamma * phi, kp, gamma * (kp * phi - 1.0)])


def continuous_closed_loop(kp, gamma, phi, inertia) -> np.ndarray:
    """State matrix of the continuous linearised loop, states ``[theta, omega, v]`` (m axes each).

    ``theta' = omega``, ``J omega' = -Kp theta + v``, ``v' = Gamma theta - Gamma Phi v`` (reference
    zero), i.e. paper eqs. ``reshaped_rot`` and ``SNI_controller`` linearised at hover. ``gamma``
    may be a full symmetric matrix: this is then the coupled 3-axis (MIMO) loop.

    Returns
    -------
    numpy.ndarray, shape (3m, 3m)
    """
    kp = np.atleast_1d(np.asarray(kp, dtype=float))
    m = kp.size
    gamma_m = _matrix(gamma, m)
    phi_v, j_v = _vector(phi, m), _vector(inertia, m)
    zero, eye = np.zeros((m, m)), np.eye(m)
    j_inv = np.diag(1.0 / j_v)
    return np.block([
        [zero, eye, zero],
        [-j_inv @ np.diag(kp), zero, j_inv],
        [gamma_m, zero, -gamma_m @ np.diag(phi_v)],
    ])


def plant_matrices(inertia, motor_time_constant: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous plant ``(A, B)``: torque command -> motor lag -> ``1/(J s^2)``, per axis.

    States ``[theta, omega, tau_applied]`` (m each), or ``[theta, omega]`` when
    ``motor_time_constant`` is 0. Input: the commanded torque [N m].
    """
    j_v = np.atleast_1d(np.asarray(inertia, dtype=float))
    m = j_v.size
    zero, eye, j_inv = np.zeros((m, m)), np.eye(m), np.diag(1.0 / j_v)
    if motor_time_constant <= 0.0:
        return np.block([[zero, eye], [zero, zero]]), np.vstack([zero, j_inv])
    lag = eye / motor_time_constant
    a = np.block([[zero, eye, zero], [zero, zero, j_inv], [zero, zero, -lag]])
    return a, np.vstack([zero, zero, lag])


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation over ``dt`` (``dt = 0`` gives ``(I, 0)``)."""
    return zoh(a, b, dt)


def split_delay(delay_s: float, period: float) -> tuple[int, float]:
    """A delay as ``(whole samples n, remaining fraction delta in [0, T))`` [-, s]."""
    ratio = delay_s / period
    whole = int(np.floor(ratio + _DELAY_ROUNDING))
    fraction = max(0.0, delay_s - whole * period)
    return whole, (0.0 if fraction < _DELAY_ROUNDING * period else fraction)


def axis_filter(gamma, phi, period: float, method: str) -> DiscreteFilter:
    """The controller's own sampled filter for ``m = 1`` or ``m = 3`` axes.

    For one axis the 3-axis filter of :func:`ni_mav.control.ni.discretise_filter` is built with
    this axis's values on every axis and its first block is kept, so the analysis always runs the
    exact code that flies.
    """
    gamma_m = np.asarray(gamma, dtype=float)
    if gamma_m.size == 1:
        full = discretise_filter(np.full(3, float(gamma_m.ravel()[0])),
                                 np.full(3, float(np.ravel(phi)[0])), period, method)
        return DiscreteFilter(a=full.a[:1, :1], b=full.b[:1, :1], c=full.c[:1, :1], d=full.d[:1, :1])
    return discretise_filter(gamma_m, phi, period, method)


class ProbedLoop:
    """A linear sampled loop known by two methods, ``torque(x, r)`` (the command at this sample)
    and ``advance(x, r, tau)`` (the state one period later), and its ``states`` and ``axes``.

    Its matrices are obtained by probing those methods with unit vectors (both are linear), so
    the linear closed loop and any simulation of the methods (the clipped step predictions)
    cannot disagree. :class:`SampledLoop` and :class:`ni_mav.analysis.rate_loop.RatesSampledLoop`
    are both; each carries the NI law's ``kp`` and ``ki`` and its plant's ``plant_a``.
    """

    @property
    def axes(self) -> int:
        """Number of axes m."""
        return self.kp.size

    @property
    def plant_states(self) -> int:
        """Number of plant states (2m, or 3m with motor lag)."""
        return self.plant_a.shape[0]

    @property
    def integrates(self) -> bool:
        """Whether the loop has the integral term (some ``ki > 0``)."""
        return self.ki is not None and bool(np.any(self.ki > 0.0))

    def matrices(self) -> dict[str, np.ndarray]:
        """``F, G`` (torque: ``tau = F x + G r``) and ``P, R, E`` (advance:
        ``x+ = P x + R r + E tau``); probed once per loop (do not modify them)."""
        return self._probed

    @cached_property
    def _probed(self) -> dict[str, np.ndarray]:
        n, m = self.states, self.axes
        zx, zr, zt = np.zeros(n), np.zeros(m), np.zeros(m)
        return {
            "F": np.column_stack([self.torque(col, zr) for col in np.eye(n)]),
            "G": np.column_stack([self.torque(zx, col) for col in np.eye(m)]),
            "P": np.column_stack([self.advance(col, zr, zt) for col in np.eye(n)]),
            "R": np.column_stack([self.advance(zx, col, zt) for col in np.eye(m)]),
            "E": np.column_stack([self.advance(zx, zr, col) for col in np.eye(m)]),
        }

    def closed_loop(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear closed loop ``(A, B)``: ``x+ = A x + B r`` (no clipping)."""
        mats = self.matrices()
        return mats["P"] + mats["E"] @ mats["F"], mats["R"] + mats["E"] @ mats["G"]

    def poles(self) -> np.ndarray:
        """Closed-loop eigenvalues z (stable iff all ``|z| < 1``), sorted by decreasing ``|z|``."""
        z = np.linalg.eigvals(self.closed_loop()[0])
        return z[np.argsort(-np.abs(z), kind="stable")]

    def spectral_radius(self) -> float:
        """Largest ``|z|`` of the closed loop (< 1 means stable)."""
        return float(np.max(np.abs(self.poles())))


@dataclass(frozen=True)
class SampledLoop(ProbedLoop):
    """The sampled NI loop of ``m`` axes: plant, hold, input delay and the controller's filter.

    State ``x = [plant (2m or 3m), past torque commands (L blocks of m), filter state (m),
    integral (m, only with ki > 0)]`` where ``L`` is the number of held-back commands the delay
    needs. The integral ``z`` (:mod:`ni_mav.control.integral`) adds ``-Ki z`` to the torque and
    integrates the error, ``z+ = z + T e``; its anti-windup acts only in the clip, which the linear
    loop does not have (the clipped step predictions integrate through the clip: conservative).
    One period is

    * ``tau = F x + G r`` (:meth:`torque`, paper eq. ``control_law``), optionally clipped;
    * ``x+ = P x + R r + E tau`` (:meth:`advance`).

    The matrices are obtained from those two methods themselves (both are linear), so the linear
    closed loop ``x+ = (P + E F) x + (R + E G) r`` and the clipped simulation cannot disagree.

    Attributes
    ----------
    period : float
        Sample period T [s].
    delay_s : float
        Total input delay [s] (computation delay plus any extra latency).
    """

    period: float
    delay_s: float
    kp: np.ndarray
    filter: DiscreteFilter
    plant_a: np.ndarray
    gamma_new: np.ndarray
    gamma_old: np.ndarray
    delay_whole: int
    held: int
    ki: np.ndarray | None = None

    @property
    def states(self) -> int:
        """Total number of loop states."""
        return self.plant_states + (self.held + 1 + int(self.integrates)) * self.axes

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(plant, held commands as an (L, m) array, controller state)`` views of a loop state;
        the controller state is the filter's (m), then the integral's (m) if any."""
        p, m = self.plant_states, self.axes
        return x[:p], x[p:p + self.held * m].reshape(self.held, m), x[p + self.held * m:]

    def torque(self, x: np.ndarray, reference) -> np.ndarray:
        """The unclipped torque command computed at this sample, ``-Kp e + v (- Ki z)`` [N m]."""
        plant, _, ctrl = self.split(x)
        m = self.axes
        error = plant[:m] - np.asarray(reference, dtype=float)
        tau = -self.kp * error + self.filter.c @ ctrl[:m] + self.filter.d @ error
        return tau - self.ki * ctrl[m:] if self.integrates else tau

    def advance(self, x: np.ndarray, reference, tau: np.ndarray) -> np.ndarray:
        """The loop state one period later, given the torque command ``tau`` sent now [N m].

        Over the period the plant sees ``u_{k-n-1}`` for the first ``delta`` s of the delay
        fraction, then ``u_{k-n}`` (``n`` whole samples of delay); the filter integrates the error.
        """
        plant, held, ctrl = self.split(x)
        m = self.axes
        error = plant[:m] - np.asarray(reference, dtype=float)
        commands = np.vstack([np.asarray(tau, dtype=float)[None, :], held])   # commands[j] = u_{k-j}
        applied_new = commands[self.delay_whole]
        applied_old = commands[self.delay_whole + 1] if self.held > self.delay_whole else 0.0 * tau
        plant_next = self.plant_a @ plant + self.gamma_new @ applied_new + self.gamma_old @ applied_old
        filt_next = self.filter.a @ ctrl[:m] + self.filter.b @ error
        parts = [plant_next, commands[:self.held].ravel(), filt_next]
        if self.integrates:
            # Axes with ki = 0 keep z at 0 (no marginal pole at z = 1 for them).
            parts.append(np.where(self.ki > 0.0, ctrl[m:] + self.period * error, 0.0))
        return np.concatenate(parts)


def sampled_loop(kp, gamma, phi, rate_hz: float, inertia, motor_time_constant: float,
                 delay_samples: int = 1, extra_latency_s: float = 0.0,
                 discretisation: str = "zoh", ki=None, torque_scale: float = 1.0) -> SampledLoop:
    """Build the sampled NI loop of ``m`` axes.

    Parameters
    ----------
    kp : array_like, shape (m,)
        Stiffness per axis [N m/rad].
    gamma : array_like, shape (m,) or (m, m)
        Gamma (diagonal values or the full symmetric matrix, m = 3).
    phi : array_like, shape (m,)
        Phi diagonal [rad/(N m)].
    rate_hz : float
        Loop rate [Hz].
    inertia : array_like, shape (m,)
        Moments of inertia [kg m^2].
    motor_time_constant : float
        First-order motor lag [s]; 0 for none.
    delay_samples : int
        Whole samples of computation delay: the torque computed from sample k is applied from
        sample ``k + delay_samples`` on.
    extra_latency_s : float
        Further pure delay [s] (sensor or estimator latency), any fraction of a sample. Delays
        commute with the linear plant, so one lumped input delay models them exactly; the
        response it predicts is that of the *measured* attitude (the true attitude leads it by the
        sensor part of the latency).
    discretisation : {"zoh", "tustin"}
        The controller's filter discretisation.
    ki : array_like, shape (m,), optional
        Integral gain per axis [N m/(rad s)] (:mod:`ni_mav.control.integral`); None or zeros:
        the paper's law.
    torque_scale : float
        The torque the vehicle produces per unit commanded (1: the model is right); the gain
        margin and the uncertainty box vary it (:mod:`ni_mav.analysis.robustness`).

    Returns
    -------
    SampledLoop
    """
    if delay_samples < 0 or extra_latency_s < 0:
        raise ValueError("delays must be non-negative")
    kp = np.atleast_1d(np.asarray(kp, dtype=float))
    m = kp.size
    period = 1.0 / rate_hz
    delay = delay_samples * period + extra_latency_s
    whole, fraction = split_delay(delay, period)
    a_c, b_c = plant_matrices(_vector(inertia, m), motor_time_constant)
    b_c = b_c * float(torque_scale)
    # Over one period the plant sees u_{k-n-1} for the first `fraction` s, then u_{k-n}.
    a_rest, b_rest = _zoh(a_c, b_c, period - fraction)
    _, b_first = _zoh(a_c, b_c, fraction)
    plant_a, _ = _zoh(a_c, b_c, period)
    gamma_m = _matrix(gamma, m)
    filt = axis_filter(gamma_m if m > 1 else gamma_m[0, 0], _vector(phi, m), period, discretisation)
    return SampledLoop(period=period, delay_s=delay, kp=kp, filter=filt, plant_a=plant_a,
                       gamma_new=b_rest, gamma_old=a_rest @ b_first, delay_whole=whole,
                       held=whole + (1 if fraction > 0 else 0),
                       ki=None if ki is None else _vector(ki, m))


def equivalent_s_poles(z: np.ndarray, period: float) -> np.ndarray:
    """Continuous-time equivalents ``s = ln(z) / T`` [1/s] of non-zero discrete poles."""
    z = np.asarray(z, dtype=complex)
    z = z[np.abs(z) > 1e-12]
    return np.log(z) / period


def dominant_damping(s_poles: np.ndarray) -> tuple[float | None, float | None]:
    """Damping ratio and natural frequency [rad/s] of the slowest complex pair (``None`` if none).

    The dominant pair is the complex pair with the largest real part (closest to the imaginary
    axis); real poles have no damping ratio.
    """
    s_poles = np.asarray(s_poles, dtype=complex)
    complex_poles = s_poles[np.abs(s_poles.imag) > 1e-9 * np.maximum(1.0, np.abs(s_poles))]
    if complex_poles.size == 0:
        return None, None
    pole = complex_poles[np.argmax(complex_poles.real)]
    natural = float(np.abs(pole))
    return float(-pole.real / natural), natural
