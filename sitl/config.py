"""SITL configuration: TOML -> frozen, validated objects (``configs/sitl-f450.toml``).

Same rules as the service config (:mod:`ni_mav.config`): strict (unknown keys are errors), every
error names the file, the key, the value and what is allowed, SI units inside, degrees only in
keys ending ``_deg`` / ``_dps``, other units in the key name (``_ms``, ``_mps``, ``_radps``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ni_mav.airframe import Airframe
from ni_mav.errors import ConfigError
from ni_mav.tomlreader import Table
from sitl.vehicle.dynamics import RIGS
from sitl.vehicle.faults import FaultSchedule
from sitl.px4.failsafe import PX4_VERSIONS
from sitl.vehicle.estimator import EstimatorConfig
from sitl.vehicle.sensors import (ATTITUDE_SOURCES, DEFAULT_ACCEL_NOISE, DEFAULT_GYRO_NOISE,
                                  DEFAULT_MAG_NOISE, GYRO_FAULTS, SensorConfig)

PLANT_KINDS = ("builtin", "jsbsim", "paper")
STARTS = ("hover", "ground")
FLAVOURS = ("px4", "ardupilot")
ARDUPILOT_VERSIONS = ("4.5", "4.8")


def default_sitl_config_path() -> Path:
    """Path of the installed default SITL config ``sitl-f450.toml``."""
    return Path(str(resources.files("ni_mav.configs").joinpath("sitl-f450.toml")))


@dataclass(frozen=True)
class PlantConfig:
    """Which plant, on which rig, with which physics settings (SI).

    Attributes
    ----------
    kind : {"builtin", "jsbsim", "paper"}
        :class:`~sitl.vehicle.dynamics.RigidBodyQuadrotor`, :class:`~sitl.vehicle.jsbsim_plant.JsbsimF450` or
        :class:`~sitl.vehicle.paper_model.PaperModel`.
    rig : {"free", "gimbal"}
        Free flight, or the 3-DOF attitude test stand.
    physics_rate_hz : float
        Physics step rate [Hz].
    crash_speed : float
        Vertical impact speed counted as a crash [m/s].
    wind_ned : tuple of 3 float
        Steady wind [m/s], NED (builtin and jsbsim plants).
    inertia_scale, mass_scale, motor_lag_scale : float
        Model-mismatch factors of the plant against the airframe file.
    """

    kind: str = "builtin"
    rig: str = "free"
    physics_rate_hz: float = 1000.0
    crash_speed: float = 3.0
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia_scale: float = 1.0
    mass_scale: float = 1.0
    motor_lag_scale: float = 1.0

    @property
    def physics_dt(self) -> float:
        """Physics step [s]."""
        return 1.0 / self.physics_rate_hz


@dataclass(frozen=True)
class AutopilotConfig:
    """The emulated autopilot, PX4 or ArduCopter (SI).

    Attributes
    ----------
    start : {"hover", "ground"}
        Start armed in HOLD (PX4; LOITER for ArduCopter) at ``start_altitude``, or landed and
        disarmed.
    start_altitude : float
        Start altitude [m].
    offboard_loss_timeout : float
        PX4 ``COM_OF_LOSS_T`` at boot [s]: set-point silence before the OFFBOARD failsafe (PX4's
        default 1.0 s; a ``PARAM_SET`` changes it at run time).
    offboard_min_rate_hz : float
        With a warm-up: set-points must stream faster than this [Hz].
    offboard_warmup : float
        Seconds of set-point streaming demanded before OFFBOARD is accepted [s]. Real PX4 v1.13
        and v1.15 accept OFFBOARD on the first set-point (0, the default).
    ardupilot_version : {"4.5", "4.8"}
        ArduPilot flavour: 4.5.7 (the old parameter names, silence for an unknown one) or
        4.8.0-dev (renamed parameters, PARAM_ERROR for an unknown one).
    px4_version : {"1.13", "1.15"}
        PX4 flavour: which version's parameters, failsafes and inputs are emulated
        (:mod:`sitl.px4.failsafe`).
    system_id, component_id : int
        The vehicle's MAVLink identity.
    flavour : {"px4", "ardupilot"}
        Which autopilot is emulated on the wire (:mod:`sitl.server.flavour`).
    guided_timeout : float
        ArduPilot flavour: start value of ``GUID_TIMEOUT`` [s] (set-point silence before GUIDED
        levels off).
    guided_options : int
        ArduPilot flavour: start value of ``GUID_OPTIONS`` (bit 3, 8: SET_ATTITUDE_TARGET thrust
        is thrust, not a climb rate).
    """

    start: str = "hover"
    start_altitude: float = 10.0
    offboard_loss_timeout: float = 1.0
    offboard_min_rate_hz: float = 2.0
    offboard_warmup: float = 0.0
    px4_version: str = "1.13"
    ardupilot_version: str = "4.5"
    system_id: int = 1
    component_id: int = 1
    flavour: str = "px4"
    guided_timeout: float = 3.0
    guided_options: int = 0


@dataclass(frozen=True)
class SitlConfig:
    """A whole SITL configuration."""

    source: Path
    airframe: Airframe
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)


def load_sitl_config(path: str | Path) -> SitlConfig:
    """Read and validate a SITL config file.

    Raises
    ------
    ConfigError
        On any malformed, missing, unknown or out-of-range key.
    """
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(path, "<file>", str(path), "an existing SITL config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "<syntax>", str(exc), "valid TOML") from None
    root = Table(path, "", data)
    config = SitlConfig(
        source=path,
        airframe=_parse_airframe(root.table("airframe"), path),
        plant=_parse_plant(root.table("plant")),
        sensors=_parse_sensors(root.table("sensors")),
        faults=FaultSchedule.from_tables(root.raw("faults", []), path),
        autopilot=_parse_autopilot(root.table("autopilot")),
    )
    root.finish()
    return config


def _parse_airframe(table: Table, path: Path) -> Airframe:
    value = table.string("file", "airframes/f450.toml")
    table.finish()
    candidate = Path(value).expanduser()
    airframe_path = candidate if candidate.is_absolute() else path.parent / candidate
    if not airframe_path.is_file():
        raise table.error("file", value, f"a path to an airframe TOML file (looked at {airframe_path})")
    return Airframe.from_toml(airframe_path)


def _parse_plant(table: Table) -> PlantConfig:
    plant = PlantConfig(
        kind=table.choice("kind", PLANT_KINDS, "builtin"),
        rig=table.choice("rig", RIGS, "free"),
        physics_rate_hz=table.number("physics_rate_hz", 1000.0, 100.0, 20000.0, unit="Hz"),
        crash_speed=table.number("crash_speed_mps", 3.0, 0.0, 100.0, low_open=True, unit="m/s"),
        wind_ned=table.vector("wind_ned_mps", default=[0.0, 0.0, 0.0], unit="m/s"),
        inertia_scale=table.number("inertia_scale", 1.0, 0.0, 100.0, low_open=True),
        mass_scale=table.number("mass_scale", 1.0, 0.0, 100.0, low_open=True),
        motor_lag_scale=table.number("motor_lag_scale", 1.0, 0.0, 100.0, low_open=True),
    )
    table.finish()
    return plant


def _parse_sensors(table: Table) -> SensorConfig:
    noise = _non_negative_vector(table, "attitude_noise_deg", 0.1, "deg")
    sensors = SensorConfig(
        attitude_source=table.choice("attitude_source", ATTITUDE_SOURCES, "estimator"),
        attitude_noise=tuple(math.radians(v) for v in noise),
        attitude_bias=tuple(math.radians(v) for v in
                            table.vector("attitude_bias_deg", default=[0.0, 0.0, 0.0], unit="deg")),
        attitude_latency=table.number("attitude_latency_ms", 10.0, 0.0, 1000.0, unit="ms") / 1000.0,
        attitude_rate_hz=table.number("attitude_rate_hz", 0.0, 0.0, 10000.0, unit="Hz"),
        gyro_noise=_non_negative_vector(table, "gyro_noise_radps", list(DEFAULT_GYRO_NOISE), "rad/s"),
        gyro_bias=table.vector("gyro_bias_radps", default=[0.0, 0.0, 0.0], unit="rad/s"),
        gyro_fault=table.choice("gyro_fault", GYRO_FAULTS, "none"),
        gyro_range=math.radians(table.number("gyro_range_dps", 2000.0, 0.0, 100000.0,
                                             low_open=True, unit="deg/s")),
        accel_noise=_non_negative_vector(table, "accel_noise_mps2", list(DEFAULT_ACCEL_NOISE),
                                         "m/s^2"),
        accel_vibration=table.number("accel_vibration_mps2", 0.0, 0.0, 1000.0, unit="m/s^2"),
        mag_noise=_non_negative_vector(table, "mag_noise_gauss", list(DEFAULT_MAG_NOISE), "gauss"),
        estimator=_parse_estimator(table.table("estimator")),
        seed=table.integer("seed", 0, 0, 2**63 - 1),
    )
    table.finish()
    return sensors


def _non_negative_vector(table: Table, key: str, default, unit: str) -> tuple:
    values = table.vector(key, default=default, scalar_ok=True, unit=unit)
    if min(values) < 0:
        raise table.error(key, list(values), f"non-negative 1-sigma values [{unit}]")
    return tuple(values)


def _parse_estimator(table: Table) -> EstimatorConfig:
    """``[sensors.estimator]``: PX4's attitude_estimator_q parameters (PX4 defaults)."""
    defaults = EstimatorConfig()
    declination = defaults.mag_declination
    if table.raw("mag_declination_deg", "auto") != "auto":
        declination = math.radians(table.number("mag_declination_deg", None, -180.0, 180.0,
                                                unit="deg (or \"auto\")"))
    estimator = EstimatorConfig(
        w_acc=table.number("att_w_acc", defaults.w_acc, 0.0, 1.0),
        w_mag=table.number("att_w_mag", defaults.w_mag, 0.0, 1.0),
        w_gyro_bias=table.number("att_w_gyro_bias", defaults.w_gyro_bias, 0.0, 1.0),
        bias_max=table.number("att_bias_max", defaults.bias_max, 0.0, 2.0, unit="rad/s"),
        acc_comp=table.boolean("att_acc_comp", defaults.acc_comp),
        mag_declination=declination,
        rate_hz=table.number("rate_hz", defaults.rate_hz, 1.0, 10000.0, unit="Hz"),
    )
    table.finish()
    return estimator


def _parse_autopilot(table: Table) -> AutopilotConfig:
    autopilot = AutopilotConfig(
        start=table.choice("start", STARTS, "hover"),
        start_altitude=table.number("start_altitude_m", 10.0, 0.5, 1000.0, unit="m"),
        offboard_loss_timeout=table.number("offboard_loss_timeout_s", 1.0, 0.0, 60.0, unit="s"),
        offboard_min_rate_hz=table.number("offboard_min_rate_hz", 2.0, 0.0, 1000.0, low_open=True,
                                          unit="Hz"),
        offboard_warmup=table.number("offboard_warmup_s", 0.0, 0.0, 60.0, unit="s"),
        px4_version=table.choice("px4_version", PX4_VERSIONS, "1.13"),
        ardupilot_version=table.choice("ardupilot_version", ARDUPILOT_VERSIONS, "4.5"),
        system_id=table.integer("system_id", 1, 1, 255),
        component_id=table.integer("component_id", 1, 1, 255),
        flavour=table.choice("flavour", FLAVOURS, "px4"),
        guided_timeout=table.number("guided_timeout_s", 3.0, 0.1, 60.0, unit="s"),
        guided_options=table.integer("guided_options", 0, 0, 2**31 - 1),
    )
    table.finish()
    return autopilot
