"""The autopilot's mixer: what one unit of normalised roll, pitch, yaw and thrust does to each motor.

A normalised command (``controls[0..3]`` of ``SET_ACTUATOR_CONTROL_TARGET``, or the output of an
autopilot's rate controller) is turned into motor commands by a *table* ``M`` (4 rotors x 4
columns: roll, pitch, yaw, thrust): ``u_i = M[i] @ [roll, pitch, yaw, thrust]``, each ``u_i`` a
thrust-linearised motor command in [0, 1]. The table is the autopilot's, not a property of the
physics, and it differs between autopilots and airframe configurations:

* **PX4 v1.13 and older** (``quad_x``, ``quad_w``, ``quad_plus``): the tables PX4 generates at
  build time from its geometry files (``src/lib/mixer/MultirotorMixer/geometries/*.toml``) with
  ``px_generate_mixers.py --normalize``: the pseudo-inverse of the geometry's torque/thrust matrix,
  roll and pitch columns scaled by ``max(|col_roll|, |col_pitch|) / sqrt(n / 2)``, yaw by its
  largest entry. quad_x gives ±0.707 roll/pitch and ±1 yaw per rotor.
* **PX4 v1.14 and newer**: the control allocator computes the same pseudo-inverse at run time from
  the vehicle's ``CA_ROTORn_PX/PY/KM`` parameters and normalises it in
  ``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`` (``sqrt(|col|^2 / (k/2))``
  with ``k`` the rotors that act on the axis).
* **ArduPilot** (``quad_x`` = ``FRAME_TYPE`` 1, ``quad_plus`` = 0): ``AP_MotorsMatrix::add_motor``
  gives each motor ``cos(angle + 90°)`` roll and ``cos(angle)`` pitch factors and ±1 yaw, then
  ``normalise_rpy_factors`` scales each axis so its largest factor is 0.5.

The airframe file names the *frame* (``mixer = "quad_x"``); each autopilot realises it with its own
table (:meth:`ni_mav.airframe.Airframe.for_autopilot`), so one unit differs between them: on a
square X, PX4's unit is 1.41x (roll, pitch) and 2x (yaw) ArduPilot's.

The body torque a unit command makes then follows from the physical geometry of the airframe
(see :attr:`ni_mav.airframe.Airframe.control_effectiveness`). Writing the generator here (a
pseudo-inverse and two column scalings) is the only way to get PX4's tables without PX4's build.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: PX4's geometry files (v1.13 ``src/lib/mixer/MultirotorMixer/geometries``): rotor (x, y) [m, FRD],
#: spin (+1 CCW), and the yaw moment coefficient ``Cm``. Rotor order is PX4's output order.
PX4_GEOMETRIES = {
    # quad_x.toml
    "quad_x": ([(0.707107, 0.707107), (-0.707107, -0.707107), (0.707107, -0.707107),
                (-0.707107, 0.707107)], (1, 1, -1, -1), 0.05),
    # quad_wide.toml (mixer file quad_w.main.mix, key "4w"): SK450 Deadcat geometry, CG moved aft
    "quad_w": ([(0.1515, 0.245), (-0.1515, -0.1875), (0.1515, -0.245), (-0.1515, 0.1875)],
               (1, 1, -1, -1), 0.05),
    # quad_plus.toml: right, left, front, rear
    "quad_plus": ([(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)], (1, 1, -1, -1), 0.05),
}

#: ArduPilot ``AP_MotorsMatrix::setup_quad_matrix``: motor angle [deg] from the nose and yaw factor
#: (+1 ``AP_MOTORS_MATRIX_YAW_FACTOR_CCW``), in ArduPilot's motor order MOT_1..MOT_4 (the same
#: physical order as PX4's: front-right, rear-left, front-left, rear-right; or right, left, front,
#: rear on a + frame).
ARDUPILOT_FRAMES = {
    "quad_plus": ((90.0, -90.0, 0.0, 180.0), (1, 1, -1, -1)),   # FRAME_TYPE 0
    "quad_x": ((45.0, -135.0, -45.0, 135.0), (1, 1, -1, -1)),   # FRAME_TYPE 1
}

#: ArduPilot ``FRAME_CLASS`` 1 (quad): ``FRAME_TYPE`` -> frame name.
ARDUPILOT_FRAME_TYPES = {0: "quad_plus", 1: "quad_x"}

#: PX4 v1.13 ``SYS_AUTOSTART`` -> the mixer its airframe script loads (``set MIXER ...``).
PX4_AUTOSTART_FRAMES = {
    4001: "quad_x",      # Generic Quadcopter
    4011: "quad_x",      # DJI F450
    5001: "quad_plus",   # Generic Quadcopter +
    10015: "quad_w",     # TBS Discovery
    10016: "quad_w",     # 3DR Iris Quadrotor SITL (jMAVSim's default)
}

#: The airframe file's ``mixer`` values: a frame each autopilot realises with its own table, or
#: ``table`` (given explicitly, used as is on every autopilot).
FRAME_NAMES = tuple(PX4_GEOMETRIES) + ("table",)


@dataclass(frozen=True)
class Mixer:
    """A normalised mixing table and the desaturation that applies it.

    Parameters
    ----------
    name : str
        Where the table comes from, for messages: ``px4 quad_x``, ``ardupilot quad_plus``,
        ``px4 allocator (CA_ROTORn_*)``, ``table``.
    table : numpy.ndarray, shape (4, 4)
        Motor command per unit of (roll, pitch, yaw, thrust), rows in the autopilot's motor order.
    """

    name: str
    table: np.ndarray

    def __post_init__(self) -> None:
        table = np.array(self.table, dtype=float)
        table.flags.writeable = False
        object.__setattr__(self, "table", table)

    def __eq__(self, other) -> bool:
        return (isinstance(other, Mixer) and self.name == other.name
                and np.array_equal(self.table, other.table))

    def __hash__(self) -> int:
        return hash((self.name, self.table.tobytes()))

    def agrees_with(self, other: "Mixer", tolerance: float = 0.02) -> bool:
        """Whether two tables make the same motor commands within ``tolerance`` per entry."""
        return bool(np.all(np.abs(self.table - other.table) <= tolerance))

    def motor_commands(self, controls) -> np.ndarray:
        """Normalised (roll, pitch, yaw, thrust) -> motor commands in [0, 1], desaturated.

        Roll and pitch keep priority, as in PX4's airmode-free mixer: the roll/pitch differential
        is scaled down only if it alone exceeds the motor range, the collective is shifted to make
        room for it, and yaw gets whatever headroom is left.
        """
        controls = np.asarray(controls, dtype=float)
        roll_pitch = self.table[:, 0:2] @ controls[0:2]
        yaw = self.table[:, 2] * controls[2]
        spread = roll_pitch.max() - roll_pitch.min()
        if spread > 1.0:
            roll_pitch = roll_pitch / spread
        base = _shift_into_range(self.table[:, 3] * controls[3] + roll_pitch, 0.0, 1.0)
        return np.clip(base + yaw * _headroom_scale(base, yaw, 0.0, 1.0), 0.0, 1.0)


def px4_mixer(frame: str) -> Mixer:
    """PX4 v1.13's generated table of a geometry (``quad_x``, ``quad_w``, ``quad_plus``)."""
    positions, spins, cm = PX4_GEOMETRIES[frame]
    return Mixer(f"px4 {frame}", px4_normalised_table(positions, np.asarray(spins) * cm,
                                                      count_active_rotors=False))


def ardupilot_mixer(frame: str) -> Mixer:
    """ArduPilot's motor factors of a quad frame (``quad_x``, ``quad_plus``); KeyError otherwise."""
    return Mixer(f"ardupilot {frame}", ardupilot_table(*ARDUPILOT_FRAMES[frame]))


def px4_allocator_mixer(positions, moment_coefficients) -> Mixer:
    """PX4 v1.14+'s control-allocator table from ``CA_ROTORn_PX/PY`` [m] and ``CA_ROTORn_KM`` [m]."""
    return Mixer("px4 allocator (CA_ROTORn_*)",
                 px4_normalised_table(positions, moment_coefficients, count_active_rotors=True))


def px4_normalised_table(positions, moment_coefficients, count_active_rotors: bool) -> np.ndarray:
    """PX4's normalised mix of a planar quad: pseudo-inverse of its wrench matrix, columns scaled.

    Parameters
    ----------
    positions : array_like, shape (4, 2)
        Rotor (x, y) [m], FRD.
    moment_coefficients : array_like, shape (4,)
        Yaw moment per unit thrust [m], signed (+ for CCW): PX4 ``Cm`` x direction, or
        ``CA_ROTORn_KM``.
    count_active_rotors : bool
        ``False``: v1.13's ``px_generate_mixers.py`` (roll/pitch scale over all ``n`` rotors);
        ``True``: v1.14+'s allocator (over the rotors that act on the axis).

    Returns
    -------
    numpy.ndarray, shape (4, 4)
        Columns roll, pitch, yaw, thrust (thrust positive up).
    """
    positions = np.asarray(positions, dtype=float)
    km = np.asarray(moment_coefficients, dtype=float)
    wrench = np.vstack([-positions[:, 1], positions[:, 0], km,       # torque about x, y, z
                        np.zeros(4), np.zeros(4), -np.ones(4)])      # force along x, y, z (FRD)
    mix = np.linalg.pinv(wrench)
    scale = np.ones(6)
    roll_pitch_norms = []
    for axis in (0, 1):
        active = np.count_nonzero(np.abs(mix[:, axis]) > 1e-3) if count_active_rotors else len(mix)
        roll_pitch_norms.append(np.linalg.norm(mix[:, axis]) / np.sqrt(max(active, 1) / 2.0))
    scale[0] = scale[1] = max(roll_pitch_norms)
    scale[2] = np.abs(mix[:, 2]).max()
    scale[5] = -mix[:, 5].sum() / np.count_nonzero(mix[:, 5])
    scale[np.abs(scale) < 1e-3] = 1.0
    normalised = mix / scale
    normalised[np.abs(normalised) < 1e-6] = 0.0
    return np.column_stack([normalised[:, 0], normalised[:, 1], normalised[:, 2],
                            -normalised[:, 5]])


def ardupilot_table(angles_deg, yaw_factors) -> np.ndarray:
    """ArduPilot's ``add_motor`` + ``normalise_rpy_factors`` for a quad (thrust factor 1)."""
    angles = np.radians(np.asarray(angles_deg, dtype=float))
    factors = np.column_stack([np.cos(angles + np.pi / 2), np.cos(angles),
                               np.asarray(yaw_factors, dtype=float)])
    factors[np.abs(factors) < 1e-9] = 0.0
    factors = 0.5 * factors / np.abs(factors).max(axis=0)
    return np.column_stack([factors, np.ones(4)])


def _shift_into_range(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """Shift all values by one common offset so that they fit in [low, high] where possible."""
    if values.max() > high:
        values = values - (values.max() - high)
    if values.min() < low:
        values = values + (low - values.min())
    return np.clip(values, low, high)


def _headroom_scale(base: np.ndarray, delta: np.ndarray, low: float, high: float) -> float:
    """Largest ``k`` in [0, 1] such that ``base + k delta`` stays in [low, high]."""
    scale = 1.0
    for b, d in zip(base, delta):
        if d > 0:
            scale = min(scale, (high - b) / d)
        elif d < 0:
            scale = min(scale, (low - b) / d)
    return max(0.0, scale)
