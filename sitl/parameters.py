"""The small PX4 parameter set the SITL exposes over the MAVLink parameter protocol.

Ground stations and MAVSDK read the parameter list on connect; the SITL answers with the few
PX4 parameters that describe what it emulates (:func:`px4_param_specs` says which are live).

Integers are sent the way PX4 sends them, "bytewise" (the int32's bits in the float field,
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), which is what MAVSDK expects from PX4.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl.ardupilot_params import ParameterStore, ParamSpec
from sitl.px4_failsafe import px4_param_defaults
from sitl.rc import RC_PARAM_DEFAULTS

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclass
class Parameter:
    """One parameter: PX4 name (at most 16 characters), value, ``MAV_PARAM_TYPE``."""

    name: str
    value: float
    kind: int

    def wire_value(self) -> float:
        """The float that goes into ``PARAM_VALUE.param_value``."""
        if self.kind == INT32:
            return struct.unpack("<f", struct.pack("<i", int(self.value)))[0]
        return float(self.value)


def decode_wire_value(value: float, kind: int) -> float:
    """Inverse of :meth:`Parameter.wire_value` for an incoming ``PARAM_SET``."""
    if kind == INT32:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


def px4_param_specs(version: str, hover_throttle: float, system_id: int) -> tuple[ParamSpec, ...]:
    """The SITL's PX4 parameters of ``version`` ("1.13" or "1.15"), with PX4's defaults.

    Live ones change the SITL's behaviour: the OFFBOARD failsafe set (:mod:`sitl.px4_failsafe`:
    ``COM_OF_LOSS_T``, ``COM_OBL_ACT`` on v1.13 only, ``COM_OBL_RC_ACT``, ``COM_RCL_EXCEPT``) and
    the SITL's RC model (:mod:`sitl.rc`: ``SITL_RC_PRESENT``, ``SITL_RC_THROTTLE``). The others
    are informative and keep any value written.
    """
    failsafe = px4_param_defaults(version)
    return (
        *(ParamSpec(name, REAL32 if name == "COM_OF_LOSS_T" else INT32, value)
          for name, value in failsafe.items()),
        ParamSpec("MAV_SYS_ID", INT32, system_id),
        ParamSpec("SYS_AUTOSTART", INT32, 4001),            # generic quadcopter X
        ParamSpec("MPC_THR_HOVER", REAL32, hover_throttle),
        ParamSpec("MPC_LAND_SPEED", REAL32, 0.7),           # AUTO.LAND descent [m/s]
        ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0),         # POSCTL/ALTCTL stick climb [m/s]
        ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.0),         # POSCTL/ALTCTL stick descent [m/s]
        ParamSpec("MC_ROLL_P", REAL32, 4.0),
        ParamSpec("MC_PITCH_P", REAL32, 4.0),
        ParamSpec("MC_YAW_P", REAL32, 2.8),
        ParamSpec("MC_ROLLRATE_P", REAL32, 0.15),
        ParamSpec("MC_PITCHRATE_P", REAL32, 0.15),
        ParamSpec("MC_YAWRATE_P", REAL32, 0.2),
        ParamSpec("SITL_RC_PRESENT", INT32, RC_PARAM_DEFAULTS["px4"]["SITL_RC_PRESENT"]),
        ParamSpec("SITL_RC_THROTTLE", REAL32, RC_PARAM_DEFAULTS["px4"]["SITL_RC_THROTTLE"]),
    )


class ParameterTable:
    """The PX4 parameter protocol over the autopilot's :class:`ParameterStore`.

    Parameters
    ----------
    autopilot : sitl.autopilot.Autopilot
        Its ``params`` store.
    system_id : int
        Unused (``MAV_SYS_ID`` is in the store); kept for the common signature.
    """

    def __init__(self, autopilot, system_id: int) -> None:
        self.store: ParameterStore = autopilot.params
        self._names = [spec.name for spec in self.store.specs]
        self._index = {name: i for i, name in enumerate(self._names)}

    def __len__(self) -> int:
        return len(self._names)

    def find(self, name: str, index: int = -1) -> int | None:
        """Index of a parameter by name, or by ``index`` when it is >= 0; None if unknown."""
        if 0 <= index < len(self._names):
            return index
        return self._index.get(name.rstrip("\x00"))

    def set(self, name: str, wire_value: float) -> int | None:
        """``PARAM_SET``: store the (bytewise-decoded) value; the index, or None if refused."""
        index = self.find(name)
        if index is None:
            return None
        name = self._names[index]
        value = decode_wire_value(wire_value, self.store.kinds[name])
        if not math.isfinite(value) or not self.store.set(name, value):
            return None
        return index

    def message(self, index: int):
        """``PARAM_VALUE`` for the parameter at ``index`` (integers bytewise)."""
        name = self._names[index]
        param = Parameter(name, self.store[name], self.store.kinds[name])
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"), param.wire_value(), param.kind, len(self._names), index)
