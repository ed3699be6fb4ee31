"""The autopilot's rate loop from its parameters: read from the vehicle, or from a saved file.

``ni-mav check CONFIG --autopilot-params FILE`` certifies the ``rates`` loop against a parameter
file saved from the vehicle (QGroundControl's PX4 ``.params``, Mission Planner's or MAVProxy's
ArduPilot ``.parm``); the service reads the same names over MAVLink at configure. Every value not
present falls back to the autopilot's own default, and :attr:`RateLoop.sources` says which did.

Names and defaults (SI: gains in normalised torque per rad/s, filters in Hz):

* PX4 (``src/modules/mc_rate_control/mc_rate_control_params.c``,
  ``src/modules/sensors/vehicle_angular_velocity/imu_gyro_parameters.c``): ``MC_ROLLRATE_P/I/D/K/FF``,
  ``MC_PITCHRATE_*``, ``MC_YAWRATE_*`` (P 0.15/0.15/0.2, I 0.2/0.2/0.1, D 0.003/0.003/0, K 1,
  FF 0), ``IMU_GYRO_CUTOFF`` 30, ``IMU_DGYRO_CUTOFF`` 30, ``IMU_GYRO_RATEMAX`` 400 (0: the
  sensor's native rate, modelled as 1000 Hz).
* ArduCopter (``libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp``,
  ``libraries/AP_InertialSensor/AP_InertialSensor.cpp``, ``ArduCopter/Parameters.cpp``):
  ``ATC_RAT_RLL/PIT/YAW_P/I/D/FF/FLTT/FLTE/FLTD``, ``ATC_ANG_RLL/PIT/YAW_P``, ``INS_GYRO_FILTER``
  20, ``SCHED_LOOP_RATE`` 400.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Mapping

from ni_mav.analysis.rate_loop import RateLoop
from ni_mav.control import ardupilot_cascade as ap
from ni_mav.control import px4_cascade as px4
from ni_mav.errors import ConfigError

#: IMU_GYRO_RATEMAX = 0 publishes at the sensor's native rate; modelled at this rate [Hz].
NATIVE_GYRO_RATE_HZ = 1000.0

_PX4_AXES = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
_AP_AXES = ("RLL", "PIT", "YAW")
#: PX4: RateLoop field -> (parameter per axis, default per axis).
PX4_AXIS_PARAMS = {
    "p": ([f"{a}_P" for a in _PX4_AXES], px4.PX4_RATE_P),
    "i": ([f"{a}_I" for a in _PX4_AXES], px4.PX4_RATE_I),
    "d": ([f"{a}_D" for a in _PX4_AXES], px4.PX4_RATE_D),
    "k": ([f"{a}_K" for a in _PX4_AXES], (1.0, 1.0, 1.0)),
    "ff": ([f"{a}_FF" for a in _PX4_AXES], (0.0, 0.0, 0.0)),
}
#: PX4: RateLoop field -> (parameter, default).
PX4_SCALAR_PARAMS = {"gyro_cutoff_hz": ("IMU_GYRO_CUTOFF", 30.0),
                     "dgyro_cutoff_hz": ("IMU_DGYRO_CUTOFF", 30.0),
                     "rate_hz": ("IMU_GYRO_RATEMAX", 400.0)}
ARDUPILOT_AXIS_PARAMS = {
    "p": ([f"ATC_RAT_{a}_P" for a in _AP_AXES], ap.ARDUPILOT_RATE_P),
    "i": ([f"ATC_RAT_{a}_I" for a in _AP_AXES], ap.ARDUPILOT_RATE_I),
    "d": ([f"ATC_RAT_{a}_D" for a in _AP_AXES], ap.ARDUPILOT_RATE_D),
    "ff": ([f"ATC_RAT_{a}_FF" for a in _AP_AXES], (0.0, 0.0, 0.0)),
    "filter_target_hz": ([f"ATC_RAT_{a}_FLTT" for a in _AP_AXES], ap.ARDUPILOT_FILTER_TARGET_HZ),
    "filter_error_hz": ([f"ATC_RAT_{a}_FLTE" for a in _AP_AXES], ap.ARDUPILOT_FILTER_ERROR_HZ),
    "filter_derivative_hz": ([f"ATC_RAT_{a}_FLTD" for a in _AP_AXES],
                             ap.ARDUPILOT_FILTER_DERIVATIVE_HZ),
    "angle_p": ([f"ATC_ANG_{a}_P" for a in _AP_AXES], ap.ARDUPILOT_ANGLE_P),
}
ARDUPILOT_SCALAR_PARAMS = {"gyro_cutoff_hz": ("INS_GYRO_FILTER", ap.ARDUPILOT_GYRO_FILTER_HZ),
                           "rate_hz": ("SCHED_LOOP_RATE", 400.0)}


def rate_loop_param_names(flavour: str) -> list[str]:
    """Every parameter :func:`rate_loop_from_params` reads, in reading order."""
    axis, scalar = _tables(flavour)
    return [name for names, _ in axis.values() for name in names] + [n for n, _ in scalar.values()]


def _tables(flavour: str):
    if flavour == "px4":
        return PX4_AXIS_PARAMS, PX4_SCALAR_PARAMS
    if flavour == "ardupilot":
        return ARDUPILOT_AXIS_PARAMS, ARDUPILOT_SCALAR_PARAMS
    raise ValueError(f"unknown autopilot {flavour!r}: expected 'px4' or 'ardupilot'")


def rate_loop_from_params(flavour: str, params: Mapping[str, float],
                          source: str = "vehicle") -> RateLoop:
    """The :class:`RateLoop` the parameters describe; absent or non-finite ones take the default.

    Parameters
    ----------
    flavour : {"px4", "ardupilot"}
    params : mapping
        Parameter name -> value (as the autopilot stores it: these are all SI already).
    source : str
        What :attr:`RateLoop.sources` calls a value that was present (``"vehicle"``, ``"file"``).
    """
    axis_table, scalar_table = _tables(flavour)
    values, sources = {}, {}

    def take(name: str, default: float) -> float:
        value = params.get(name)
        if value is None or not math.isfinite(float(value)) or float(value) < 0:
            sources[name] = "default"
            return float(default)
        sources[name] = source
        return float(value)

    for field_name, (names, defaults) in axis_table.items():
        values[field_name] = tuple(take(n, d) for n, d in zip(names, defaults))
    for field_name, (name, default) in scalar_table.items():
        values[field_name] = take(name, default)
    if values["rate_hz"] <= 0.0:
        values["rate_hz"] = NATIVE_GYRO_RATE_HZ if flavour == "px4" else 400.0
    return RateLoop(flavour=flavour, sources=sources, **values)


# ------------------------------------------------------------------------------- parameter files
_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")


def read_param_file(path) -> tuple[str, dict[str, float]]:
    """``(flavour, {name: value})`` of a saved parameter file.

    Formats: QGroundControl's ``.params`` (``sysid compid NAME value type``, tab- or
    space-separated), ArduPilot's ``.parm`` (``NAME,value`` or ``NAME value``). ``#`` starts a
    comment. The flavour is PX4 when the file has ``MC_*RATE_*`` or ``IMU_GYRO_*`` names,
    ArduPilot when it has ``ATC_RAT_*``.

    Raises
    ------
    ni_mav.errors.ConfigError
        Unreadable file, a line that is neither format (file, line number and text named), or no
        rate-loop parameter of either autopilot.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise ConfigError(path, "parameter file", "<unreadable>",
                          f"a readable file ({error.strerror})") from None
    params: dict[str, float] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, value = _parse_line(line)
        if name is None:
            raise ConfigError(f"{path}:{number}", "line", raw.strip(),
                              "a parameter line: QGC 'sysid compid NAME value type' or 'NAME,value'")
        params[name] = value
    if any(n.startswith(("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE", "IMU_GYRO")) for n in params):
        return "px4", params
    if any(n.startswith("ATC_RAT_") for n in params):
        return "ardupilot", params
    raise ConfigError(path, "rate-loop parameters", f"none of {len(params)} parameters",
                      "PX4's (MC_ROLLRATE_P...) or ArduPilot's (ATC_RAT_RLL_P...)")


def _parse_line(line: str) -> tuple[str | None, float]:
    words = [w for w in re.split(r"[,\s]+", line) if w]
    candidates = []
    if len(words) >= 4:                          # QGC: sysid compid NAME value [type]
        candidates.append((words[2], words[3]))
    if len(words) >= 2:                          # ArduPilot: NAME,value
        candidates.append((words[0], words[1]))
    for name, value in candidates:
        if _NAME.match(name):
            try:
                return name, float(value)
            except ValueError:
                continue
    return None, math.nan


__all__ = ["ARDUPILOT_AXIS_PARAMS", "ARDUPILOT_SCALAR_PARAMS", "NATIVE_GYRO_RATE_HZ",
           "PX4_AXIS_PARAMS", "PX4_SCALAR_PARAMS", "rate_loop_from_params", "rate_loop_param_names",
           "read_param_file"]
