"""Reference prefilter that cancels the NI loop's slow closed-loop zero (two-degree-of-freedom).

Linearised per axis, the NI law is ``tau = -[kp s + Gamma (kp phi - 1)]/(s + Gamma phi) e``
(DESIGN.md section 2), so the reference reaches the attitude through the numerator zero
``s = -z`` with ``z = Gamma phi (1 - 1/(kp phi))``. With the certificate's ``gamma`` close to 1 that
zero sits near the origin, next to a closed-loop pole, and every small reference step overshoots by
tens of percent (48 % for the default gains) while the law itself is well damped. Passing the
reference through ``z/(s + z)`` cancels the zero: small steps then follow the closed loop's own
poles. It shapes the reference only; the feedback law, its certificate and its disturbance
rejection are unchanged, and no rate data is involved.

Yaw is filtered on the circle: each update moves the filter by the wrapped difference to the new
reference, so a reference crossing +-180 deg is followed the short way.
"""

from __future__ import annotations

import numpy as np

from ni_mav.control.angles import wrap_pi_scalar

#: Sample spacings whose poles are kept (as :data:`ni_mav.control.ni.COEFFICIENT_CACHE_SIZE`).
POLE_CACHE_SIZE = 64


def cancelled_zero(kp, gamma, phi) -> np.ndarray:
    """The NI loop's reference zero per axis, ``z = Gamma phi (1 - 1/(kp phi))`` [rad/s].

    Parameters
    ----------
    kp : array_like, shape (3,)
        Stiffness [N m/rad].
    gamma : array_like, shape (3,) or (3, 3)
        Gamma; for a full matrix its diagonal is used (the per-axis zero of the decoupled loop).
    phi : array_like, shape (3,) or float
        Phi diagonal [rad/(N m)].
    """
    kp = np.asarray(kp, dtype=float)
    gamma = np.asarray(gamma, dtype=float)
    gamma = np.diag(gamma) if gamma.ndim == 2 else gamma
    phi = np.broadcast_to(np.asarray(phi, dtype=float), (3,))
    return gamma * phi * (1.0 - 1.0 / (kp * phi))


class ReferencePrefilter:
    """First-order low-pass ``z/(s + z)`` per axis, sampled exactly (zero-order hold).

    Parameters
    ----------
    bandwidth : array_like, shape (3,)
        Pole ``z`` per axis [rad/s] (see :func:`cancelled_zero`).
    rate_hz : float
        Update rate [Hz].
    axes : array_like of 3 bool, optional
        Which axes are shaped (roll, pitch, yaw); the others pass the reference through.
    """

    def __init__(self, bandwidth, rate_hz: float, axes=(True, True, True)) -> None:
        bandwidth = np.asarray(bandwidth, dtype=float)
        if bandwidth.shape != (3,) or not np.all(np.isfinite(bandwidth)) or np.any(bandwidth <= 0):
            raise ValueError(f"bandwidth must be 3 positive values [rad/s], got {bandwidth.tolist()}")
        self.bandwidth = bandwidth
        self.axes = np.asarray(axes, dtype=bool)
        self.period = 1.0 / float(rate_hz)
        self.pole = self._pole(self.period)
        self._poles = {self.period: self.pole}
        self._state: np.ndarray | None = None

    def _pole(self, dt: float) -> np.ndarray:
        return np.where(self.axes, np.exp(-self.bandwidth * dt), 0.0)

    def reset(self, reference=None) -> None:
        """Start from ``reference`` [rad] (the attitude at engagement), or from the next input."""
        self._state = None if reference is None else np.asarray(reference, dtype=float).copy()

    def update(self, reference, start=None, dt: float | None = None) -> np.ndarray:
        """Advance one sample and return the shaped reference [rad] (yaw wrapped to (-pi, pi]).

        ``start`` [rad] is where a freshly reset filter begins (the current attitude, so that a
        reference that differs from the attitude at engagement is shaped too); by default it
        begins at ``reference``. ``dt`` [s] is the sample spacing (default the fixed period); the
        filter is sampled exactly for it.
        """
        # Floats, not 3-vector numpy operations: this runs on every sample (a few microseconds).
        r0, r1, r2 = (float(x) for x in reference)
        if self._state is None:
            self._state = np.array([r0, r1, r2] if start is None else [float(x) for x in start])
        pole = self.pole if dt is None else self._poles.get(dt)
        if pole is None:
            pole = self._pole(dt)
            if len(self._poles) < POLE_CACHE_SIZE:
                self._poles[dt] = pole
        s0, s1, s2 = self._state.tolist()
        p0, p1, p2 = pole.tolist()
        step2 = wrap_pi_scalar(r2 - s2)
        self._state = np.array([s0 + (1.0 - p0) * (r0 - s0), s1 + (1.0 - p1) * (r1 - s1),
                                wrap_pi_scalar(s2 + (1.0 - p2) * step2)])
        return self._state.copy()


class PrefilteredController:
    """An attitude controller whose reference first goes through a :class:`ReferencePrefilter`.

    It has the controller's interface (``update(attitude, reference)``, ``reset()``,
    ``status()``) and forwards every other attribute to the wrapped controller.
    """

    def __init__(self, controller, prefilter: ReferencePrefilter) -> None:
        self.controller = controller
        self.prefilter = prefilter
        self._shaped = None

    def reset(self, *args, **kwargs) -> None:
        """Reset the controller; the prefilter restarts from the next attitude it sees."""
        self.controller.reset(*args, **kwargs)
        self.prefilter.reset()

    def update(self, attitude, reference, dt: float | None = None) -> np.ndarray:
        """Shape the reference, then run the controller [N m] (``dt``: the sample spacing [s])."""
        self._shaped = self.prefilter.update(reference, start=attitude, dt=dt)
        return self.controller.update(attitude, self._shaped, dt=dt)

    def status(self) -> dict:
        """The controller's status plus the shaped reference [rad]."""
        status = dict(self.controller.status())
        status["shaped_reference"] = None if self._shaped is None else self._shaped.copy()
        return status

    def __getattr__(self, name):
        if name in ("controller", "prefilter"):  # not set yet (e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.controller, name)


def build_attitude_controller(controller_config, rate_hz: float, prefilter=True):
    """The service's NI controller from a :class:`ni_mav.config.ControllerConfig`.

    Parameters
    ----------
    controller_config : ControllerConfig
        Gains and limits.
    rate_hz : float
        Loop rate [Hz].
    prefilter : bool or 3 bools
        Shape the reference of these axes (roll, pitch, yaw) with the zero-cancelling
        :class:`ReferencePrefilter` (``[reference] prefilter``). Ignored when some ``kp phi <= 1``
        (the zero is then unstable and cannot be cancelled).
    """
    from ni_mav.control.ni import NIAttitudeController

    law = NIAttitudeController.from_config(controller_config, rate_hz)
    bandwidth = cancelled_zero(controller_config.kp, controller_config.gamma_matrix,
                               controller_config.phi)
    axes = np.broadcast_to(np.asarray(prefilter, dtype=bool), (3,))
    if not axes.any() or np.any(bandwidth <= 0.0):
        # kp phi <= 1 (uncertified gains, flown only with allow_uncertified) puts the zero in the
        # right half-plane, where no stable prefilter can cancel it: fly the law alone.
        return law
    return PrefilteredController(law, ReferencePrefilter(bandwidth, rate_hz, axes))
