"""The SITL's RC receiver model: absent (the default, as in both real SITLs) or a pilot's sticks.

Real PX4 and ArduCopter SITLs run headless, with no pilot on any stick, and the SITL models the
same by default. Two parameters of the SITL's own (``SITL_*``, set with ``PARAM_SET`` like any
other parameter, or ``--param`` at boot) put a pilot on the sticks:

====================  =====  =====  ==========================================================
name                  PX4    Ardu   meaning
====================  =====  =====  ==========================================================
``SITL_RC_PRESENT``   0      1      1: an RC receiver delivers pulses (roll, pitch, yaw centred)
``SITL_RC_THROTTLE``  0.5    0.0    throttle stick, 0 (low) .. 1 (high), 0.5 centred
====================  =====  =====  ==========================================================

The defaults differ because the real SITLs do: PX4's SITL has no receiver at all, while
ArduPilot's SITL simulates one (``SIM_RC_FAIL`` 0, ``libraries/SITL/SITL.cpp``) whose throttle
sits at its minimum when nobody moves it. That is why real ArduCopter SITL in ALT_HOLD sank at
2.5 m/s (``PILOT_SPEED_DN`` 0 = ``PILOT_SPEED_UP`` 250 cm/s) after a hand-back "without RC", and
held with the throttle centred.

What the autopilots do with the throttle stick in their altitude-holding pilot modes
(ArduCopter ALT_HOLD and LOITER, PX4 ALTCTL and POSCTL) is a climb-rate demand with a dead zone
around the centre: :func:`stick_climb_rate` (ArduCopter ``Copter::get_pilot_desired_climb_rate``,
``ArduCopter/Attitude.cpp``). Without a receiver that demand is 0, so ALT_HOLD and LOITER hold
height; with a receiver and the stick low, both descend. BRAKE and LAND never read the sticks.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

#: PWM of a stick at its low end, centre and high end [us].
PWM_LOW, PWM_CENTRE, PWM_HIGH = 1000, 1500, 2000
#: Half-width of the dead zone around mid-throttle, as a fraction of the stick's travel
#: (ArduCopter ``THR_DZ`` default 100 of a 0..1000 throttle: +-0.1).
THROTTLE_DEAD_ZONE = 0.1


@dataclass(frozen=True)
class RcInput:
    """What the receiver delivers now.

    Attributes
    ----------
    present : bool
        A receiver with a pilot is connected.
    throttle : float
        Throttle stick, 0 (low) .. 1 (high); 0 when absent (the autopilots read no pulses as low).
    """

    present: bool
    throttle: float

    @classmethod
    def from_params(cls, params) -> "RcInput":
        """From a parameter store holding ``SITL_RC_PRESENT`` and ``SITL_RC_THROTTLE``."""
        present = bool(round(params["SITL_RC_PRESENT"]))
        throttle = min(max(float(params["SITL_RC_THROTTLE"]), 0.0), 1.0) if present else 0.0
        return cls(present, throttle)

    def channels_pwm(self, count: int = 8) -> list[int]:
        """Channel values [us]: roll, pitch, yaw centred, throttle (channel 3) from the stick."""
        values = [PWM_CENTRE] * count
        values[2] = int(round(PWM_LOW + self.throttle * (PWM_HIGH - PWM_LOW)))
        return values


def stick_climb_rate(throttle: float, speed_up: float, speed_down: float,
                     dead_zone: float = THROTTLE_DEAD_ZONE) -> float:
    """Climb-rate demand [m/s, up positive] of a throttle stick (0..1), as ArduCopter's
    ``get_pilot_desired_climb_rate`` shapes it (PX4's ``MPC_HOLD_DZ`` likewise): 0 inside
    ``0.5 +- dead_zone``, then linear to ``+speed_up`` at full stick and ``-speed_down`` at zero
    stick."""
    low, high = 0.5 - dead_zone, 0.5 + dead_zone
    if throttle < low:
        return -speed_down * (low - throttle) / low
    if throttle > high:
        return speed_up * (throttle - high) / (1.0 - high)
    return 0.0


#: ``SITL_RC_*`` defaults per flavour (module docstring).
RC_PARAM_DEFAULTS = {"px4": {"SITL_RC_PRESENT": 0, "SITL_RC_THROTTLE": 0.5},
                     "ardupilot": {"SITL_RC_PRESENT": 1, "SITL_RC_THROTTLE": 0.0}}


def rc_channels_message(rc: RcInput, time_boot_ms: int, ardupilot: bool):
    """``RC_CHANNELS`` (65), or None where the autopilot sends none.

    ArduPilot always sends it when asked (``GCS_MAVLINK::send_rc_channels``), with
    ``chancount`` 0 and zero values without a receiver; PX4 publishes it only from a receiver's
    input, so with none there is nothing to send.
    """
    if not rc.present and not ardupilot:
        return None
    values = rc.channels_pwm(18) if rc.present else [0] * 18
    count = 8 if rc.present else 0
    rssi = 200 if rc.present else 0
    return mavlink.MAVLink_rc_channels_message(time_boot_ms & 0xFFFFFFFF, count, *values, rssi)
