"""PX4's OFFBOARD failsafes as the real v1.13 and v1.15 commanders run them (pure functions).

Seen on real PX4 v1.13.3 (jMAVSim) and v1.15.4 (SIH) SITLs, and in the sources
(``src/modules/commander/commander_params.c``, ``Commander.cpp`` in v1.13;
``src/modules/commander/failsafe/failsafe.cpp`` in v1.14+):

* PX4 keeps a *main state* (what the user or companion asked for) apart from the *navigation
  state* it flies and reports in ``HEARTBEAT.custom_mode``. A failsafe changes only the second:
  OFFBOARD stays the main state, and when the cause clears (set-points resume) PX4 goes back to
  OFFBOARD by itself.
* Without RC, OFFBOARD is accepted (``COMMAND_ACK`` ACCEPTED) but the RC-loss failsafe keeps the
  vehicle in its current mode unless ``COM_RCL_EXCEPT`` bit 2 (4, "Offboard") is set.
* Set-points silent for ``COM_OF_LOSS_T`` (default 1.0 s) are an offboard loss. Until then the
  last set-point stays in force (actuator outputs frozen). The action is ``COM_OBL_ACT`` without
  RC and ``COM_OBL_RC_ACT`` with RC on v1.13; on v1.14+ ``COM_OBL_ACT`` is gone and
  ``COM_OBL_RC_ACT`` (default 0, Position) applies always. Position mode without RC descends to
  the ground (seen on v1.15.4: 10 m in about 11 s, then it stays armed).
* PX4 v1.14+ has no ``SET_ACTUATOR_CONTROL_TARGET`` handler: such set-points are not an offboard
  signal, and OFFBOARD is TEMPORARILY_REJECTED.
"""

from __future__ import annotations

from ni_mav.modes import Px4AutoSubMode, Px4MainMode, px4_custom_mode

PX4_VERSIONS = ("1.13", "1.15")
#: ``COM_RCL_EXCEPT`` bit that exempts OFFBOARD from the RC-loss failsafe.
RCL_EXCEPT_OFFBOARD = 4

LAND = px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.LAND)
HOLD = px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
RTL = px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.RTL)
POSCTL = px4_custom_mode(Px4MainMode.POSCTL)
ALTCTL = px4_custom_mode(Px4MainMode.ALTCTL)
MANUAL = px4_custom_mode(Px4MainMode.MANUAL)
STABILIZED = px4_custom_mode(Px4MainMode.STABILIZED)

#: v1.13 ``COM_OBL_ACT`` (no RC): 0 Land, 1 Hold, 2 Return.
OBL_ACT_V113 = {0: LAND, 1: HOLD, 2: RTL}
#: v1.13 ``COM_OBL_RC_ACT`` (RC present): 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land,
#: 5 Hold.
OBL_RC_ACT_V113 = {0: POSCTL, 1: ALTCTL, 2: MANUAL, 3: RTL, 4: LAND, 5: HOLD}
#: v1.14+ ``COM_OBL_RC_ACT``: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold
#: (6 Terminate and 7 Disarm are not flown by the SITL: treated as Land).
OBL_RC_ACT_V115 = {0: POSCTL, 1: ALTCTL, 2: STABILIZED, 3: RTL, 4: LAND, 5: HOLD, 6: LAND, 7: LAND}

# STATUSTEXTs as PX4 words them.
TEXT_NO_STICKS = "Failsafe enabled: No manual control stick input"
TEXT_LOSS_NO_RC = "Failsafe enabled: no RC and no offboard"
TEXT_LOSS = "Failsafe enabled: no offboard"
TEXT_ACTIVATED = "Failsafe mode activated"
TEXT_DEACTIVATED = "Failsafe mode deactivated"


def px4_param_defaults(version: str) -> dict[str, float]:
    """The failsafe parameters of ``version`` with PX4's defaults."""
    params = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_RCL_EXCEPT": 0}
    if version == "1.13":
        params["COM_OBL_ACT"] = 0
    return params


def offboard_loss_mode(version: str, params, rc_present: bool) -> int:
    """The navigation state PX4 flies after an offboard loss (``custom_mode``)."""
    if version == "1.13" and not rc_present:
        return OBL_ACT_V113.get(int(params["COM_OBL_ACT"]), LAND)
    table = OBL_RC_ACT_V113 if version == "1.13" else OBL_RC_ACT_V115
    return table.get(int(params["COM_OBL_RC_ACT"]), POSCTL)


def rc_failsafe_blocks_offboard(params, rc_present: bool) -> bool:
    """True when the RC-loss failsafe keeps PX4 out of OFFBOARD (no RC, bit 2 clear)."""
    return not rc_present and not int(params["COM_RCL_EXCEPT"]) & RCL_EXCEPT_OFFBOARD
