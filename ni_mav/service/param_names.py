"""The vehicle parameters the service reads, under every name (and unit) they have had.

ArduPilot 4.7+ renamed parameters and moved some from cm to m (seen on ArduCopter 4.8.0-dev):
``WPNAV_SPEED_UP``/``_DN`` (cm/s) are ``WP_SPD_UP``/``_DN`` (m/s). The service asks for the name
of the autopilot's generation first (:func:`ordered`) and falls back to the other; a name the
autopilot answers with ``PARAM_ERROR`` costs one round trip, not 3 s of retries. Renames that
matter to users setting a vehicle up by hand (``SR2_*`` -> ``MAVn_*``, ``ARMING_CHECK`` ->
``ARMING_SKIPCHK``, ``SYSID_THISMAV`` -> ``MAV_SYSID``, ``LAND_SPEED`` -> ``LAND_SPD_MS``,
``WPNAV_ACCEL_Z`` -> ``WP_ACC_Z``, ``ANGLE_MAX`` -> ``ATC_ANGLE_MAX``) are listed in
docs/deploy.md.
"""

from __future__ import annotations

from ni_mav.service.parameters import ParamName

#: ArduPilot's firmware version (major * 100 + minor) from which the new names are the first guess.
ARDUPILOT_RENAMED_FROM = 407

#: Largest climb / descent rate of GUIDED's climb-rate semantic [SI: m/s]; new name first.
ARDUPILOT_CLIMB_UP = (ParamName("WP_SPD_UP", 1.0, "m/s"), ParamName("WPNAV_SPEED_UP", 0.01, "cm/s"))
ARDUPILOT_CLIMB_DOWN = (ParamName("WP_SPD_DN", 1.0, "m/s"), ParamName("WPNAV_SPEED_DN", 0.01, "cm/s"))

#: The autopilot's rate-loop P gains (roll, pitch, yaw) [normalised torque per rad/s].
RATE_LOOP_P = {
    "px4": ("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
    "ardupilot": ("ATC_RAT_RLL_P", "ATC_RAT_PIT_P", "ATC_RAT_YAW_P"),
}


def ordered(names: tuple[ParamName, ...], version: int | None) -> tuple[ParamName, ...]:
    """``names`` (new first) in the order to try on ArduPilot ``version`` (old first before 4.7)."""
    if version is not None and version < ARDUPILOT_RENAMED_FROM:
        return tuple(reversed(names))
    return names


def described(names: tuple[ParamName, ...]) -> str:
    """``WP_SPD_UP (m/s) / WPNAV_SPEED_UP (cm/s)``."""
    return " / ".join(f"{n.name} ({n.unit})" if n.unit else n.name for n in names)
