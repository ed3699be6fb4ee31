"""The velocity-free nonlinear negative-imaginary (NI) attitude law.

Ghallab & Petersen, "Velocity-Free Attitude Control of Quadrotors: A Nonlinear Negative Imaginary
Approach", Sections 4.1 (inner loop) and 4.2 (outer loop).

* Inner loop (paper eq. ``control_law``): ``tau = -Kp e + v`` with ``e = eta - eta_ref``.
* Outer loop (paper eq. ``SNI_controller``): the strictly-NI integral resonant controller
  ``C(s) = (sI + Gamma Phi)^-1 Gamma`` driven by ``e`` in positive feedback:
  ``v' = -Gamma Phi v + Gamma e``.
* Stability (paper Assumption 4 / final theorem): ``gamma^2 = max_i 1/(phi_i kp_i)^2 < 1``.
  :mod:`ni_mav.analysis.certificate` proves it for a gain set; this module only computes.

Only angles go in. There is no angular-velocity input of any kind: that is the point of the paper.
The class is pure: no I/O, no clock, no logging. The caller owns time: ``rate_hz`` fixes the
default sample period, and a sample-clocked caller passes each sample's true spacing (``dt``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ni_mav.control.angles import (PITCH_SINGULARITY_GUARD, attitude_error, euler_torque_to_body,
                                   wrap_pi_scalar)
from ni_mav.control.discretise import tustin, zoh
from ni_mav.control.integral import AttitudeIntegral

DISCRETISATIONS = ("zoh", "tustin")
#: Sample spacings whose filter coefficients are kept (ATTITUDE's time_boot_ms is whole ms, so a
#: sample-clocked loop meets a handful of distinct spacings).
COEFFICIENT_CACHE_SIZE = 64


@dataclass(frozen=True)
class DiscreteFilter:
    """State-space matrices of the sampled outer-loop filter ``x+ = A x + B e``, ``v = C x + D e``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


def as_gamma_matrix(gamma) -> np.ndarray:
    """Gamma as a 3x3 symmetric positive-definite matrix from 3 diagonal values or a 3x3 matrix.

    Raises
    ------
    ValueError
        If the shape is wrong or the matrix is not symmetric positive definite.
    """
    gamma = np.asarray(gamma, dtype=float)
    if gamma.shape == (3,):
        gamma = np.diag(gamma)
    if gamma.shape != (3, 3):
        raise ValueError(f"gamma must be 3 values or a 3x3 matrix, got shape {gamma.shape}")
    if not np.all(np.isfinite(gamma)) or not np.allclose(gamma, gamma.T, rtol=1e-12, atol=1e-12):
        raise ValueError("gamma must be a finite symmetric matrix")
    if np.linalg.eigvalsh(gamma).min() <= 0.0:
        raise ValueError("gamma must be positive definite")
    return gamma


def as_phi_vector(phi) -> np.ndarray:
    """Phi diagonal as 3 values, from one value (``Phi = phi I``, as in the paper) or 3 values."""
    phi = np.asarray(phi, dtype=float)
    phi = np.full(3, float(phi)) if phi.ndim == 0 else phi
    if phi.shape != (3,) or not np.all(np.isfinite(phi)) or np.any(phi <= 0.0):
        raise ValueError(f"phi must be one or 3 finite positive values, got {phi.tolist()}")
    return phi


def discretise_filter(gamma, phi, period: float, method: str = "zoh") -> DiscreteFilter:
    """Sample ``C(s) = (sI + Gamma Phi)^-1 Gamma`` at ``period`` seconds.

    Parameters
    ----------
    gamma : array_like
        Gamma (3 values or 3x3 SPD) [1/s per unit of phi].
    phi : array_like
        Phi diagonal (1 or 3 values) [rad/(N m)].
    period : float
        Sample period T [s].
    method : {"zoh", "tustin"}
        ``"zoh"`` (default) is exact for an error held constant over each period, which is what
        the fixed-rate service does: the discrete pole ``exp(-Gamma phi T)`` stays in (0, 1) for any
        T and the DC gain ``Phi^-1`` is preserved exactly. Tustin also preserves the DC gain but
        its pole ``(1 - a T/2)/(1 + a T/2)`` turns negative (ringing) once ``Gamma phi T > 2``.

    Returns
    -------
    DiscreteFilter
    """
    if method not in DISCRETISATIONS:
        raise ValueError(f"discretisation must be one of {DISCRETISATIONS}, got {method!r}")
    gamma_m = as_gamma_matrix(gamma)
    phi_v = as_phi_vector(phi)
    a_c = -gamma_m @ np.diag(phi_v)
    if method == "zoh":
        a, b = zoh(a_c, gamma_m, period)
        return DiscreteFilter(a=a, b=b, c=np.eye(3), d=np.zeros((3, 3)))
    return DiscreteFilter(*tustin(a_c, gamma_m, np.eye(3), np.zeros((3, 3)), period))


class NIAttitudeController:
    """Velocity-free NI attitude controller (paper Sections 4.1-4.2), sampled at a fixed rate.

    Parameters
    ----------
    kp : array_like, shape (3,)
        Inner-loop stiffness ``Kp = diag(kp)`` per axis (roll, pitch, yaw) [N m/rad], > 0.
    gamma : array_like, shape (3,) or (3, 3)
        Outer-loop ``Gamma``: diagonal values or a symmetric positive-definite matrix.
    phi : float or array_like, shape (3,)
        Outer-loop ``Phi = phi I`` (paper) or per-axis diagonal; the filter's DC gain is
        ``Phi^-1`` [N m/rad].
    rate_hz : float
        Fixed update rate [Hz]; ``update`` must be called once per period.
    torque_limit : float or array_like, shape (3,), optional
        Symmetric body-torque limit per axis [N m]. ``None`` means no clipping.
    discretisation : {"zoh", "tustin"}
        See :func:`discretise_filter`.
    ki : array_like, shape (3,), optional
        Integral gain on the attitude error per axis [N m/(rad s)] (beyond the paper; ``None`` or
        zeros: the paper's law). See :mod:`ni_mav.control.integral`.
    integral_limit : float or array_like, shape (3,), optional
        Largest ``|Ki z|`` per axis [N m]; default half the torque limit (1e3 N m without one).

    Notes
    -----
    The outer filter is a stable first-order lag (pole ``-Gamma Phi``), not an integrator, so
    clipping the output cannot wind anything up: the filter state stays bounded by
    ``Phi^-1 max|e|`` whatever the actuators do. The optional integral term has its own
    anti-windup (:class:`ni_mav.control.integral.AttitudeIntegral`).
    """

    def __init__(self, kp, gamma, phi, rate_hz: float, torque_limit=None,
                 discretisation: str = "zoh", ki=None, integral_limit=None) -> None:
        self.kp = np.asarray(kp, dtype=float)
        if self.kp.shape != (3,) or not np.all(np.isfinite(self.kp)) or np.any(self.kp <= 0):
            raise ValueError(f"kp must be 3 finite positive values, got {self.kp.tolist()}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.gamma = as_gamma_matrix(gamma)
        self.phi = as_phi_vector(phi)
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.torque_limit = None if torque_limit is None else _as_limit(torque_limit)
        self.discretisation = discretisation
        self.filter = discretise_filter(self.gamma, self.phi, self.period, discretisation)
        # Diagonal Gamma with ZOH: three scalar lags, computed with floats (no 3-vector numpy
        # operations: ~10x cheaper per call) and resampled exactly for any sample spacing.
        self.scalar_path = discretisation == "zoh" and not np.any(self.gamma - np.diag(np.diag(self.gamma)))
        self._poles = tuple(float(g) * float(p) for g, p in zip(np.diag(self.gamma), self.phi))
        self._coefficients: dict = {}
        self._matrix_filters: dict = {}
        self._kp = tuple(float(k) for k in self.kp)
        self._phi = tuple(float(p) for p in self.phi)
        self._limit = None if self.torque_limit is None else tuple(float(x) for x in self.torque_limit)
        self._state = np.zeros(3)
        self._previous = None
        self._last_error = np.zeros(3)
        self._last_torque = np.zeros(3)
        self._saturated = np.zeros(3, dtype=bool)
        self._updates = 0
        self.integral = _make_integral(ki, integral_limit, self.torque_limit, self.period)

    @classmethod
    def from_config(cls, controller, rate_hz: float, torque_limit=None) -> "NIAttitudeController":
        """Build from a :class:`ni_mav.config.ControllerConfig` and the loop rate [Hz]."""
        limit = controller.torque_limit if torque_limit is None else torque_limit
        return cls(controller.kp, controller.gamma, controller.phi, rate_hz,
                   torque_limit=limit, discretisation=controller.discretisation,
                   ki=controller.ki, integral_limit=controller.integral_limit)

    def reset(self, filter_state=None) -> None:
        """Clear the filter state (bumpless engagement when the reference equals the attitude).

        Parameters
        ----------
        filter_state : array_like, shape (3,), optional
            Initial ``v`` [N m]; zero by default, which gives zero torque at engagement when the
            reference starts at the current attitude.
        """
        self._state = np.zeros(3) if filter_state is None else _as_angles(filter_state, "filter_state").copy()
        self._previous = None
        self._last_error = np.zeros(3)
        self._last_torque = np.zeros(3)
        self._saturated = np.zeros(3, dtype=bool)
        self._updates = 0
        self.reset_integral()

    def reset_integral(self) -> None:
        """Empty the integral term (at engagement: it starts from 0 N m, bumpless)."""
        if getattr(self, "integral", None) is not None:
            self.integral.reset()

    def update(self, attitude, reference, dt: float | None = None) -> np.ndarray:
        """Advance one sample and return the body torque to apply now.

        Parameters
        ----------
        attitude : array_like, shape (3,)
            Measured (roll, pitch, yaw) [rad], ZYX Euler as MAVLink ``ATTITUDE``.
        reference : array_like, shape (3,)
            Reference (roll, pitch, yaw) [rad].
        dt : float, optional
            Time [s] since the previous sample (``ATTITUDE.time_boot_ms`` spacing), for a
            sample-clocked caller. Default: the fixed period ``1 / rate_hz``. Each update advances
            the filter by one period ahead of time (the previous error held, ZOH); a ``dt`` other
            than the period redoes that step from the previous state over the true spacing, so
            the filter stays exactly sampled when arrivals jitter.

        Returns
        -------
        numpy.ndarray, shape (3,)
            Body torque ``tau_B = W(eta)^-T (-Kp e + v)`` [N m], clipped to ``torque_limit``.

        Raises
        ------
        ValueError
            If either input is not 3 finite angles, or ``dt`` is not positive (the state is then
            left untouched).
        """
        if dt is not None and not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        if self.scalar_path:
            return self._update_scalar(attitude, reference, self.period if dt is None else dt)
        attitude = _as_angles(attitude, "attitude")
        error = attitude_error(attitude, _as_angles(reference, "reference"))
        if dt is not None and dt != self.period and self._previous is not None:
            flt = self._matrix_filter(dt)
            state, previous_error = self._previous
            self._state = flt.a @ state + flt.b @ previous_error
            if self.integral is not None:
                self.integral.redo(dt)
        flt = self.filter
        self._previous = (self._state.copy(), error)
        v = flt.c @ self._state + flt.d @ error
        torque_euler = -self.kp * error + v
        if self.integral is not None:
            torque_euler = torque_euler + np.array(self.integral.torque())
        torque = euler_torque_to_body(attitude, torque_euler)
        if self.torque_limit is not None:
            clipped = np.clip(torque, -self.torque_limit, self.torque_limit)
            self._saturated = clipped != torque
            torque = clipped
        if self.integral is not None:
            self.integral.advance(error.tolist(), torque.tolist(), self._saturated.tolist())
        self._state = flt.a @ self._state + flt.b @ error
        self._last_error = error
        self._last_torque = torque
        self._updates += 1
        return torque.copy()

    def _update_scalar(self, attitude, reference, dt: float) -> np.ndarray:
        """:meth:`update` for diagonal Gamma and ZOH, in floats (same maths, to 1e-12)."""
        roll, pitch, yaw = _three_finite(attitude, "attitude")
        ref = _three_finite(reference, "reference")
        e0, e1 = roll - ref[0], pitch - ref[1]
        e2 = wrap_pi_scalar(yaw - ref[2])
        integral = self.integral
        if dt != self.period and self._previous is not None:
            a, b = self._scalar_coefficients(dt)
            (x0, x1, x2), (p0, p1, p2) = self._previous
            self._state = np.array([a[0] * x0 + b[0] * p0, a[1] * x1 + b[1] * p1,
                                    a[2] * x2 + b[2] * p2])
            if integral is not None:
                integral.redo(dt)
        v0, v1, v2 = self._state.tolist()
        self._previous = ((v0, v1, v2), (e0, e1, e2))
        kp = self._kp
        t0, t1, t2 = v0 - kp[0] * e0, v1 - kp[1] * e1, v2 - kp[2] * e2
        if integral is not None:
            i0, i1, i2 = integral.torque()
            t0, t1, t2 = t0 + i0, t1 + i1, t2 + i2
        # tau_B = W^-T tau_eta in closed form (W of angles.euler_rate_matrix, pitch guarded).
        pitch_w = min(max(pitch, -PITCH_SINGULARITY_GUARD), PITCH_SINGULARITY_GUARD)
        sr, cr = math.sin(roll), math.cos(roll)
        u = (t2 + math.sin(pitch_w) * t0) / math.cos(pitch_w)
        torque = [t0, cr * t1 + sr * u, -sr * t1 + cr * u]
        saturated = [False, False, False]
        if self._limit is not None:
            for i, limit in enumerate(self._limit):
                if torque[i] > limit or torque[i] < -limit:
                    torque[i] = limit if torque[i] > 0.0 else -limit
                    saturated[i] = True
        if integral is not None:
            integral.advance((e0, e1, e2), torque, saturated)
        a, b = self._scalar_coefficients(self.period)
        self._state = np.array([a[0] * v0 + b[0] * e0, a[1] * v1 + b[1] * e1, a[2] * v2 + b[2] * e2])
        self._saturated = np.array(saturated)
        self._last_error = np.array([e0, e1, e2])
        self._last_torque = np.array(torque)
        self._updates += 1
        return np.array(torque)

    def _scalar_coefficients(self, dt: float):
        """ZOH of ``v' = -g p v + g e`` over ``dt``: ``a = exp(-g p dt)``, ``b = (1 - a) / p``."""
        cached = self._coefficients.get(dt)
        if cached is None:
            a = tuple(math.exp(-pole * dt) for pole in self._poles)
            cached = (a, tuple((1.0 - ai) / p for ai, p in zip(a, self._phi)))
            if len(self._coefficients) < COEFFICIENT_CACHE_SIZE:
                self._coefficients[dt] = cached
        return cached

    def _matrix_filter(self, dt: float) -> DiscreteFilter:
        """The sampled filter for a spacing other than the period (cached per spacing)."""
        cached = self._matrix_filters.get(dt)
        if cached is None:
            cached = discretise_filter(self.gamma, self.phi, dt, self.discretisation)
            if len(self._matrix_filters) < COEFFICIENT_CACHE_SIZE:
                self._matrix_filters[dt] = cached
        return cached

    @property
    def integral_torque(self) -> tuple[float, float, float]:
        """The integral term ``-Ki z`` used by the last update [N m] (zeros without one)."""
        return (0.0, 0.0, 0.0) if self.integral is None else self.integral.last_torque

    @property
    def filter_state(self) -> np.ndarray:
        """Current outer-loop state ``v`` [N m] (a copy)."""
        return self._state.copy()

    def status(self) -> dict:
        """Snapshot for logs and telemetry: error [rad], filter state and torque [N m], flags."""
        return {
            "error": self._last_error.copy(),
            "filter_state": self._state.copy(),
            "torque": self._last_torque.copy(),
            "saturated": self._saturated.copy(),
            "integral": np.array(self.integral_torque),
            "updates": self._updates,
        }


def _make_integral(ki, integral_limit, torque_limit, period: float):
    """The integral term, or None for the paper's law (no ``ki``, or all zero)."""
    if ki is None or not any(float(k) > 0.0 for k in np.ravel(ki)):
        return None
    if integral_limit is None:
        integral_limit = 0.5 * torque_limit if torque_limit is not None else 1e3
    return AttitudeIntegral(ki, _as_limit(integral_limit), period)


def _as_angles(values, name: str) -> np.ndarray:
    """Three finite numbers (angles [rad] or a filter state [N m]), else ``ValueError``."""
    values = np.asarray(values, dtype=float)
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{name} must be 3 finite values, got {values.tolist()}")
    return values


def _three_finite(values, name: str) -> tuple[float, float, float]:
    """Three finite floats from a 3-sequence, else ``ValueError`` (the float path's check)."""
    try:
        x, y, z = (float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 finite values, got {values!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be 3 finite values, got {[x, y, z]}")
    return x, y, z


def _as_limit(limit) -> np.ndarray:
    limit = np.asarray(limit, dtype=float)
    limit = np.full(3, float(limit)) if limit.ndim == 0 else limit
    if limit.shape != (3,) or not np.all(np.isfinite(limit)) or np.any(limit <= 0):
        raise ValueError(f"torque_limit must be one or 3 positive values, got {limit.tolist()}")
    return limit
