"""Velocity-free integral action on the attitude error, with anti-windup (beyond the paper).

The paper's law (``ki = 0``) has no integrator: under a constant disturbance torque ``d`` it
leaves a standing error ``d / (kp - 1/phi)``. With ``ki > 0`` the generalised torque gains a term

    tau_i = -Ki z,    z' = e    (per axis; e = eta - eta_ref, rad; z in rad s),

which removes that error. It integrates the attitude error, never a rate, so the law stays
velocity-free. It is sampled with the filter's convention (:class:`ni_mav.control.ni.
NIAttitudeController`): each update uses ``z_k``, then steps ``z`` one period ahead with the error
just measured, and when the next sample shows another spacing that step is redone over the true
spacing.

Anti-windup:

* no integration on an axis while its output torque is clipped and integrating would push it
  further into the clip (the error and the clipped torque have opposite signs there, since the
  term is ``-Ki z``);
* ``|Ki z|`` never exceeds ``limit`` [N m] per axis (``[controller] integral_limit_nm``).

Stability with ``ki > 0`` is not the paper's theorem: ``ni-mav check`` certifies it on the sampled
linearised loop with the integrator in it (:func:`ni_mav.analysis.linear.sampled_loop`).

Pure floats (three axes), no numpy: this runs on every sample.
"""

from __future__ import annotations

import math


class AttitudeIntegral:
    """The integral term of three axes.

    Parameters
    ----------
    ki : sequence of 3 float
        Integral gain per axis [N m/(rad s)], >= 0 (0 leaves that axis without one).
    limit : sequence of 3 float
        Largest ``|Ki z|`` per axis [N m], > 0.
    period : float
        The loop period T [s] the state is stepped by ahead of time.
    """

    def __init__(self, ki, limit, period: float) -> None:
        self.ki = tuple(float(k) for k in ki)
        self.limit = tuple(float(x) for x in limit)
        if len(self.ki) != 3 or any(not math.isfinite(k) or k < 0.0 for k in self.ki):
            raise ValueError(f"ki must be 3 finite values >= 0, got {list(ki)}")
        if len(self.limit) != 3 or any(not math.isfinite(x) or x <= 0.0 for x in self.limit):
            raise ValueError(f"integral limit must be 3 finite positive values, got {list(limit)}")
        self.period = float(period)
        self._z_limit = tuple(x / k if k > 0.0 else 0.0 for x, k in zip(self.limit, self.ki))
        self.reset()

    def reset(self) -> None:
        """Empty the integrator (bumpless: the term starts from 0 N m)."""
        self.z = [0.0, 0.0, 0.0]
        self._previous: tuple | None = None
        #: The term as the last :meth:`torque` gave it [N m] (for the records).
        self.last_torque = (0.0, 0.0, 0.0)

    def redo(self, dt: float) -> None:
        """The sample came ``dt`` [s] after the last one, not one period: redo the last step."""
        if self._previous is not None:
            z, error, allowed = self._previous
            self.z = self._stepped(z, error, allowed, dt)

    def torque(self) -> tuple[float, float, float]:
        """``-Ki z`` per axis [N m] (generalised torque, as ``-Kp e + v``)."""
        ki, z = self.ki, self.z
        self.last_torque = (-ki[0] * z[0], -ki[1] * z[1], -ki[2] * z[2])
        return self.last_torque

    def advance(self, error, body_torque, saturated) -> None:
        """Step one period ahead with the error ``e`` [rad] just used.

        Parameters
        ----------
        error : sequence of 3 float
            ``e = eta - eta_ref`` [rad].
        body_torque : sequence of 3 float
            The torque sent [N m], after the clip.
        saturated : sequence of 3 bool
            Which axes the clip limited.
        """
        # Integrating e moves the term by -Ki T e: deeper into the clip when e and the clipped
        # torque have opposite signs.
        allowed = tuple(not (sat and e * tau < 0.0)
                        for e, tau, sat in zip(error, body_torque, saturated))
        previous = (tuple(self.z), tuple(error), allowed)
        self._previous = previous
        self.z = self._stepped(*previous, self.period)

    def _stepped(self, z, error, allowed, dt: float) -> list[float]:
        out = []
        for zi, ei, ok, bound, ki in zip(z, error, allowed, self._z_limit, self.ki):
            if ki == 0.0:
                out.append(0.0)
                continue
            zi = zi + dt * ei if ok else zi
            out.append(min(max(zi, -bound), bound))
        return out
