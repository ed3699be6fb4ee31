"""The small PX4 parameter set the SITL exposes over the MAVLink parameter protocol.

Ground stations and MAVSDK read the parameter list on connect; the SITL answers with the few
PX4 parameters that describe what it emulates (:func:`px4_param_specs` says which are live).

Integers are sent the way PX4 sends them, "bytewise" (the int32's bits in the float field,
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), which is what MAVSDK expects from PX4.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

from sitl.shared.airframe_params import px4_airframe_param_specs
from sitl.ardupilot.parameters import ParamSpec, StoreParameterTable
from sitl.px4.failsafe import px4_param_defaults
from sitl.shared.rc import RC_PARAM_DEFAULTS

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


def px4_param_specs(version: str, airframe, system_id: int) -> tuple[ParamSpec, ...]:
    """The SITL's PX4 parameters of ``version`` ("1.13" or "1.15"), with PX4's defaults.

    ``SYS_AUTOSTART`` and (v1.15) ``CA_ROTOR*`` describe the airframe and its mixer
    (:mod:`sitl.shared.airframe_params`); ``MPC_THR_HOVER`` starts at the airframe's hover throttle and
    the simulation sets it to the vehicle's true one (PX4's hover-thrust estimator).

    Live ones change the SITL's behaviour: the OFFBOARD failsafe set (:mod:`sitl.px4.failsafe`:
    ``COM_OF_LOSS_T``, ``COM_OBL_ACT`` on v1.13 only, ``COM_OBL_RC_ACT``, ``COM_RCL_EXCEPT``) and
    the SITL's RC model (:mod:`sitl.shared.rc`: ``SITL_RC_PRESENT``, ``SITL_RC_THROTTLE``). The others
    are informative and keep any value written.
    """
    failsafe = px4_param_defaults(version)
    return (
        *(ParamSpec(name, REAL32 if name == "COM_OF_LOSS_T" else INT32, value)
          for name, value in failsafe.items()),
        ParamSpec("MAV_SYS_ID", INT32, system_id),
        *px4_airframe_param_specs(airframe, version),
        ParamSpec("MPC_THR_HOVER", REAL32, airframe.hover_throttle),
        ParamSpec("MPC_LAND_SPEED", REAL32, 0.7),           # AUTO.LAND descent [m/s]
        ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0),         # POSCTL/ALTCTL stick climb [m/s]
        ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.0),         # POSCTL/ALTCTL stick descent [m/s]
        ParamSpec("MC_ROLL_P", REAL32, 6.5),                # v1.13-v1.15 defaults
        ParamSpec("MC_PITCH_P", REAL32, 6.5),
        ParamSpec("MC_YAW_P", REAL32, 2.8),
        *rate_loop_param_specs(),
        ParamSpec("COM_OBC_LOSS_T", REAL32, 5.0),           # onboard-controller loss [s]
        ParamSpec("SITL_PREFLIGHT_S", REAL32, 12.0),        # boot -> preflight checks pass [s]
        ParamSpec("SITL_RC_PRESENT", INT32, RC_PARAM_DEFAULTS["px4"]["SITL_RC_PRESENT"]),
        ParamSpec("SITL_RC_THROTTLE", REAL32, RC_PARAM_DEFAULTS["px4"]["SITL_RC_THROTTLE"]),
    )


#: The rate controller's parameters (``mc_rate_control_params.c``, v1.13-v1.15 defaults), live:
#: a change rebuilds the SITL's rate loop (:func:`rate_gains`). name -> (cascade keyword, axis).
RATE_GAINS = {f"MC_{axis}RATE_{term}": (f"rate_{term.lower()}", i)
              for i, axis in enumerate(("ROLL", "PITCH", "YAW")) for term in ("P", "I", "D", "K", "FF")}
_RATE_DEFAULTS = {"P": (0.15, 0.15, 0.2), "I": (0.2, 0.2, 0.1), "D": (0.003, 0.003, 0.0),
                  "K": (1.0, 1.0, 1.0), "FF": (0.0, 0.0, 0.0)}
#: What the SITL's rate loop is, as PX4's sensor parameters say it (informative; PX4 needs a
#: reboot for them): the gyro the rate loop reads is unfiltered (``IMU_GYRO_CUTOFF`` 0, where PX4
#: defaults to 30 Hz), the D term's acceleration is low-passed at 30 Hz, and the loop runs at
#: the SITL's 250 Hz (``IMU_GYRO_RATEMAX``; PX4 defaults to 400).
SENSOR_RATE_PARAMS = (("IMU_GYRO_CUTOFF", REAL32, 0.0), ("IMU_DGYRO_CUTOFF", REAL32, 30.0),
                      ("IMU_GYRO_RATEMAX", INT32, 250))


def rate_loop_param_specs() -> tuple[ParamSpec, ...]:
    """``MC_*RATE_P/I/D/K/FF`` and the IMU filter/rate parameters, PX4's order."""
    gains = tuple(ParamSpec(name, REAL32, _RATE_DEFAULTS[name.rsplit("_", 1)[1]][axis])
                  for name, (_, axis) in RATE_GAINS.items())
    return gains + tuple(ParamSpec(*spec) for spec in SENSOR_RATE_PARAMS)


def rate_gains(params) -> dict:
    """The cascade keywords (``rate_p`` ... ``rate_ff``, 3 values each) from the live values."""
    gains: dict = {}
    for name, (key, axis) in RATE_GAINS.items():
        gains.setdefault(key, [0.0, 0.0, 0.0])[axis] = float(params[name])
    return gains


class ParameterTable(StoreParameterTable):
    """PX4's encoding: integers bytewise (the int32's bits in the float,
    ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), floats as they are; a refused PARAM_SET
    is answered with the value kept."""

    @staticmethod
    def to_wire(value: float, kind: int) -> float:
        if kind == INT32:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return float(value)

    @staticmethod
    def from_wire(value: float, kind: int) -> float:
        if kind == INT32:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(value)
