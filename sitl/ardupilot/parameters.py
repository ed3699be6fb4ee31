"""The ArduCopter parameters the SITL's ArduPilot flavour exposes, and their MAVLink encoding.

The values live in a :class:`ParameterStore` owned by the autopilot
(:class:`sitl.ardupilot.autopilot.ArduCopterAutopilot`), which reads the live ones as it flies;
:class:`ArduPilotParameterTable` serves them over the parameter protocol the way ArduPilot does:

* ``PARAM_VALUE.param_value`` carries the value cast to float, integers included
  (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``), with ``param_type`` the parameter's
  ``MAV_PARAM_TYPE_INT8/INT16/INT32/REAL32``;
* ``PARAM_SET`` of an unknown name or a non-finite value is ignored without a reply
  (``GCS_MAVLINK::handle_param_set``); integers are rounded half away from zero and clamped to
  their type (``AP_Param::set_float``); the reply is the new ``PARAM_VALUE``.

Parameters (ArduCopter names, units and defaults; "live" ones change the SITL's behaviour):

=================  ======  ========  =========================================================
name               type    default   meaning in the SITL
=================  ======  ========  =========================================================
GUID_OPTIONS       INT32   0         live: bit 3 (8) = SET_ATTITUDE_TARGET thrust is thrust
GUID_TIMEOUT       REAL32  3 s       live: set-point silence before guided levels (min 0.1 s)
WPNAV_SPEED_UP     REAL32  250 cm/s  live: largest climb rate (climb-rate semantic, all modes)
WPNAV_SPEED_DN     REAL32  150 cm/s  live: largest descent rate
WPNAV_ACCEL_Z      REAL32  100 cm/s² live: LAND's approach to LAND_ALT_LOW (sqrt controller)
LAND_SPEED         INT16   50 cm/s   live: final descent rate in LAND
LAND_ALT_LOW       INT16   1000 cm   live: altitude below which LAND descends at LAND_SPEED
PSC_POSZ_P         REAL32  1.0       live: altitude P of :mod:`sitl.ardupilot.climb_rate`
PSC_VELZ_P         REAL32  5.0       live: climb-rate P of :mod:`sitl.ardupilot.climb_rate`
ATC_ANG_*_P        REAL32  4.5       live: angle P (RLL, PIT, YAW)
ATC_RAT_RLL/PIT_*  REAL32  P 0.135, I 0.135, D 0.0036   live: rate PID
ATC_RAT_YAW_*      REAL32  P 0.18, I 0.018, D 0         live: yaw rate PID
ATC_RAT_*_FF       REAL32  0                            live: rate feed-forward
ATC_RAT_*_FLTT/E/D REAL32  20/0/20 Hz (yaw 20/2.5/20)   live: target, error, D filters
INS_GYRO_FILTER    INT16   20 Hz     live: the gyro low-pass the rate loop reads
PILOT_SPEED_UP     INT16   250 cm/s  live: ALT_HOLD/LOITER stick climb rate at full throttle
PILOT_SPEED_DN     INT16   0 cm/s    live: stick descent rate at zero throttle (0: PILOT_SPEED_UP)
SITL_RC_PRESENT    INT8    1         live: the SITL's RC receiver model (:mod:`sitl.shared.rc`)
SITL_RC_THROTTLE   REAL32  0.0       live: its throttle stick, 0..1 (0.5 centred)
MOT_THST_HOVER     REAL32  vehicle   informative: hover throttle (the plant's true one)
FRAME_CLASS        INT8    1         informative: quad
FRAME_TYPE         INT8    frame     informative: 0 plus, 1 X (the airframe's frame)
SYSID_THISMAV      INT16   1         informative: the vehicle's system id
SCHED_LOOP_RATE    INT16   400 Hz    live: the main loop; streams leave on its grid, and a
                                     SET_MESSAGE_INTERVAL below one period is DENIED
=================  ======  ========  =========================================================
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
FLOAT32_MAX = 3.4028234663852886e38
_INTEGER_RANGES = {INT8: (-(2**7), 2**7 - 1), INT16: (-(2**15), 2**15 - 1),
                   INT32: (-(2**31), 2**31 - 1)}

#: ATC_* names -> (ArduPilotCascade keyword, axis).
ATTITUDE_GAINS = {
    **{f"ATC_ANG_{axis}_P": ("angle_p", i) for i, axis in enumerate(("RLL", "PIT", "YAW"))},
    **{f"ATC_RAT_{axis}_{term}": (f"rate_{term.lower()}", i)
       for i, axis in enumerate(("RLL", "PIT", "YAW")) for term in ("P", "I", "D", "FF")},
    **{f"ATC_RAT_{axis}_{term}": (key, i) for i, axis in enumerate(("RLL", "PIT", "YAW"))
       for term, key in (("FLTT", "filter_target_hz"), ("FLTE", "filter_error_hz"),
                         ("FLTD", "filter_derivative_hz"))},
}


@dataclass(frozen=True)
class WireName:
    """How a stored parameter appears on the wire: its name there, the factor from the stored
    unit to the wire's, and the wire's ``MAV_PARAM_TYPE``."""

    wire_name: str
    store_name: str
    scale: float
    kind: int


#: ArduCopter 4.7+ renames (seen on 4.8.0-dev): stored name -> (new name, factor, new type).
RENAMED_4_8 = {
    "WPNAV_SPEED_UP": ("WP_SPD_UP", 0.01, REAL32),      # cm/s -> m/s
    "WPNAV_SPEED_DN": ("WP_SPD_DN", 0.01, REAL32),
    "WPNAV_ACCEL_Z": ("WP_ACC_Z", 0.01, REAL32),        # cm/s^2 -> m/s^2
    "LAND_SPEED": ("LAND_SPD_MS", 0.01, REAL32),        # cm/s -> m/s
    "SYSID_THISMAV": ("MAV_SYSID", 1.0, INT16),
}
#: Gone in 4.8.0-dev (the SITL keeps using its defaults).
REMOVED_4_8 = frozenset({"LAND_ALT_LOW", "PSC_POSZ_P", "PSC_VELZ_P"})


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ArduPilot name (at most 16 characters), ``MAV_PARAM_TYPE``, default."""

    name: str
    kind: int
    default: float


def arducopter_param_specs(airframe, guided_options: int, guided_timeout: float,
                           system_id: int) -> tuple[ParamSpec, ...]:
    """The SITL's ArduCopter parameters, in protocol order (ArduPilot's default values).

    Parameters
    ----------
    airframe : ni_mav.airframe.Airframe
        ``MOT_THST_HOVER`` starts at its hover throttle (the simulation sets the vehicle's true
        one, as ``MOT_HOVER_LEARN`` does); ``FRAME_TYPE`` from its frame.
    guided_options, guided_timeout : int, float
        Start values of ``GUID_OPTIONS`` and ``GUID_TIMEOUT`` [s] (the SITL config's).
    system_id : int
        ``SYSID_THISMAV``.
    """
    from ni_mav.control.ardupilot_cascade import (
        ARDUPILOT_ANGLE_P, ARDUPILOT_FILTER_DERIVATIVE_HZ, ARDUPILOT_FILTER_ERROR_HZ,
        ARDUPILOT_FILTER_TARGET_HZ, ARDUPILOT_GYRO_FILTER_HZ, ARDUPILOT_RATE_D, ARDUPILOT_RATE_I,
        ARDUPILOT_RATE_P)
    from sitl.shared.airframe_params import ardupilot_frame_param_specs
    from sitl.shared.rc import RC_PARAM_DEFAULTS

    defaults = {"angle_p": ARDUPILOT_ANGLE_P, "rate_p": ARDUPILOT_RATE_P,
                "rate_i": ARDUPILOT_RATE_I, "rate_d": ARDUPILOT_RATE_D, "rate_ff": (0.0, 0.0, 0.0),
                "filter_target_hz": ARDUPILOT_FILTER_TARGET_HZ,
                "filter_error_hz": ARDUPILOT_FILTER_ERROR_HZ,
                "filter_derivative_hz": ARDUPILOT_FILTER_DERIVATIVE_HZ}
    gains = [ParamSpec(name, REAL32, defaults[key][axis])
             for name, (key, axis) in ATTITUDE_GAINS.items()]
    return (
        ParamSpec("GUID_OPTIONS", INT32, int(guided_options)),
        ParamSpec("GUID_TIMEOUT", REAL32, float(guided_timeout)),
        ParamSpec("WPNAV_SPEED_UP", REAL32, 250.0),
        ParamSpec("WPNAV_SPEED_DN", REAL32, 150.0),
        ParamSpec("WPNAV_ACCEL_Z", REAL32, 100.0),
        ParamSpec("LAND_SPEED", INT16, 50),
        ParamSpec("LAND_ALT_LOW", INT16, 1000),
        ParamSpec("PSC_POSZ_P", REAL32, 1.0),
        ParamSpec("PSC_VELZ_P", REAL32, 5.0),
        *gains,
        ParamSpec("PILOT_SPEED_UP", INT16, 250),
        ParamSpec("PILOT_SPEED_DN", INT16, 0),
        ParamSpec("SITL_RC_PRESENT", INT8, RC_PARAM_DEFAULTS["ardupilot"]["SITL_RC_PRESENT"]),
        ParamSpec("SITL_RC_THROTTLE", REAL32, RC_PARAM_DEFAULTS["ardupilot"]["SITL_RC_THROTTLE"]),
        ParamSpec("MOT_THST_HOVER", REAL32, float(airframe.hover_throttle)),
        *ardupilot_frame_param_specs(airframe),
        ParamSpec("SYSID_THISMAV", INT16, int(system_id)),
        ParamSpec("SCHED_LOOP_RATE", INT16, 400),
        ParamSpec("INS_GYRO_FILTER", INT16, int(ARDUPILOT_GYRO_FILTER_HZ)),
    )


def coerce(value: float, kind: int) -> float | None:
    """A ``PARAM_SET`` value as the parameter stores it; None if not finite (ignored).

    Integers are rounded half away from zero and clamped to their type, as
    ``AP_Param::set_float`` does; REAL32 values are rounded to single precision.
    """
    value = float(value)
    if not math.isfinite(value) or abs(value) > FLOAT32_MAX:
        return None
    if kind in _INTEGER_RANGES:
        low, high = _INTEGER_RANGES[kind]
        rounded = math.floor(value + 0.5) if value >= 0 else math.ceil(value - 0.5)
        return float(min(max(rounded, low), high))
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


class ParameterStore:
    """Ordered parameter values by name, with a change callback.

    Parameters
    ----------
    specs : sequence of ParamSpec
    on_change : callable, optional
        ``on_change(name, value)`` after each accepted :meth:`set`.
    """

    def __init__(self, specs, on_change=None) -> None:
        self.specs = tuple(specs)
        self.values = {spec.name: float(spec.default) for spec in self.specs}
        self.kinds = {spec.name: spec.kind for spec in self.specs}
        self.on_change = on_change

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name: str) -> bool:
        return name in self.values

    def set(self, name: str, value: float) -> bool:
        """Store ``value`` (coerced to the parameter's type); False if unknown or not finite."""
        if name not in self.values:
            return False
        stored = coerce(value, self.kinds[name])
        if stored is None:
            return False
        self.values[name] = stored
        if self.on_change is not None:
            self.on_change(name, stored)
        return True


class StoreParameterTable:
    """The parameter protocol over an autopilot's :class:`ParameterStore`; the flavours differ
    only in how a value sits in the float of ``PARAM_VALUE`` / ``PARAM_SET``
    (:meth:`to_wire`, :meth:`from_wire`) and whether a refused ``PARAM_SET`` is answered.

    Parameters
    ----------
    autopilot
        Its ``params`` store.
    system_id : int
        Unused (the id is in the store); kept for the common signature.
    """

    #: Answer a refused PARAM_SET with the value kept (PX4) or not at all (ArduPilot).
    reply_when_refused = True

    #: Answer PARAM_REQUEST_READ of an unknown name with PARAM_ERROR (ArduPilot 4.7+).
    param_error_for_unknown = False

    def __init__(self, autopilot, system_id: int) -> None:
        self.store: ParameterStore = autopilot.params
        self._entries = self.entries(autopilot)
        self._index = {entry.wire_name: i for i, entry in enumerate(self._entries)}

    def entries(self, autopilot) -> list["WireName"]:
        """The parameters as the wire shows them (default: the store's names and units)."""
        return [WireName(spec.name, spec.name, 1.0, spec.kind) for spec in self.store.specs]

    def __len__(self) -> int:
        return len(self._entries)

    def find(self, name: str, index: int = -1) -> int | None:
        """Index of a parameter by name, or by ``index`` when it is >= 0; None if unknown."""
        if 0 <= index < len(self._entries):
            return index
        return self._index.get(name.rstrip("\x00"))

    def set(self, name: str, wire_value: float) -> int | None:
        """``PARAM_SET``: store the decoded value; the index, or None if refused."""
        index = self.find(name)
        if index is None:
            return None
        entry = self._entries[index]
        value = self.from_wire(wire_value, entry.kind) / entry.scale
        if not math.isfinite(value) or not self.store.set(entry.store_name, value):
            return None
        return index

    def message(self, index: int):
        """``PARAM_VALUE`` for the parameter at ``index``."""
        entry = self._entries[index]
        value = self.store[entry.store_name] * entry.scale
        return mavlink.MAVLink_param_value_message(
            entry.wire_name.encode("ascii"), self.to_wire(value, entry.kind), entry.kind,
            len(self._entries), index)

    @staticmethod
    def to_wire(value: float, kind: int) -> float:
        """The float that carries ``value`` (C cast)."""
        return float(value)

    @staticmethod
    def from_wire(value: float, kind: int) -> float:
        """Inverse of :meth:`to_wire`."""
        return float(value)


class ArduPilotParameterTable(StoreParameterTable):
    """ArduPilot's encoding: every value cast to float (``PARAM_ENCODE_C_CAST``)."""

    #: ArduPilot sends nothing back for a refused (unknown or non-finite) PARAM_SET.
    reply_when_refused = False

    def __init__(self, autopilot, system_id: int) -> None:
        super().__init__(autopilot, system_id)
        #: ArduPilot 4.7+ answers a read of an unknown name with PARAM_ERROR DOES_NOT_EXIST
        #: (``GCS_MAVLINK::handle_param_request_read``); 4.5 stays silent.
        self.param_error_for_unknown = getattr(autopilot, "version", "4.5") == "4.8"

    def entries(self, autopilot) -> list[WireName]:
        """4.8.0-dev: the renamed parameters under their new names and units, the removed ones
        hidden; 4.5: the store as it is."""
        if getattr(autopilot, "version", "4.5") != "4.8":
            return super().entries(autopilot)
        entries = []
        for spec in self.store.specs:
            if spec.name in REMOVED_4_8:
                continue
            wire_name, scale, kind = RENAMED_4_8.get(spec.name, (spec.name, 1.0, spec.kind))
            entries.append(WireName(wire_name, spec.name, scale, kind))
        return entries
