"""What the emulated autopilots reveal of their airframe, and the mixing table each one flies.

A real autopilot mixes with its own table, chosen by its configuration, whatever the companion's
airframe file says; the SITL does the same, from *its* airframe file's frame (``mixer``):

* PX4 v1.13 mixes with the table of the airframe script's ``set MIXER`` (PX4's generated table,
  :func:`ni_mav.mixer.px4_mixer`) and tells which airframe it runs by ``SYS_AUTOSTART``
  (4001 generic quad X, 10016 jMAVSim's iris with quad_w, 5001 generic quad +).
* PX4 v1.14+ computes its table from ``CA_ROTORn_PX/PY/KM`` (``ActuatorEffectivenessRotors``,
  ``ControlAllocationPseudoInverse``), which it also serves: the SITL sets them to the frame's
  geometry (PX4's own 10016_iris keeps the quad_w rotor positions in its ``CA_ROTOR*``), the
  physical rotor positions for a quad_x or a ``table``, and ``KM`` = 0.05 with the spin's sign.
* ArduCopter mixes with ``AP_MotorsMatrix``'s factors of ``FRAME_CLASS`` 1 / ``FRAME_TYPE``
  (0 plus, 1 X) and has no wide-quad table.
"""

from __future__ import annotations

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.mixer import (ARDUPILOT_FRAME_TYPES, PX4_GEOMETRIES,
                          px4_allocator_mixer)
from sitl.ardupilot.parameters import INT8, INT32, REAL32, ParamSpec

#: PX4's default ``CA_ROTORn_KM`` magnitude (moment per unit thrust) [m].
PX4_ROTOR_KM = 0.05
#: The ``SYS_AUTOSTART`` the SITL reports for each frame (0: a custom airframe).
PX4_AUTOSTART = {"quad_x": 4001, "quad_w": 10016, "quad_plus": 5001}
#: ArduCopter ``FRAME_TYPE`` of each frame it has.
ARDUPILOT_FRAME_TYPE = {name: number for number, name in ARDUPILOT_FRAME_TYPES.items()}


def px4_rotor_geometry(airframe: Airframe) -> tuple[np.ndarray, np.ndarray]:
    """The ``CA_ROTORn_PX/PY`` [m] and ``CA_ROTORn_KM`` [m] the SITL's PX4 v1.15 runs with."""
    spins = np.asarray(airframe.rotor_spin, dtype=float)
    if airframe.frame in ("quad_w", "quad_plus"):
        positions = np.asarray(PX4_GEOMETRIES[airframe.frame][0], dtype=float)
    else:
        positions = np.asarray(airframe.rotor_positions, dtype=float)
    return positions, spins * PX4_ROTOR_KM


def px4_airframe(airframe: Airframe, version: str) -> Airframe:
    """``airframe`` with the table the SITL's PX4 ``version`` mixes with."""
    if version == "1.13":
        return airframe.for_autopilot("px4")
    return airframe.for_autopilot("px4", allocator=px4_allocator_mixer(*px4_rotor_geometry(airframe)))


def px4_airframe_param_specs(airframe: Airframe, version: str) -> tuple[ParamSpec, ...]:
    """``SYS_AUTOSTART`` (both versions) and, on v1.15, ``CA_AIRFRAME`` and ``CA_ROTOR*``."""
    specs = [ParamSpec("SYS_AUTOSTART", INT32, PX4_AUTOSTART.get(airframe.frame, 0))]
    if version == "1.13":
        return tuple(specs)
    positions, km = px4_rotor_geometry(airframe)
    specs += [ParamSpec("CA_AIRFRAME", INT32, 0), ParamSpec("CA_ROTOR_COUNT", INT32, 4)]
    for index, ((x, y), moment) in enumerate(zip(positions, km)):
        specs += [ParamSpec(f"CA_ROTOR{index}_PX", REAL32, float(x)),
                  ParamSpec(f"CA_ROTOR{index}_PY", REAL32, float(y)),
                  ParamSpec(f"CA_ROTOR{index}_KM", REAL32, float(moment))]
    return tuple(specs)


def ardupilot_frame_param_specs(airframe: Airframe) -> tuple[ParamSpec, ...]:
    """``FRAME_CLASS`` 1 (quad) and the ``FRAME_TYPE`` of the SITL's frame."""
    return (ParamSpec("FRAME_CLASS", INT8, 1),
            ParamSpec("FRAME_TYPE", INT8, ARDUPILOT_FRAME_TYPE.get(airframe.frame, 1)))
