"""Quadrotor airframe: geometry, rotor model, control allocation and the normalised torque scale.

Everything that turns "collective thrust and body torques" into "four motor commands" (and back)
lives here, once, so that the service's output encoder and the SITL's mixer agree exactly.

Conventions
-----------
* Body frame FRD; rotor ``i`` sits at ``(x_i, y_i)`` and pushes along ``-z``.
* A rotor's thrust ``f_i = kf w_i^2`` [N]; its reaction torque about body z is
  ``spin_i * km w_i^2`` [N m] (``spin = +1`` for a rotor turning counter-clockwise seen from above).
* Motor command ``u_i`` in [0, 1] is thrust-linearised: ``f_i = f_max u_i`` and the steady rotor
  speed is ``w_max sqrt(u_i)`` (an ESC with thrust linearisation, like PX4 ``THR_MDL_FAC`` = 1).
* Normalised thrust (``controls[3]`` of ``SET_ACTUATOR_CONTROL_TARGET``) is the collective
  ``sum f_i / (4 f_max)`` in [0, 1].
* **Normalised torque.** ``controls[0..2]`` are the *autopilot's* units: its mixer table
  (:mod:`ni_mav.mixer`, named by the file's ``mixer`` key) turns them into motor commands, and the
  physical geometry turns those into body torque. :attr:`Airframe.control_effectiveness` is the
  3x3 matrix from normalised torque to body torque [N m]; on PX4's quad_x one unit of roll is
  1.41x the torque with one side of the frame at full thrust and the other off, one unit of yaw 2x.
  On an asymmetric table (PX4's quad_w on a square frame) yaw also makes roll, and the matrix has
  off-diagonal terms. It is defined here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ni_mav.errors import ConfigError
from ni_mav.mixer import FRAME_NAMES, Mixer, ardupilot_mixer, px4_mixer

_REQUIRED_KEYS = {
    "name": str,
    "mass_kg": float,
    "inertia_kgm2": list,
    "gravity_mps2": float,
    "rotor_positions_m": list,
    "rotor_spin": list,
    "rotor_inertia_kgm2": float,
    "thrust_coeff_N_per_rad2s2": float,
    "moment_coeff_Nm_per_rad2s2": float,
    "rotor_speed_min_radps": float,
    "rotor_speed_max_radps": float,
    "motor_time_constant_s": float,
    "drag_linear_N_per_mps": float,
    "drag_angular_Nm_per_radps": float,
    "mixer": str,
}
#: Keys that may appear but are not required.
_OPTIONAL_KEYS = {"mixer_table": list}


@dataclass(frozen=True)
class Airframe:
    """A rigid X quadrotor with four fixed-pitch rotors.

    Parameters
    ----------
    name : str
        Human-readable name.
    mass : float
        Mass [kg].
    inertia : tuple of float
        Principal moments of inertia (Ixx, Iyy, Izz) [kg m^2].
    gravity : float
        Gravitational acceleration [m/s^2].
    rotor_positions : tuple
        Four (x, y) rotor positions in FRD [m].
    rotor_spin : tuple of int
        +1 counter-clockwise seen from above, -1 clockwise.
    rotor_inertia : float
        Inertia of one rotor about its spin axis [kg m^2].
    kf : float
        Thrust coefficient [N/(rad/s)^2].
    km : float
        Reaction-moment coefficient [N m/(rad/s)^2].
    rotor_speed_min, rotor_speed_max : float
        Rotor-speed limits [rad/s].
    motor_time_constant : float
        First-order rotor-speed lag [s].
    drag_linear : float
        Translational drag [N/(m/s)].
    drag_angular : float
        Rotational drag [N m/(rad/s)].
    frame : str
        The file's ``mixer``: ``quad_x``, ``quad_w``, ``quad_plus`` or ``table``.
    mixer : Mixer
        The normalised mixing table in use (:mod:`ni_mav.mixer`): PX4 v1.13's for the frame as
        loaded; :meth:`for_autopilot` gives the airframe with another autopilot's table.
    source : str
        Where the numbers came from (file path), for error messages.
    measured_hover_throttle : float, optional
        The vehicle's own hover-throttle estimate (PX4 ``MPC_THR_HOVER``, ArduPilot
        ``MOT_THST_HOVER``): when set, normalised thrust is scaled so that ``m g`` maps to it
        (:meth:`with_hover_throttle`).
    """

    name: str
    mass: float
    inertia: tuple[float, float, float]
    gravity: float
    rotor_positions: tuple[tuple[float, float], ...]
    rotor_spin: tuple[int, int, int, int]
    rotor_inertia: float
    kf: float
    km: float
    rotor_speed_min: float
    rotor_speed_max: float
    motor_time_constant: float
    drag_linear: float
    drag_angular: float
    frame: str
    mixer: Mixer
    source: str = "<memory>"
    measured_hover_throttle: float | None = None

    # ----------------------------------------------------------------- derived quantities
    @property
    def inertia_matrix(self) -> np.ndarray:
        """Body inertia matrix diag(Ixx, Iyy, Izz) [kg m^2]."""
        return np.diag(self.inertia)

    @property
    def max_rotor_thrust(self) -> float:
        """Thrust of one rotor at full command, ``kf w_max^2`` [N]."""
        return self.kf * self.rotor_speed_max**2

    @property
    def hover_thrust(self) -> float:
        """Collective thrust that balances gravity, ``m g`` [N]."""
        return self.mass * self.gravity

    @property
    def hover_throttle(self) -> float:
        """Normalised collective thrust at hover, in [0, 1] (the vehicle's, once measured)."""
        return self.hover_thrust / self.thrust_per_unit

    @cached_property
    def effectiveness(self) -> np.ndarray:
        """Effectiveness matrix ``B`` (4x4): ``[T, tau_x, tau_y, tau_z] = B f``.

        ``T`` is the collective thrust along -z [N], ``tau`` the body torque [N m] and ``f`` the
        four rotor thrusts [N].
        """
        pos = np.asarray(self.rotor_positions, dtype=float)
        spin = np.asarray(self.rotor_spin, dtype=float)
        matrix = np.vstack([
            np.ones(4),
            -pos[:, 1],
            pos[:, 0],
            spin * self.km / self.kf,
        ])
        matrix.flags.writeable = False
        return matrix

    @cached_property
    def control_effectiveness(self) -> np.ndarray:
        """Body torque [N m] per unit of normalised (roll, pitch, yaw) torque, 3x3.

        ``tau = C @ controls[0..2]``: the mixer's motor commands times the full rotor thrust, through
        the physical geometry (:attr:`effectiveness`). Diagonal for a mixer that matches the frame.
        """
        matrix = self.effectiveness[1:] @ (self.mixer.table[:, :3] * self.max_rotor_thrust)
        matrix[np.abs(matrix) < 1e-12] = 0.0
        matrix.flags.writeable = False
        return matrix

    @cached_property
    def _inverse_control_effectiveness(self) -> np.ndarray:
        inverse = np.linalg.inv(self.control_effectiveness)
        inverse.flags.writeable = False
        return inverse

    @property
    def torque_scale(self) -> np.ndarray:
        """On-axis body torque [N m] of one unit of normalised torque (roll, pitch, yaw).

        The diagonal of :attr:`control_effectiveness`; used for per-axis limits and reports.
        """
        return np.diag(self.control_effectiveness).copy()

    @property
    def thrust_per_unit(self) -> float:
        """Collective thrust [N] of one unit of normalised thrust.

        From the rotors (all at full command) or, once the vehicle's hover throttle is known,
        ``m g / hover throttle``: what the vehicle's thrust really is per unit, mass errors and
        weaker motors included.
        """
        if self.measured_hover_throttle is not None:
            return self.hover_thrust / self.measured_hover_throttle
        return float(self.mixer.table[:, 3].sum() * self.max_rotor_thrust)

    @property
    def model_hover_throttle(self) -> float:
        """The hover throttle the file's mass and rotors predict (ignores the measured one)."""
        return self.hover_thrust / float(self.mixer.table[:, 3].sum() * self.max_rotor_thrust)

    def with_hover_throttle(self, value: float) -> "Airframe":
        """This airframe with the vehicle's hover throttle (0 < value < 1) for its thrust scale."""
        if not (0.0 < float(value) < 1.0):
            raise ValueError(f"hover throttle must be in (0, 1), got {value!r}")
        return dataclasses.replace(self, measured_hover_throttle=float(value))

    @property
    def hover_torque_authority(self) -> np.ndarray:
        """Largest symmetric body torque [N m] the mixer can make about each axis while hovering.

        Each axis is driven alone from the hover command until the first motor reaches 0 or full;
        the torque that makes is the authority. Used as the default torque limit of the controllers.
        """
        hover = self.hover_throttle * self.mixer.table[:, 3]
        headroom = np.minimum(hover, 1.0 - hover)
        authority = np.empty(3)
        for axis in range(3):
            column = np.abs(self.mixer.table[:, axis])
            active = column > 1e-9
            units = np.min(headroom[active] / column[active])
            authority[axis] = units * self.control_effectiveness[axis, axis]
        return authority

    # ----------------------------------------------------------------- conversions
    def normalise_torque(self, torque: np.ndarray) -> np.ndarray:
        """Body torque [N m] -> normalised torque (``controls[0..2]``), unclipped."""
        return np.asarray(torque, dtype=float) @ self._inverse_control_effectiveness.T

    def denormalise_torque(self, controls: np.ndarray) -> np.ndarray:
        """Normalised torque (``controls[0..2]``) -> body torque [N m]."""
        return np.asarray(controls, dtype=float) @ self.control_effectiveness.T

    def normalise_thrust(self, thrust: float) -> float:
        """Collective thrust [N] -> normalised thrust in [0, 1] (unclipped)."""
        return float(thrust) / self.thrust_per_unit

    def denormalise_thrust(self, throttle: float) -> float:
        """Normalised thrust -> collective thrust [N]."""
        return float(throttle) * self.thrust_per_unit

    def rotor_thrusts_to_wrench(self, thrusts: np.ndarray) -> np.ndarray:
        """Rotor thrusts [N] -> ``[T, tau_x, tau_y, tau_z]`` [N, N m]."""
        return self.effectiveness @ np.asarray(thrusts, dtype=float)

    def rotor_speeds_to_thrusts(self, speeds: np.ndarray) -> np.ndarray:
        """Rotor speeds [rad/s] -> rotor thrusts ``kf w^2`` [N]."""
        return self.kf * np.square(speeds)

    def thrusts_to_rotor_speeds(self, thrusts: np.ndarray) -> np.ndarray:
        """Rotor thrusts [N] -> rotor speeds [rad/s] (negative thrusts give zero speed)."""
        return np.sqrt(np.clip(thrusts, 0.0, None) / self.kf)

    def motor_commands_to_speeds(self, commands: np.ndarray) -> np.ndarray:
        """Normalised motor commands in [0, 1] -> steady rotor-speed set-points [rad/s]."""
        u = np.clip(np.asarray(commands, dtype=float), 0.0, 1.0)
        speed = self.rotor_speed_max * np.sqrt(u)
        return np.clip(speed, self.rotor_speed_min, self.rotor_speed_max)

    def thrusts_to_motor_commands(self, thrusts: np.ndarray) -> np.ndarray:
        """Rotor thrusts [N] -> normalised motor commands in [0, 1]."""
        return np.clip(np.asarray(thrusts, dtype=float) / self.max_rotor_thrust, 0.0, 1.0)

    # ----------------------------------------------------------------- allocation
    def allocate(self, thrust: float, torque: np.ndarray) -> np.ndarray:
        """Collective thrust and body torque -> four rotor thrusts within [0, f_max].

        The request is expressed in the autopilot's normalised units and mixed by its table
        (:meth:`ni_mav.mixer.Mixer.motor_commands`: roll/pitch first, then the collective shifts,
        yaw gets the headroom left), so a wrong table shows up as a wrong torque.

        Parameters
        ----------
        thrust : float
            Desired collective thrust [N].
        torque : array_like, shape (3,)
            Desired body torque [N m].

        Returns
        -------
        numpy.ndarray, shape (4,)
            Rotor thrusts [N], each in [0, f_max].
        """
        controls = np.append(self.normalise_torque(torque), self.normalise_thrust(thrust))
        return self.max_rotor_thrust * self.mixer.motor_commands(controls)

    def allocate_normalised(self, controls: np.ndarray) -> np.ndarray:
        """``controls[0..3]`` (roll, pitch, yaw torque in -1..1, thrust 0..1) -> motor commands."""
        return self.mixer.motor_commands(controls)

    # ----------------------------------------------------------------- autopilots
    def for_autopilot(self, autopilot: str, allocator: Mixer | None = None) -> "Airframe":
        """This airframe with the table ``autopilot`` uses for its frame.

        Parameters
        ----------
        autopilot : {"px4", "ardupilot"}
        allocator : Mixer, optional
            PX4 v1.14+: the table its control allocator computed from ``CA_ROTORn_*``.

        Raises
        ------
        ConfigError
            ArduPilot has no table for the frame (``quad_w``).
        """
        if allocator is not None:
            return dataclasses.replace(self, mixer=allocator)
        if self.frame == "table":
            return self
        if autopilot == "px4":
            return dataclasses.replace(self, mixer=px4_mixer(self.frame))
        try:
            return dataclasses.replace(self, mixer=ardupilot_mixer(self.frame))
        except KeyError:
            raise ConfigError(self.source, "mixer", self.frame,
                              "quad_x (FRAME_TYPE 1) or quad_plus (FRAME_TYPE 0) on ArduPilot, "
                              "or \"table\" with ArduPilot's motor factors") from None

    # ----------------------------------------------------------------- loading
    @classmethod
    def from_toml(cls, path: str | Path) -> "Airframe":
        """Load an airframe file such as ``configs/airframes/f450.toml``.

        Raises
        ------
        ConfigError
            Naming the file, the key, the value and what is allowed.
        """
        path = Path(path)
        try:
            with path.open("rb") as handle:
                data = tomllib.load(handle)
        except FileNotFoundError:
            raise ConfigError(path, "airframe", str(path), "an existing airframe TOML file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(path, "<syntax>", str(exc), "valid TOML") from None
        return cls.from_mapping(data, source=str(path))

    @classmethod
    def from_mapping(cls, data: dict, source: str = "<memory>") -> "Airframe":
        """Build an airframe from a parsed airframe table (see :meth:`from_toml`)."""
        _check_airframe_keys(data, source)
        values = {key: data[key] for key in _REQUIRED_KEYS}
        airframe = cls(
            name=values["name"],
            mass=float(values["mass_kg"]),
            inertia=tuple(float(v) for v in values["inertia_kgm2"]),
            gravity=float(values["gravity_mps2"]),
            rotor_positions=tuple((float(x), float(y)) for x, y in values["rotor_positions_m"]),
            rotor_spin=tuple(int(s) for s in values["rotor_spin"]),
            rotor_inertia=float(values["rotor_inertia_kgm2"]),
            kf=float(values["thrust_coeff_N_per_rad2s2"]),
            km=float(values["moment_coeff_Nm_per_rad2s2"]),
            rotor_speed_min=float(values["rotor_speed_min_radps"]),
            rotor_speed_max=float(values["rotor_speed_max_radps"]),
            motor_time_constant=float(values["motor_time_constant_s"]),
            drag_linear=float(values["drag_linear_N_per_mps"]),
            drag_angular=float(values["drag_angular_Nm_per_radps"]),
            frame=data["mixer"],
            mixer=_parse_mixer(data, source),
            source=source,
        )
        if np.linalg.cond(airframe.control_effectiveness) > 1e6:
            raise ConfigError(source, "mixer", data["mixer"],
                              "a mixer that can make roll, pitch and yaw torque independently on "
                              "this rotor geometry (its control effectiveness is singular)")
        return airframe


def as_control_effectiveness(value) -> np.ndarray:
    """A 3x3 control effectiveness [N m per unit normalised torque] from a matrix or a diagonal.

    Accepts :attr:`Airframe.control_effectiveness` (3x3) or per-axis scales (3,), so pure control
    code can take either.
    """
    matrix = np.asarray(value, dtype=float)
    if matrix.shape == (3,):
        matrix = np.diag(matrix)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise ValueError(f"control effectiveness must be 3 scales or a finite 3x3 matrix, "
                         f"got {value!r}")
    return matrix


def _check_airframe_keys(data: dict, source: str) -> None:
    unknown = sorted(set(data) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        raise ConfigError(source, unknown[0], data[unknown[0]],
                          f"one of the airframe keys {sorted({**_REQUIRED_KEYS, **_OPTIONAL_KEYS})}")
    for key, kind in _REQUIRED_KEYS.items():
        if key not in data:
            raise ConfigError(source, key, "<missing>", f"a {kind.__name__} (required)")
        value = data[key]
        if kind is float and not (isinstance(value, (int, float)) and not isinstance(value, bool)):
            raise ConfigError(source, key, value, "a number")
        if kind is float and (not np.isfinite(value) or (value < 0 and key != "gravity_mps2")):
            raise ConfigError(source, key, value, "a finite, non-negative number")
        if kind is list and not isinstance(value, list):
            raise ConfigError(source, key, value, "a list")
        if kind is str and not isinstance(value, str):
            raise ConfigError(source, key, value, "a string")
    _check_vector(data, "inertia_kgm2", 3, source, positive=True)
    if len(data["rotor_positions_m"]) != 4 or any(len(p) != 2 for p in data["rotor_positions_m"]):
        raise ConfigError(source, "rotor_positions_m", data["rotor_positions_m"],
                          "four [x, y] pairs in metres")
    if sorted(data["rotor_spin"]) != [-1, -1, 1, 1]:
        raise ConfigError(source, "rotor_spin", data["rotor_spin"],
                          "two +1 (counter-clockwise) and two -1 (clockwise) entries")
    for key in ("mass_kg", "thrust_coeff_N_per_rad2s2", "moment_coeff_Nm_per_rad2s2",
                "rotor_speed_max_radps", "motor_time_constant_s"):
        if data[key] <= 0:
            raise ConfigError(source, key, data[key], "a positive number")
    if data["rotor_speed_min_radps"] >= data["rotor_speed_max_radps"]:
        raise ConfigError(source, "rotor_speed_min_radps", data["rotor_speed_min_radps"],
                          "less than rotor_speed_max_radps")


def _check_vector(data: dict, key: str, length: int, source: str, positive: bool) -> None:
    value = data[key]
    ok = (len(value) == length and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                       and np.isfinite(v) for v in value))
    if ok and positive:
        ok = all(v > 0 for v in value)
    if not ok:
        raise ConfigError(source, key, value, f"{length} finite{' positive' if positive else ''} numbers")


def _parse_mixer(data: dict, source: str) -> Mixer:
    """The table of the file's ``mixer`` (a frame of :data:`ni_mav.mixer.FRAME_NAMES`): PX4's."""
    name = data["mixer"]
    if name not in FRAME_NAMES:
        raise ConfigError(source, "mixer", name,
                          f"one of {list(FRAME_NAMES)} (the frame the autopilot mixes for: PX4 "
                          "v1.13 'set MIXER', ArduPilot FRAME_TYPE; or 'table' with mixer_table)")
    if name != "table":
        if "mixer_table" in data:
            raise ConfigError(source, "mixer_table", data["mixer_table"],
                              "absent unless mixer = \"table\"")
        return px4_mixer(name)
    rows = data.get("mixer_table")
    ok = (isinstance(rows, list) and len(rows) == 4
          and all(isinstance(row, list) and len(row) == 4 for row in rows)
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                  for row in rows for v in row))
    if not ok:
        raise ConfigError(source, "mixer_table", rows if rows is not None else "<missing>",
                          "four rows [roll, pitch, yaw, thrust] of finite numbers: the motor "
                          "command per unit of each normalised input, in the autopilot's motor order")
    return Mixer("table", np.array(rows, dtype=float))
