"""Build a plant by name: ``make_plant("builtin" | "jsbsim" | "paper", airframe, rig, **options)``."""

from __future__ import annotations

import logging

from ni_mav.airframe import Airframe
from sitl.vehicle.plant import Plant

log = logging.getLogger(__name__)

PLANT_KINDS = ("builtin", "jsbsim", "paper")
#: Keyword options each kind accepts (besides ``rig``).
OPTIONS = {
    "builtin": ("inertia_scale", "mass_scale", "motor_lag_scale", "wind_ned", "crash_speed",
                "physics_substeps", "rotor_reaction", "physics_rate_hz"),
    "jsbsim": ("inertia_scale", "mass_scale", "motor_lag_scale", "wind_ned", "crash_speed",
               "physics_rate_hz"),
    "paper": ("inertia_scale", "mass_scale", "motor_lag_scale", "crash_speed", "physics_substeps",
              "wind_ned", "physics_rate_hz"),
}


def make_plant(kind: str, airframe: Airframe, rig: str = "free", **options) -> Plant:
    """A plant of ``kind`` for ``airframe`` on ``rig`` (``"free"`` or ``"gimbal"``).

    Parameters
    ----------
    kind : {"builtin", "jsbsim", "paper"}
        :class:`~sitl.vehicle.dynamics.RigidBodyQuadrotor`, :class:`~sitl.vehicle.jsbsim_plant.JsbsimF450` or
        :class:`~sitl.vehicle.paper_model.PaperModel`.
    airframe : Airframe
    rig : {"free", "gimbal"}
    **options
        ``inertia_scale``, ``mass_scale``, ``motor_lag_scale``, ``crash_speed`` [m/s],
        ``wind_ned`` [m/s] (ignored, with a warning, by the drag-free paper model),
        ``physics_rate_hz`` (JSBSim's internal step; the other plants integrate whatever ``dt``
        their caller passes, so it is accepted and ignored there), ``physics_substeps`` and
        ``rotor_reaction`` (builtin).

    Raises
    ------
    ValueError
        For an unknown kind or an option the kind does not take.
    """
    if kind not in PLANT_KINDS:
        raise ValueError(f"plant kind must be one of {PLANT_KINDS}, not {kind!r}")
    unknown = sorted(set(options) - set(OPTIONS[kind]))
    if unknown:
        raise ValueError(f"plant {kind!r} takes no option {unknown[0]!r}; "
                         f"allowed: rig, {', '.join(OPTIONS[kind])}")
    if kind == "builtin":
        from sitl.vehicle.dynamics import RigidBodyQuadrotor

        options.pop("physics_rate_hz", None)
        return RigidBodyQuadrotor(airframe, rig=rig, **options)
    if kind == "paper":
        from sitl.vehicle.paper_model import PaperModel

        options.pop("physics_rate_hz", None)
        wind = options.pop("wind_ned", None)
        if wind is not None and any(float(v) != 0.0 for v in wind):
            log.warning("the paper model has no drag: wind %s is ignored", tuple(wind))
        return PaperModel(airframe, rig=rig, **options)
    from sitl.vehicle.jsbsim_plant import JsbsimF450

    return JsbsimF450(airframe, rig=rig, **options)


def plant_from_config(config, airframe: Airframe) -> Plant:
    """The plant a :class:`sitl.config.PlantConfig` describes."""
    return make_plant(config.kind, airframe, rig=config.rig, inertia_scale=config.inertia_scale,
                      mass_scale=config.mass_scale, motor_lag_scale=config.motor_lag_scale,
                      wind_ned=config.wind_ned, crash_speed=config.crash_speed,
                      physics_rate_hz=config.physics_rate_hz)
