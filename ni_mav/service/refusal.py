"""A refused mode request, said once in words with what to fix (pure).

The autopilot refuses a mode either with its ``COMMAND_ACK`` or, as real PX4 v1.13 does when its
RC-loss failsafe forbids OFFBOARD, by acknowledging and then staying where it was
(:class:`ni_mav.service.vehicle.ModeRefusal`). The text quotes the autopilot's STATUSTEXT when
one came (PX4 v1.14+ sends none to a companion link) and names the parameter to change.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

#: ``COM_RCL_EXCEPT`` bit that exempts OFFBOARD from PX4's RC-loss failsafe.
RCL_EXCEPT_OFFBOARD = 4


def refusal_text(profile, refusal, rcl_except: int | None) -> str:
    """One line: what was asked, what the autopilot did, why, and what to set.

    Parameters
    ----------
    profile : ni_mav.service.flavour.AutopilotFlavour
    refusal : ni_mav.service.vehicle.ModeRefusal
    rcl_except : int or None
        PX4 ``COM_RCL_EXCEPT`` as read at configure (None: unknown).
    """
    wanted = profile.mode_name(refusal.requested)
    got = profile.mode_name(refusal.reported)
    said = f' (autopilot: "{refusal.statustext}")' if refusal.statustext else ""
    if refusal.result == mavlink.MAV_RESULT_ACCEPTED:
        head = f"the autopilot acknowledged {wanted} but stayed in {got}{said}"
    else:
        head = f"the autopilot refused {wanted} (MAV_RESULT {refusal.result}){said}"
    return head + _hint(profile, refusal, rcl_except)


def _hint(profile, refusal, rcl_except: int | None) -> str:
    if profile.name != "px4" or refusal.requested != profile.offboard_mode:
        return ""
    if refusal.result == mavlink.MAV_RESULT_ACCEPTED:
        if rcl_except is not None and not rcl_except & RCL_EXCEPT_OFFBOARD:
            return (f": PX4's RC-loss failsafe keeps it out of OFFBOARD without RC "
                    f"(COM_RCL_EXCEPT = {rcl_except}); set COM_RCL_EXCEPT = "
                    f"{rcl_except | RCL_EXCEPT_OFFBOARD}")
        return ": a PX4 failsafe keeps it out (no RC and COM_RCL_EXCEPT, or no position estimate)"
    if refusal.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED:
        return (": PX4 sees no valid set-point stream (PX4 v1.14+ ignores "
                'SET_ACTUATOR_CONTROL_TARGET: use [output] mode = "rates")')
    return ""
