"""The baselines the NI law is compared with, and the one interface they all share.

Every controller here is pure (no I/O, no clock) and is called once per fixed period::

    class AttitudeControllerProtocol:
        rate_hz: float        # the fixed update rate [Hz]; one update() per 1/rate_hz
        uses_gyro: bool       # False: NI, lead-PD, Lizarralde-Wen; True: PX4 / ArduPilot cascades
        def reset(self) -> None: ...
        def update(self, attitude, reference, gyro=None) -> np.ndarray: ...
        def status(self) -> dict: ...

* ``attitude``, ``reference``: (roll, pitch, yaw) [rad], ZYX Euler as MAVLink ``ATTITUDE``.
* ``gyro``: body rates (p, q, r) [rad/s], or ``None``. Controllers with ``uses_gyro = False`` never
  read it (pass anything); the cascades raise ``ValueError`` without it.
* The return value is the body torque [N m], shape (3,), already clipped to the controller's
  torque limit.

=========================  ==========================================  =========
controller                 what it is                                  gyro
=========================  ==========================================  =========
:class:`NIAdapter`         the NI law of ``ni.py`` behind this API     no
:class:`LeadPD`            lead-filtered PD, NI's linearised poles     no
:class:`LizarraldeWen`     passivity-based quaternion law (1996)       no
:class:`Px4Cascade`        PX4 mc_att_control + mc_rate_control        yes
:class:`ArduPilotCascade`  ArduCopter AC_AttitudeControl + AC_PID      yes
=========================  ==========================================  =========

The cascades also expose their rate loop alone (``update_rates(rate_setpoint, gyro)``) and a
quaternion entry point (``update_quaternion``) for the SITL's emulated autopilot. Only these
baseline modules may read a gyro; the NI path never does.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ni_mav.control.ardupilot_cascade import (
    ArduPilotAngleControl,
    ArduPilotCascade,
    ArduPilotRateControl,
    sqrt_controller,
)
from ni_mav.control.lead_pd import LeadPD
from ni_mav.control.lizarralde_wen import LizarraldeWen
from ni_mav.control.ni import NIAttitudeController
from ni_mav.control.px4_cascade import AttitudeControl, Px4Cascade, RateControl


@runtime_checkable
class AttitudeControllerProtocol(Protocol):
    """The calling convention of every attitude controller (see the module docstring)."""

    rate_hz: float
    uses_gyro: bool

    def reset(self) -> None:
        """Return to the initial state (integrators and filters cleared)."""

    def update(self, attitude, reference, gyro=None) -> np.ndarray:
        """One period: attitude, reference [rad] (and gyro [rad/s]) -> body torque [N m]."""

    def status(self) -> dict:
        """A snapshot of the internal state for logs and telemetry."""


class NIAdapter:
    """:class:`~ni_mav.control.ni.NIAttitudeController` behind the baseline interface.

    The gyro argument is accepted and dropped *here*, so it never reaches the NI law.
    """

    uses_gyro = False

    def __init__(self, controller: NIAttitudeController) -> None:
        self.controller = controller
        self.rate_hz = controller.rate_hz

    def reset(self) -> None:
        """Clear the NI filter state."""
        self.controller.reset()

    def update(self, attitude, reference, gyro=None) -> np.ndarray:
        """One NI period; ``gyro`` is ignored."""
        return self.controller.update(attitude, reference)

    def status(self) -> dict:
        """The NI controller's status."""
        return self.controller.status()


#: Names accepted by :func:`make_controller`.
CONTROLLER_NAMES = ("ni", "lead_pd", "lizarralde_wen", "px4", "ardupilot")


def make_controller(name: str, ni: NIAttitudeController, torque_scale=None):
    """One controller of :data:`CONTROLLER_NAMES`, configured consistently with an NI controller.

    The NI-matched baselines take the NI gains, rate and torque limit; the cascades take their
    autopilot's default gains, the NI rate and torque limit, and ``torque_scale``.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    ni : NIAttitudeController
        The NI law being benchmarked.
    torque_scale : array_like, shape (3,) or (3, 3), optional
        N m per unit normalised torque (``Airframe.control_effectiveness`` or its diagonal);
        required for the cascades.
    """
    if name == "ni":
        return NIAdapter(ni)
    if name == "lead_pd":
        return LeadPD.from_ni_controller(ni)
    if name == "lizarralde_wen":
        return LizarraldeWen.from_ni_controller(ni)
    if name in ("px4", "ardupilot"):
        if torque_scale is None:
            raise ValueError(f"the {name} cascade needs torque_scale (Airframe.torque_scale)")
        cls = Px4Cascade if name == "px4" else ArduPilotCascade
        return cls(ni.rate_hz, torque_scale, torque_limit=ni.torque_limit)
    raise ValueError(f"unknown controller {name!r}; choose one of {CONTROLLER_NAMES}")


__all__ = [
    "ArduPilotAngleControl",
    "ArduPilotCascade",
    "ArduPilotRateControl",
    "AttitudeControl",
    "AttitudeControllerProtocol",
    "CONTROLLER_NAMES",
    "LeadPD",
    "LizarraldeWen",
    "NIAdapter",
    "Px4Cascade",
    "RateControl",
    "make_controller",
    "sqrt_controller",
]
