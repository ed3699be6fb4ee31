"""Service configuration: TOML -> frozen, validated objects. The one place where units change.

Degrees appear only in the file (keys ending ``_deg``, ``_dps``); everything in these objects is SI
(rad, rad/s, s, N, N m). Every error names the file, the key, the value and what is allowed, and
unknown keys are rejected. See ``configs/ni-f450.toml`` for every key with its default.
"""

from __future__ import annotations

import logging
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.errors import CertificateError, ConfigError
from ni_mav.tomlreader import Table

log = logging.getLogger(__name__)

OUTPUT_MODES = ("auto", "actuator", "rates", "attitude")
THRUST_MODES = ("hover", "fixed", "altitude")
LOOP_CLOCKS = ("sample", "timer")
REFERENCE_MODES = ("fixed", "script", "mavlink")
HANDOFFS = ("hold", "level", "stop")
ENGAGE_MODES = ("auto", "pilot")
AUTOPILOTS = ("auto", "px4", "ardupilot")
#: ``[safety] ardupilot_handoff_mode``: "auto" (None: chosen at hand-back, see
#: :mod:`ni_mav.service.ardupilot.handoff`) or a fixed ArduCopter mode.
ARDUPILOT_HANDOFF_MODES = {"auto": None, "ALT_HOLD": 2, "LOITER": 5, "BRAKE": 17, "LAND": 9}
AUTOPILOT_HOLD_POLICIES = ("set", "refuse", "warn")


def default_config_path() -> Path:
    """Path of the installed default service config ``ni-f450.toml``."""
    return Path(str(resources.files("ni_mav.configs").joinpath("ni-f450.toml")))


#: The shipped rates-mode configs, each certified on its autopilot's default rate loop.
RATES_CONFIG_NAMES = {"px4": "ni-f450-rates.toml", "ardupilot": "ni-f450-ardupilot.toml"}


def rates_config_path(autopilot: str) -> Path:
    """Path of the installed rates-mode config for ``autopilot`` ("px4" or "ardupilot")."""
    return Path(str(resources.files("ni_mav.configs").joinpath(RATES_CONFIG_NAMES[autopilot])))


def default_airframe_path() -> Path:
    """Path of the installed default airframe ``airframes/f450.toml``."""
    return Path(str(resources.files("ni_mav.configs").joinpath("airframes/f450.toml")))


@dataclass(frozen=True)
class ControllerConfig:
    """NI law gains (paper Sections 4.1-4.2), SI units.

    Attributes
    ----------
    kp : tuple of 3 float
        Inner-loop stiffness per axis [N m/rad].
    gamma : tuple of 3 tuples
        3x3 symmetric positive-definite Gamma.
    phi : tuple of 3 float
        Phi diagonal [rad/(N m)]; the filter DC gain is 1/phi [N m/rad].
    torque_limit : tuple of 3 float
        Symmetric body-torque clip [N m].
    discretisation : str
        ``"zoh"`` or ``"tustin"``.
    allow_uncertified : bool
        Fly gains that fail the certificate (SITL research only; logged loudly).
    ki : tuple of 3 float
        Integral gain on the attitude error [N m/(rad s)]; 0 = the paper's law (no integrator).
    integral_limit : tuple of 3 float or None
        Largest integral torque per axis [N m]; None = half of ``torque_limit``.
    """

    kp: tuple[float, float, float]
    gamma: tuple[tuple[float, float, float], ...]
    phi: tuple[float, float, float]
    torque_limit: tuple[float, float, float]
    discretisation: str = "zoh"
    allow_uncertified: bool = False
    ki: tuple[float, float, float] = (0.0, 0.0, 0.0)
    integral_limit: tuple[float, float, float] | None = None

    @property
    def gamma_matrix(self) -> np.ndarray:
        """Gamma as a numpy 3x3 array."""
        return np.array(self.gamma, dtype=float)


@dataclass(frozen=True)
class LoopConfig:
    """Control loop: the rate ATTITUDE is asked for, and what clocks the law."""

    rate_hz: float = 250.0
    #: "sample": the law runs as each ATTITUDE arrives, a deadline tick watches for missing ones;
    #: "timer": a free-running fixed-rate timer (the latest sample waits for the next tick).
    clock: str = "sample"
    #: ``ni-mav run`` only: "auto" asks for SCHED_FIFO and locked memory and says what it got,
    #: "on" refuses to run without them, "off" leaves the scheduling alone
    #: (:mod:`ni_mav.service.realtime`).
    realtime: str = "auto"
    realtime_priority: int = 50

    @property
    def period(self) -> float:
        """Loop period T [s]."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class LinkConfig:
    """MAVLink connection and identity."""

    connect: str = "udpin:0.0.0.0:14540"
    system_id: int = 1
    autopilot_system_id: int = 1
    autopilot_component_id: int = 1
    component_id: int = 191
    signing_key_file: Path | None = None
    require_signed: bool = False
    autopilot: str = "auto"


@dataclass(frozen=True)
class OutputConfig:
    """What the service sends (``SET_ACTUATOR_CONTROL_TARGET`` or ``SET_ATTITUDE_TARGET``)."""

    #: "auto": actuator where the autopilot accepts it (PX4 v1.13 and older), rates otherwise.
    mode: str = "auto"
    rate_loop_p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    max_rate: tuple[float, float, float] = tuple(np.deg2rad([220.0, 220.0, 200.0]))
    #: ArduPilot's rate-loop P (ATC_RAT_RLL_P, ATC_RAT_PIT_P, ATC_RAT_YAW_P), used instead of
    #: ``rate_loop_p`` when the autopilot is ArduPilot.
    ardupilot_rate_loop_p: tuple[float, float, float] = (0.135, 0.135, 0.18)
    #: True when the file sets ``rate_loop_p`` or ``ardupilot_rate_loop_p``: they then override
    #: the gains read from the vehicle (with a warning); otherwise they are only the fallback.
    rate_loop_p_from_file: bool = False


@dataclass(frozen=True)
class ThrustConfig:
    """Collective thrust: hover (m g, tilt-compensated), fixed, or velocity-free altitude hold."""

    mode: str = "hover"
    fixed: float = 0.5
    altitude_kp: float = 6.0
    altitude_gamma: float = 20.0
    altitude_phi: float = 0.25
    altitude_max_tilt: float = math.radians(40.0)
    #: ArduPilot, climb-rate semantics (GUID_OPTIONS bit 3 clear), altitude mode: climb-rate
    #: demand per metre of height error [1/s] and its limit [m/s].
    ardupilot_climb_gain: float = 1.0
    ardupilot_max_climb_rate: float = 1.0
    #: Take-off after the service armed a landed vehicle (``altitude`` mode only): climb this far
    #: above the height at engagement [m] (0: no take-off), at this rate [m/s].
    takeoff_height: float = 0.0
    takeoff_climb_rate: float = 0.5


@dataclass(frozen=True)
class ScriptStep:
    """One set-point of a reference script, relative to engagement."""

    at: float
    attitude: tuple[float, float, float]
    ramp: float = 0.0


@dataclass(frozen=True)
class ReferenceConfig:
    """Where the attitude reference comes from. Angles in rad."""

    mode: str = "fixed"
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    relative_yaw: bool = True
    prefilter: tuple[bool, bool, bool] = (True, True, False)
    script: tuple[ScriptStep, ...] = ()
    mavlink_timeout: float = 0.5
    manual_max_angle: float = math.radians(30.0)
    manual_max_yaw_rate: float = math.radians(90.0)


@dataclass(frozen=True)
class SafetyConfig:
    """Sample checks, watchdog and hand-back."""

    attitude_timeout: float = 0.050
    max_tilt: float = math.radians(45.0)
    heartbeat_timeout: float = 3.0
    handoff: str = "hold"
    level_duration: float = 2.0
    reengage_delay: float = 2.0
    ardupilot_handoff_mode: int | None = None
    position_timeout: float = 0.5
    max_autopilot_hold: float = 0.1
    autopilot_hold: str = "set"
    max_hold_excursion: float = math.radians(10.0)


@dataclass(frozen=True)
class EngageConfig:
    """How the service takes over (PX4 OFFBOARD / ArduPilot GUIDED_NOGPS)."""

    mode: str = "auto"
    arm: bool = False
    stream_before: float = 1.0
    request_timeout: float = 5.0


@dataclass(frozen=True)
class LogConfig:
    """Records written to a log directory."""

    directory: Path | None = None
    tlog: bool = True
    csv: bool = True
    #: A record file that grows past this many MB goes on in a new part (0: no limit).
    max_file_mb: float = 0.0
    #: At most this many ``ni-mav-*`` files of each kind in the directory, oldest deleted (0: all).
    keep_files: int = 0


@dataclass(frozen=True)
class Config:
    """A whole service configuration."""

    source: Path
    airframe: Airframe
    controller: ControllerConfig
    loop: LoopConfig = field(default_factory=LoopConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    thrust: ThrustConfig = field(default_factory=ThrustConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    engage: EngageConfig = field(default_factory=EngageConfig)
    log: LogConfig = field(default_factory=LogConfig)

    def with_overrides(self, **sections) -> "Config":
        """A copy with whole sections replaced (``config.with_overrides(link=...)``)."""
        return replace(self, **sections)


# ------------------------------------------------------------------------------------ loading
def load_config(path: str | Path, certify: bool = True) -> Config:
    """Read and validate a service config file.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    certify : bool
        Refuse gains that fail the stability certificate (unless the file sets
        ``[controller] allow_uncertified = true``, which logs a loud warning).

    Raises
    ------
    ConfigError
        On any malformed, missing, unknown or out-of-range key.
    CertificateError
        When the gains fail the certificate and are not explicitly allowed.
    """
    path = Path(path)
    data = _read_toml(path)
    root = Table(path, "", data)
    config = parse_config(root, path)
    root.finish()
    if certify:
        enforce_certificate(config)
    return config


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(path, "<file>", str(path), "an existing config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "<syntax>", str(exc), "valid TOML") from None


def parse_config(root: Table, path: Path) -> Config:
    """Parse every section of an opened config table."""
    airframe = _parse_airframe(root.table("airframe"), path)
    loop = _parse_loop(root.table("loop"))
    controller = _parse_controller(root.table("controller"), airframe)
    link = _parse_link(root.table("link"), path)
    output = _parse_output(root.table("output"))
    if link.autopilot == "ardupilot":
        from ni_mav.service.flavour import ArduPilotFlavour

        if output.mode != "auto":
            ArduPilotFlavour().check_output_mode(output.mode, path)  # no actuator input on ArduPilot
    return Config(
        source=path,
        airframe=airframe,
        controller=controller,
        loop=loop,
        link=link,
        output=output,
        thrust=_parse_thrust(root.table("thrust")),
        reference=_parse_reference(root.table("reference")),
        safety=_parse_safety(root.table("safety"), loop),
        engage=_parse_engage(root.table("engage")),
        log=_parse_log(root.table("log"), path),
    )


def _resolve(path: Path, value: str) -> Path:
    candidate = Path(value).expanduser()
    return candidate if candidate.is_absolute() else (path.parent / candidate)


def _parse_airframe(table: Table, path: Path) -> Airframe:
    file_value = table.string("file", "airframes/f450.toml")
    table.finish()
    airframe_path = _resolve(path, file_value)
    if not airframe_path.is_file():
        # A relative path that is not beside the config names one of the installed airframes,
        # so a config mounted alone (Docker, /etc/ni-mav) still finds airframes/f450.toml.
        installed = default_airframe_path().parent.parent / file_value
        if Path(file_value).is_absolute() or not installed.is_file():
            raise table.error("file", file_value, "a path to an airframe TOML file, relative to the "
                              f"config or to the installed configs (looked at {airframe_path})")
        airframe_path = installed
    return Airframe.from_toml(airframe_path)


def _parse_controller(table: Table, airframe: Airframe) -> ControllerConfig:
    kp = table.vector("kp", positive=True, unit="N m/rad")
    gamma = _parse_gamma(table)
    phi = table.vector("phi", positive=True, scalar_ok=True, unit="rad/(N m)")
    limit_value = table.raw("torque_limit_nm", "airframe")
    if limit_value == "airframe":
        limit = tuple(float(v) for v in airframe.hover_torque_authority)
    else:
        limit = table.vector("torque_limit_nm", positive=True, scalar_ok=True, unit="N m")
    discretisation = table.choice("discretisation", ("zoh", "tustin"), "zoh")
    allow = table.boolean("allow_uncertified", False)
    ki = table.vector("ki", default=(0.0, 0.0, 0.0), scalar_ok=True, unit="N m/(rad s)")
    if any(k < 0.0 for k in ki):
        raise table.error("ki", table.raw("ki"), "one or 3 finite numbers >= 0 [N m/(rad s)] "
                          "(0: no integral action, the paper's law)")
    integral_limit = None
    if table.raw("integral_limit_nm", None) is not None:
        integral_limit = table.vector("integral_limit_nm", positive=True, scalar_ok=True,
                                      unit="N m")
    table.finish()
    return ControllerConfig(kp=kp, gamma=gamma, phi=phi, torque_limit=limit,
                            discretisation=discretisation, allow_uncertified=allow, ki=ki,
                            integral_limit=integral_limit)


def _parse_gamma(table: Table) -> tuple[tuple[float, ...], ...]:
    value = table.raw("gamma")
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        rows = [tuple(row) for row in value]
        matrix = np.array(rows, dtype=float) if all(len(r) == 3 for r in rows) and len(rows) == 3 else None
        allowed = "3 positive numbers (diagonal) or a 3x3 symmetric positive-definite matrix"
        if matrix is None or not np.all(np.isfinite(matrix)) or not np.allclose(matrix, matrix.T):
            raise table.error("gamma", value, allowed)
        if np.linalg.eigvalsh(matrix).min() <= 0:
            raise table.error("gamma", value, allowed + " (this one is not positive definite)")
        return tuple(tuple(float(v) for v in row) for row in matrix)
    diag = table.vector("gamma", positive=True)
    return tuple(tuple(float(v) for v in row) for row in np.diag(diag))


def _parse_loop(table: Table) -> LoopConfig:
    rate = table.number("rate_hz", 250.0, 50.0, 1000.0, unit="Hz")
    clock = table.choice("clock", LOOP_CLOCKS, "sample")
    realtime = table.choice("realtime", ("auto", "on", "off"), "auto")
    priority = table.integer("realtime_priority", 50, 1, 99)
    table.finish()
    return LoopConfig(rate_hz=rate, clock=clock, realtime=realtime, realtime_priority=priority)


def _parse_link(table: Table, path: Path) -> LinkConfig:
    connect = table.string("connect", LinkConfig.connect)
    if not _looks_like_connection(connect):
        raise table.error("connect", connect,
                          "a mavutil connection string: udpin:HOST:PORT, udpout:HOST:PORT or DEVICE:BAUD")
    key_value = table.string("signing_key_file", "")
    key_file = _resolve(path, key_value) if key_value else None
    link = LinkConfig(
        connect=connect,
        system_id=table.integer("system_id", 1, 1, 255),
        autopilot_system_id=table.integer("autopilot_system_id", 1, 1, 255),
        autopilot_component_id=table.integer("autopilot_component_id", 1, 1, 255),
        component_id=table.integer("component_id", 191, 1, 255),
        signing_key_file=key_file,
        require_signed=table.boolean("require_signed", False),
        autopilot=table.choice("autopilot", AUTOPILOTS, "auto"),
    )
    if link.require_signed and key_file is None:
        raise table.error("require_signed", True, "false unless signing_key_file is set")
    table.finish()
    return link


def _looks_like_connection(text: str) -> bool:
    if text.startswith(("udpin:", "udpout:", "udp:")):
        parts = text.split(":")
        return len(parts) == 3 and parts[2].isdigit() and 0 < int(parts[2]) < 65536
    device, _, baud = text.rpartition(":")
    return bool(device) and baud.isdigit() and int(baud) > 0


def _parse_output(table: Table) -> OutputConfig:
    mode = table.choice("mode", OUTPUT_MODES, "auto")
    from_file = "rate_loop_p" in table.data or "ardupilot_rate_loop_p" in table.data
    p = table.vector("rate_loop_p", positive=True, default=[0.15, 0.15, 0.2],
                     unit="normalised torque per rad/s")
    max_rate = table.vector("max_rate_dps", positive=True, default=[220.0, 220.0, 200.0], unit="deg/s")
    ardupilot_p = table.vector("ardupilot_rate_loop_p", positive=True, default=[0.135, 0.135, 0.18],
                               unit="normalised torque per rad/s")
    table.finish()
    return OutputConfig(mode=mode, rate_loop_p=p, max_rate=tuple(np.deg2rad(max_rate)),
                        ardupilot_rate_loop_p=ardupilot_p, rate_loop_p_from_file=from_file)


def _parse_thrust(table: Table) -> ThrustConfig:
    thrust = ThrustConfig(
        mode=table.choice("mode", THRUST_MODES, "hover"),
        fixed=table.number("fixed", 0.5, 0.0, 1.0, unit="normalised"),
        altitude_kp=table.number("altitude_kp", 6.0, 0.0, 1e4, low_open=True, unit="N/m"),
        altitude_gamma=table.number("altitude_gamma", 20.0, 0.0, 1e6, low_open=True),
        altitude_phi=table.number("altitude_phi", 0.25, 0.0, 1e3, low_open=True, unit="m/N"),
        altitude_max_tilt=math.radians(table.number("altitude_max_tilt_deg", 40.0, 0.0, 80.0,
                                                    low_open=True, unit="deg")),
        ardupilot_climb_gain=table.number("ardupilot_climb_gain", 1.0, 0.0, 10.0, low_open=True,
                                          unit="1/s"),
        ardupilot_max_climb_rate=table.number("ardupilot_max_climb_rate", 1.0, 0.0, 10.0,
                                              low_open=True, unit="m/s"),
        takeoff_height=table.number("takeoff_height_m", 0.0, 0.0, 100.0, unit="m"),
        takeoff_climb_rate=table.number("takeoff_climb_rate_mps", 0.5, 0.0, 3.0, low_open=True,
                                        unit="m/s"),
    )
    if thrust.takeoff_height > 0.0 and thrust.mode != "altitude":
        raise table.error("takeoff_height_m", thrust.takeoff_height,
                          f"0 unless mode = \"altitude\" (a take-off needs the height hold; "
                          f"mode = {thrust.mode!r})")
    from ni_mav.service.thrust import altitude_dc_gain_margin

    if altitude_dc_gain_margin(thrust.altitude_kp, thrust.altitude_phi) <= 0.0:
        raise table.error("altitude_phi", thrust.altitude_phi,
                          f"altitude_phi * altitude_kp > 1 (the NI DC-gain condition; "
                          f"altitude_kp = {thrust.altitude_kp})")
    table.finish()
    return thrust


def _parse_reference(table: Table) -> ReferenceConfig:
    mode = table.choice("mode", REFERENCE_MODES, "fixed")
    attitude = _angles_deg(table, 0.0)
    relative_yaw = table.boolean("relative_yaw", True)
    prefilter = _booleans(table, "prefilter", [True, True, False])
    steps = table.raw("script", [])
    if not isinstance(steps, list):
        raise table.error("script", steps, "an array of tables [[reference.script]]")
    script = tuple(_parse_step(Table(table.source, f"reference.script[{i}]", step))
                   for i, step in enumerate(steps))
    if any(b.at <= a.at for a, b in zip(script, script[1:])):
        raise table.error("script", [s.at for s in script], "steps with strictly increasing at_s")
    if mode == "script" and not script:
        raise table.error("script", [], "at least one [[reference.script]] step when mode = 'script'")
    timeout = table.number("mavlink_timeout_ms", 500.0, 10.0, 10000.0, unit="ms") / 1000.0
    max_angle = table.number("manual_max_angle_deg", 30.0, 1.0, 80.0, unit="deg")
    max_yaw_rate = table.number("manual_max_yaw_rate_dps", 90.0, 1.0, 720.0, unit="deg/s")
    table.finish()
    return ReferenceConfig(mode=mode, attitude=attitude, relative_yaw=relative_yaw, prefilter=prefilter,
                           script=script, mavlink_timeout=timeout,
                           manual_max_angle=math.radians(max_angle),
                           manual_max_yaw_rate=math.radians(max_yaw_rate))


def _booleans(table: Table, key: str, default: list[bool]) -> tuple[bool, bool, bool]:
    value = table.raw(key, default)
    value = [value] * 3 if isinstance(value, bool) else value
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, bool) for v in value)):
        raise table.error(key, value, "true, false, or 3 of them (roll, pitch, yaw)")
    return tuple(value)


def _angles_deg(table: Table, default: float) -> tuple[float, float, float]:
    roll = table.number("roll_deg", default, -80.0, 80.0, unit="deg")
    pitch = table.number("pitch_deg", default, -80.0, 80.0, unit="deg")
    yaw = table.number("yaw_deg", default, -360.0, 360.0, unit="deg")
    return (math.radians(roll), math.radians(pitch), math.radians(yaw))


def _parse_step(table: Table) -> ScriptStep:
    step = ScriptStep(at=table.number("at_s", low=0.0, unit="s"),
                      attitude=_angles_deg(table, 0.0),
                      ramp=table.number("ramp_s", 0.0, 0.0, 60.0, unit="s"))
    table.finish()
    return step


def _parse_safety(table: Table, loop: LoopConfig) -> SafetyConfig:
    timeout_ms = table.number("attitude_timeout_ms", 50.0, 1.0, 1000.0, unit="ms")
    if timeout_ms / 1000.0 < loop.period:
        raise table.error("attitude_timeout_ms", timeout_ms,
                          f"at least one loop period ({loop.period * 1000:.1f} ms)")
    handoff_mode = table.choice("ardupilot_handoff_mode", tuple(ARDUPILOT_HANDOFF_MODES), "auto")
    safety = SafetyConfig(
        attitude_timeout=timeout_ms / 1000.0,
        max_tilt=math.radians(table.number("max_tilt_deg", 45.0, 5.0, 80.0, unit="deg")),
        heartbeat_timeout=table.number("heartbeat_timeout_s", 3.0, 0.5, 30.0, unit="s"),
        handoff=table.choice("handoff", HANDOFFS, "hold"),
        level_duration=table.number("level_duration_s", 2.0, 0.0, 60.0, unit="s"),
        reengage_delay=table.number("reengage_delay_s", 2.0, 0.0, 600.0, unit="s"),
        ardupilot_handoff_mode=ARDUPILOT_HANDOFF_MODES[handoff_mode],
        position_timeout=table.number("position_timeout_ms", 500.0, 10.0, 10000.0, unit="ms") / 1000.0,
        max_autopilot_hold=table.number("max_autopilot_hold_s", 0.1, 0.1, 60.0, unit="s"),
        autopilot_hold=table.choice("autopilot_hold", AUTOPILOT_HOLD_POLICIES, "set"),
        max_hold_excursion=math.radians(table.number("max_hold_excursion_deg", 10.0, 1.0, 90.0,
                                                     unit="deg")),
    )
    table.finish()
    return safety


def _parse_engage(table: Table) -> EngageConfig:
    engage = EngageConfig(
        mode=table.choice("mode", ENGAGE_MODES, "auto"),
        arm=table.boolean("arm", False),
        stream_before=table.number("stream_before_s", 1.0, 0.0, 30.0, unit="s"),
        request_timeout=table.number("request_timeout_s", 5.0, 0.5, 60.0, unit="s"),
    )
    table.finish()
    return engage


def _parse_log(table: Table, path: Path) -> LogConfig:
    directory = table.string("dir", "")
    log_config = LogConfig(directory=_resolve(path, directory) if directory else None,
                           tlog=table.boolean("tlog", True), csv=table.boolean("csv", True),
                           max_file_mb=table.number("max_file_mb", 0.0, low=0.0, high=1e6),
                           keep_files=table.integer("keep_files", 0, low=0, high=100_000))
    table.finish()
    return log_config


# ------------------------------------------------------------------------------- certificate
def enforce_certificate(config: Config) -> None:
    """Refuse uncertified gains unless ``allow_uncertified``; warn loudly when allowed."""
    from ni_mav.analysis.certificate import certify

    report = certify(config)
    if report.certified:
        return
    reasons = "; ".join(report.failures)
    if config.controller.allow_uncertified:
        log.warning("!!! UNCERTIFIED GAINS in %s (allow_uncertified = true): %s. "
                    "The paper's stability theorem does not cover this flight.", config.source, reasons)
        return
    raise CertificateError(f"{config.source}: [controller] gains fail the stability certificate: "
                           f"{reasons}. Fix the gains (see `ni-mav check`), or set "
                           "[controller] allow_uncertified = true for SITL research only.")
