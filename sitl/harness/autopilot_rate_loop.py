"""The autopilot's rate loop as the offline harness flies it in ``rates`` mode, from a
:class:`ni_mav.analysis.rate_loop.RateLoop` (the vehicle's parameters, a saved parameter file or
the defaults).

The same controllers the SITL's autopilots run:

* PX4: :class:`ni_mav.control.px4_cascade.Px4Cascade`'s rate stage (``K P``, ``K I``, ``K D`` on
  the angular acceleration low-passed at ``IMU_DGYRO_CUTOFF``, ``FF``), on the gyro low-passed at
  ``IMU_GYRO_CUTOFF`` (PX4-Autopilot ``src/lib/rate_control/rate_control.cpp``).
* ArduCopter: :class:`ni_mav.control.ardupilot_cascade.ArduPilotCascade` with body-rate inputs
  (``AC_AttitudeControl::input_rate_bf_roll_pitch_yaw``: the rates move an attitude target, the
  angle P tracks it, then the ``ATC_RAT_*`` PIDs with their filters, on the gyro low-passed at
  ``INS_GYRO_FILTER``). It needs the vehicle's attitude, hence :attr:`uses_attitude`.

Each returns the torque it asks for [N m] in the autopilot's own mixer units
(:meth:`ni_mav.airframe.Airframe.for_autopilot`), which :meth:`AutopilotRateLoop.update` turns
into the harness airframe's normalised torque.
"""

from __future__ import annotations

import numpy as np

from ni_mav.analysis.rate_loop import RateLoop
from ni_mav.control.ardupilot_cascade import ArduPilotCascade
from ni_mav.control.px4_cascade import Biquad, Px4Cascade


def harness_rate_hz(rate_loop_hz: float, physics_rate_hz: float) -> float:
    """The autopilot rate nearest to ``rate_loop_hz`` that a whole number of physics steps make
    (ArduPilot's 400 Hz on a 1 kHz physics step runs at 500 Hz, as the linear model rounds it)."""
    every = max(1, int(round(physics_rate_hz / rate_loop_hz)))
    return physics_rate_hz / every


class AutopilotRateLoop:
    """One autopilot's rate loop: ``update(rate_sp, gyro, quaternion)`` -> the harness airframe's
    normalised torque (module docstring).

    Parameters
    ----------
    rate_loop : RateLoop
        Gains, filters and rate of the autopilot's loop.
    airframe : ni_mav.airframe.Airframe
        The harness's airframe (its normalisation is the harness's).
    physics_rate_hz : float
        The harness's physics rate [Hz]: the loop runs at :func:`harness_rate_hz`.
    """

    uses_attitude = True

    def __init__(self, rate_loop: RateLoop, airframe, physics_rate_hz: float) -> None:
        self.loop = rate_loop
        self.rate_hz = harness_rate_hz(rate_loop.rate_hz, physics_rate_hz)
        flown = airframe.for_autopilot(rate_loop.flavour)
        self.effectiveness = flown.control_effectiveness
        self.torque_to_controls = np.linalg.inv(airframe.control_effectiveness)
        if rate_loop.flavour == "px4":
            self.cascade = Px4Cascade(self.rate_hz, self.effectiveness, rate_p=rate_loop.p,
                                      rate_i=rate_loop.i, rate_d=rate_loop.d, rate_k=rate_loop.k,
                                      rate_ff=rate_loop.ff,
                                      dgyro_cutoff_hz=rate_loop.dgyro_cutoff_hz or None)
            self.gyro_filter = Biquad.lowpass(rate_loop.gyro_cutoff_hz or None, self.rate_hz)
        else:
            self.cascade = ArduPilotCascade(
                self.rate_hz, self.effectiveness, angle_p=rate_loop.angle_p, rate_p=rate_loop.p,
                rate_i=rate_loop.i, rate_d=rate_loop.d, rate_ff=rate_loop.ff,
                filter_target_hz=rate_loop.filter_target_hz,
                filter_error_hz=rate_loop.filter_error_hz,
                filter_derivative_hz=rate_loop.filter_derivative_hz,
                gyro_filter_hz=rate_loop.gyro_cutoff_hz)
            self.gyro_filter = None
        self.reset()

    def reset(self) -> None:
        """Integrators and filters start again; ArduPilot's attitude target starts at the next
        attitude."""
        self.cascade.reset()
        if self.gyro_filter is not None:
            self.gyro_filter.reset()

    def update(self, rate_setpoint, gyro, quaternion) -> np.ndarray:
        """One autopilot tick.

        Parameters
        ----------
        rate_setpoint : array_like, shape (3,)
            The companion's body-rate set-point [rad/s].
        gyro : array_like, shape (3,)
            The raw gyro [rad/s].
        quaternion : array_like, shape (4,)
            The vehicle's attitude ``[w, x, y, z]`` (ArduPilot's rate input integrates a target
            from it).

        Returns
        -------
        numpy.ndarray, shape (3,)
            Normalised torque in the harness airframe's units.
        """
        if self.loop.flavour == "px4":
            rates = self.gyro_filter.step(np.asarray(gyro, dtype=float))
            torque = self.cascade.update_rates(rate_setpoint, rates)
        else:
            target = self.cascade.shaped_rate_target_from_rates(quaternion, rate_setpoint, gyro)
            torque = self.cascade.update_rates(target, gyro)
        return self.torque_to_controls @ torque

    def status(self) -> dict:
        """The cascade's status (rate set-point, torque, integrators)."""
        return self.cascade.status()
