"""The vehicle's mixer and hover throttle against the airframe file: check, adopt, say so.

The normalised torque the service sends is in the autopilot's units, which its mixing table
defines (:mod:`ni_mav.mixer`). The airframe file names the frame; the vehicle reveals the table
it really mixes with through parameters:

* PX4 v1.13: ``SYS_AUTOSTART`` -> the airframe script's ``set MIXER`` (a known list,
  :data:`ni_mav.mixer.PX4_AUTOSTART_FRAMES`; an unknown number cannot be checked and is said so);
* PX4 v1.14+: ``CA_ROTOR_COUNT`` and ``CA_ROTORn_PX/PY/KM``: the table itself, recomputed the way
  PX4's allocator does and used as is;
* ArduPilot: ``FRAME_CLASS`` (1: quad) and ``FRAME_TYPE`` (0 plus, 1 X).

A vehicle whose table disagrees with the file is refused at configure (:class:`ConfigError` on the
airframe file's ``mixer``): the gains, the torque limits and the certificate were computed for the
file's table, and a 1.4x unit error is a 1.4x loop-gain error. The hover throttle the autopilot
has learnt (``MPC_THR_HOVER``, ``MOT_THST_HOVER``) replaces the file's ``m g / f_max``.
All pure: :class:`ni_mav.service.configure.Configurator` does the reading.
"""

from __future__ import annotations

import math

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.errors import ConfigError
from ni_mav.mixer import (ARDUPILOT_FRAME_TYPES, PX4_AUTOSTART_FRAMES, PX4_GEOMETRIES, Mixer,
                          px4_allocator_mixer)

#: Entries of two tables closer than this are the same table (float32 parameters, rounding).
TABLE_TOLERANCE = 0.02
#: The autopilot's hover-throttle parameter.
HOVER_PARAMETER = {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
#: Hover throttles outside this range are not believed (a parameter never learnt, or absurd).
HOVER_RANGE = (0.05, 0.95)


def ca_parameter_names(count: int = 4) -> list[str]:
    """``CA_ROTORn_PX``, ``_PY``, ``_KM`` for n < ``count``, in that order."""
    return [f"CA_ROTOR{n}_{field}" for n in range(count) for field in ("PX", "PY", "KM")]


def allocator_from_parameters(values: dict[str, float]) -> Mixer:
    """PX4 v1.14+'s table from the ``CA_ROTORn_*`` values (:func:`ca_parameter_names`)."""
    positions = [(values[f"CA_ROTOR{n}_PX"], values[f"CA_ROTOR{n}_PY"]) for n in range(4)]
    moments = [values[f"CA_ROTOR{n}_KM"] for n in range(4)]
    return px4_allocator_mixer(positions, moments)


def expected_allocator(airframe: Airframe) -> Mixer:
    """The table PX4 v1.14+ would compute for the file's frame (its own geometry of that name)."""
    if airframe.frame == "table":
        return airframe.mixer
    return _px4_allocator_of(airframe.frame)


def mismatch(airframe: Airframe, vehicle_frame: str, evidence: str) -> ConfigError:
    """The refusal for a vehicle that mixes for ``vehicle_frame`` while the file says otherwise."""
    return ConfigError(airframe.source, "mixer", airframe.frame,
                       f'"{vehicle_frame}", the frame the vehicle mixes for ({evidence}); the '
                       "normalised torque would be off by the ratio of the two tables. Fix the "
                       "airframe file, or the autopilot's airframe set-up")


def check_px4_autostart(airframe: Airframe, autostart: float | None) -> tuple[Airframe, str]:
    """PX4 v1.13: the file's frame against ``SYS_AUTOSTART``; the airframe to fly, and a log line."""
    flown = airframe.for_autopilot("px4")
    if autostart is None:
        return flown, (f"SYS_AUTOSTART not readable: cannot check the file's mixer "
                       f"\"{airframe.frame}\"; using PX4's {airframe.frame} table")
    number = int(autostart)
    frame = PX4_AUTOSTART_FRAMES.get(number)
    if frame is None:
        return flown, (f"SYS_AUTOSTART = {number} is not an airframe whose mixer ni-mav knows "
                       f"({', '.join(map(str, sorted(PX4_AUTOSTART_FRAMES)))}): cannot check the "
                       f"file's mixer \"{airframe.frame}\"; using it")
    if airframe.frame != "table" and frame != airframe.frame:
        raise mismatch(airframe, frame, f"PX4 SYS_AUTOSTART = {number} loads the {frame} mixer")
    if airframe.frame == "table":
        return flown, (f"SYS_AUTOSTART = {number} mixes with PX4's {frame}; the file gives its own "
                       "table, used as is")
    return flown, f"mixer: SYS_AUTOSTART = {number}, PX4's {frame} table, as the airframe file says"


def check_px4_allocator(airframe: Airframe, values: dict[str, float] | None,
                        count: float | None) -> tuple[Airframe, str]:
    """PX4 v1.14+: the vehicle's ``CA_ROTOR*`` table against the file's frame; fly the vehicle's."""
    if count is None or values is None:
        return (airframe.for_autopilot("px4"),
                f"CA_ROTOR* not readable: using PX4's {airframe.frame} table from the airframe file")
    if int(count) != 4:
        raise ConfigError(airframe.source, "mixer", airframe.frame,
                          f"a quadrotor (the vehicle's CA_ROTOR_COUNT is {int(count)})")
    vehicle = allocator_from_parameters(values)
    expected = expected_allocator(airframe)
    if not vehicle.agrees_with(expected, TABLE_TOLERANCE):
        frame = _closest_px4_frame(vehicle)
        raise mismatch(airframe, frame or "table",
                       "its CA_ROTORn_PX/PY/KM give the table "
                       f"{np.round(vehicle.table[:, :3], 3).tolist()}")
    return (airframe.for_autopilot("px4", allocator=vehicle),
            f"mixer: the vehicle's control allocator (CA_ROTOR0..3), {airframe.frame} as the "
            "airframe file says; its table is used")


def check_ardupilot_frame(airframe: Airframe, frame_class: float | None,
                          frame_type: float | None) -> tuple[Airframe, str]:
    """ArduPilot: ``FRAME_CLASS`` / ``FRAME_TYPE`` against the file's frame."""
    flown = airframe.for_autopilot("ardupilot")
    if frame_class is None or frame_type is None:
        return flown, (f"FRAME_CLASS/FRAME_TYPE not readable: cannot check the file's mixer "
                       f"\"{airframe.frame}\"; using ArduPilot's {airframe.frame} factors")
    if int(frame_class) != 1:
        raise ConfigError(airframe.source, "mixer", airframe.frame,
                          f"a quad (the vehicle's FRAME_CLASS is {int(frame_class)}, not 1)")
    frame = ARDUPILOT_FRAME_TYPES.get(int(frame_type))
    if frame is None:
        return flown, (f"FRAME_TYPE = {int(frame_type)} is not one ni-mav knows (0 plus, 1 X): "
                       f"cannot check the file's mixer \"{airframe.frame}\"; using it")
    if airframe.frame != "table" and frame != airframe.frame:
        raise mismatch(airframe, frame, f"ArduPilot FRAME_TYPE = {int(frame_type)}")
    return flown, f"mixer: FRAME_CLASS 1, FRAME_TYPE {int(frame_type)} ({frame}), as the airframe file says"


def adopt_hover_throttle(airframe: Airframe, autopilot: str,
                         value: float | None) -> tuple[Airframe, str]:
    """The vehicle's hover throttle if it is believable, else the file's; and a log line."""
    name = HOVER_PARAMETER[autopilot]
    model = airframe.model_hover_throttle
    if value is None or not math.isfinite(value) or not HOVER_RANGE[0] <= value <= HOVER_RANGE[1]:
        shown = "not readable" if value is None else f"= {value:g}, not believable"
        return airframe, (f"{name} {shown}: using the airframe file's hover throttle "
                          f"{model:.3f} (m g / full thrust)")
    return (airframe.with_hover_throttle(value),
            f"hover throttle {value:.3f} from {name} (the airframe file predicts {model:.3f}, "
            f"{100.0 * (value / model - 1.0):+.1f} %)")


def _px4_allocator_of(frame: str) -> Mixer:
    """The table PX4's allocator makes of PX4's own geometry of ``frame``."""
    positions, spins, cm = PX4_GEOMETRIES[frame]
    return px4_allocator_mixer(positions, np.asarray(spins, dtype=float) * cm)


def _closest_px4_frame(vehicle: Mixer) -> str | None:
    return next((name for name in PX4_GEOMETRIES
                 if vehicle.agrees_with(_px4_allocator_of(name), TABLE_TOLERANCE)), None)
