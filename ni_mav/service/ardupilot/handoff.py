"""Which ArduCopter mode to hand the vehicle back to (``[safety] ardupilot_handoff_mode = "auto"``).

The hand-back mode must hold the vehicle without a pilot when no pilot is flying. What each
ArduCopter mode does with the sticks (``ArduCopter/mode_althold.cpp``, ``mode_loiter.cpp``,
``mode_brake.cpp``; ``Copter::get_pilot_desired_climb_rate`` in ``Attitude.cpp``):

* ALT_HOLD and LOITER take their climb rate from the throttle stick. With a receiver whose
  throttle is low (ArduPilot's own SITL headless, or a transmitter left at idle) they descend at
  ``PILOT_SPEED_DN`` (measured on real ArduCopter SITL: 2.5 m/s, on the ground 4.5 s after a
  hand-back from 10 m); with no receiver at all the demand is 0. LOITER also holds position.
* BRAKE holds position and reads no stick; LOITER and BRAKE need a position estimate.
* LAND descends under control and disarms on the ground.

So: a pilot is flying when ``RC_CHANNELS`` shows a receiver with the throttle centred; then the
pilot's modes (LOITER with a position estimate, ALT_HOLD without). Otherwise a mode that holds
by itself: BRAKE with a position estimate, else a controlled LAND (logged loudly).
"""

from __future__ import annotations

from ni_mav.modes import ArduCopterMode


def ardupilot_handoff(rc_centred: bool | None, position_fresh: bool) -> tuple[int, str]:
    """The hand-back mode and the reason, in words.

    Parameters
    ----------
    rc_centred : bool or None
        None: no receiver delivers; else whether its throttle stick is centred.
    position_fresh : bool
        A recent ``LOCAL_POSITION_NED`` (ArduPilot sends it only with a position estimate).
    """
    pilot = {None: "no RC receiver", True: "RC throttle centred",
             False: "RC throttle not centred"}[rc_centred]
    if rc_centred:
        if position_fresh:
            return int(ArduCopterMode.LOITER), f"{pilot}, position estimate: LOITER"
        return int(ArduCopterMode.ALT_HOLD), f"{pilot}, no position estimate: ALT_HOLD"
    if position_fresh:
        return int(ArduCopterMode.BRAKE), f"{pilot}, position estimate: BRAKE (holds, reads no stick)"
    return int(ArduCopterMode.LAND), (f"{pilot} and no position estimate: nothing holds the "
                                      "vehicle by itself, LANDING")
