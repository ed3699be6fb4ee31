"""How long the autopilot keeps flying the last set-point of a dead companion, and what then.

A companion can die at any instant (SIGKILL, a crash, a cut cable). The autopilot then keeps its
last set-point in force for a *hold time* before its own failsafe acts, and every set-point must be
safe to hold that long:

=====================  ===================  =====================================================
autopilot              hold time            what is held, then
=====================  ===================  =====================================================
PX4 v1.13 / v1.14+     ``COM_OF_LOSS_T``    actuator: the last torque, open loop (outputs frozen);
                       (default 1.0 s)      rates: the last body rates; attitude: the last attitude.
                                            Then ``COM_OBL_ACT`` (v1.13, no RC; default Land) or
                                            ``COM_OBL_RC_ACT`` (v1.13 with RC, and v1.14+ always;
                                            default Position, which without RC descends).
ArduCopter             ``GUID_TIMEOUT``     rates: the last body rates (the attitude target keeps
                       (default 3 s,        integrating them); attitude: the last attitude. Then
                       floor 0.1 s)         level, climb rate 0, no STATUSTEXT.
=====================  ===================  =====================================================

A rate-only set-point held for 3 s is what flipped a real ArduCopter (43 deg/s for 3 s). The
service therefore (a) bounds the hold time: ``[safety] max_autopilot_hold_s`` with
``autopilot_hold = "set"`` (write the parameter and read it back), ``"refuse"`` (do not fly) or
``"warn"``; and (b) in ``rates`` mode clips the body rates so that holding any of them for the
hold time turns the vehicle by at most ``[safety] max_hold_excursion_deg``
(:func:`rate_ceiling`). Pure functions: the configurator does the I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ni_mav.errors import ConfigError

#: PARAM_VALUE carries float32: 0.1 reads back as 0.10000000149 [s].
FLOAT32_SLACK = 1e-6
#: The parameter that holds each autopilot's hold time, and its floor [s] (ArduCopter uses
#: ``MAX(GUID_TIMEOUT, 0.1)``, ``mode_guided.cpp``; PX4 allows 0).
HOLD_PARAMETER = {"px4": ("COM_OF_LOSS_T", 0.0), "ardupilot": ("GUID_TIMEOUT", 0.1)}
HOLD_POLICIES = ("set", "refuse", "warn")

#: PX4 v1.13 ``COM_OBL_ACT`` (no RC) and ``COM_OBL_RC_ACT`` (RC); v1.14+ ``COM_OBL_RC_ACT``.
OBL_ACT_V113 = {-1: "Disabled", 0: "Land", 1: "Hold", 2: "Return", 3: "Terminate", 4: "Lockdown"}
OBL_RC_ACT_V113 = {-1: "Disabled", 0: "Position", 1: "Altitude", 2: "Manual", 3: "Return",
                   4: "Land", 5: "Hold", 6: "Terminate", 7: "Lockdown"}
OBL_RC_ACT_V114 = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land",
                   5: "Hold", 6: "Terminate", 7: "Disarm"}
#: Actions that keep a vehicle in the air without a pilot (Land is controlled, so acceptable).
SELF_HOLDING_ACTIONS = frozenset({"Hold", "Return", "Land"})


@dataclass(frozen=True)
class HoldPlan:
    """What to do about the hold time read from the vehicle.

    Attributes
    ----------
    parameter : str
        ``COM_OF_LOSS_T`` or ``GUID_TIMEOUT``.
    read : float or None
        Its value on the vehicle [s] (None: unreadable).
    write : float or None
        The value to write (``"set"`` policy), or None.
    effective : float
        The hold time the service assumes afterwards [s] (the read one, or the limit).
    message : str
        One line for the log, in words.
    """

    parameter: str
    read: float | None
    write: float | None
    effective: float
    message: str


def plan_hold(autopilot: str, read: float | None, limit: float, policy: str,
              source="<config>") -> HoldPlan:
    """Decide about the hold time ``read`` [s] against ``[safety] max_autopilot_hold_s``.

    Raises
    ------
    ConfigError
        With ``policy = "refuse"`` when the hold time is unknown or above ``limit``.
    """
    name, floor = HOLD_PARAMETER[autopilot]
    effective = max(read, floor) if read is not None else math.inf
    if effective <= limit + FLOAT32_SLACK:
        return HoldPlan(name, read, None, effective,
                        f"{name} = {read:g} s: a dead companion's last set-point is held "
                        f"{effective:g} s at most (limit {limit:g} s)")
    shown = "unreadable" if read is None else f"{read:g} s"
    if policy == "refuse":
        raise ConfigError(source, "[safety] autopilot_hold", policy,
                          f"a vehicle whose {name} is at most [safety] max_autopilot_hold_s = "
                          f"{limit:g} s (it is {shown}): set {name} to {limit:g} on the vehicle, "
                          f"or autopilot_hold = \"set\" to let the service do it")
    if policy == "set":
        target = max(limit, floor)
        return HoldPlan(name, read, target, target,
                        f"{name} = {shown} is above [safety] max_autopilot_hold_s = {limit:g} s: "
                        f"setting it to {target:g} s")
    return HoldPlan(name, read, None, effective,
                    f"{name} = {shown}: a dead companion's last set-point is held that long, above "
                    f"[safety] max_autopilot_hold_s = {limit:g} s (autopilot_hold = \"warn\")")


def rate_ceiling(max_rate, hold: float, max_excursion: float) -> np.ndarray:
    """Largest body rates [rad/s] for ``rates`` mode: ``[output] max_rate`` and, so that one held
    for ``hold`` [s] turns the vehicle at most ``max_excursion`` [rad], ``max_excursion / hold``."""
    max_rate = np.asarray(max_rate, dtype=float)
    if not math.isfinite(hold) or hold <= 0.0:
        return max_rate if hold <= 0.0 else np.zeros_like(max_rate)
    return np.minimum(max_rate, max_excursion / hold)


def px4_loss_action(version: int | None, params: dict, rc_present: bool) -> tuple[str, str]:
    """PX4's offboard-loss action: (parameter = value text, action name).

    ``version`` is ``major * 100 + minor`` (113 for v1.13). v1.13 and older (or unknown, with
    ``COM_OBL_ACT`` present): ``COM_OBL_ACT`` without RC, ``COM_OBL_RC_ACT`` with it; v1.14+:
    ``COM_OBL_RC_ACT``.
    """
    legacy = "COM_OBL_ACT" in params and (version is None or version <= 113)
    if legacy and not rc_present:
        name, table = "COM_OBL_ACT", OBL_ACT_V113
    else:
        name, table = "COM_OBL_RC_ACT", OBL_RC_ACT_V113 if legacy else OBL_RC_ACT_V114
    value = params.get(name)
    if value is None:
        return f"{name} unreadable", "unknown"
    action = table.get(int(value), f"unknown ({int(value)})")
    return f"{name} = {int(value)}", action


def loss_action_warning(described: str, action: str, rc_present: bool) -> str | None:
    """A warning when PX4's loss action would not hold the vehicle without a pilot, else None."""
    if action in SELF_HOLDING_ACTIONS or rc_present:
        return None
    return (f"PX4's offboard-loss action is {action} ({described}): without RC it does not hold "
            "the vehicle (Position mode with no stick input descends to the ground); set it to "
            "Hold (COM_OBL_ACT = 1 on v1.13, COM_OBL_RC_ACT = 5 on v1.14+) or Land")
