"""JSBSim's F450 (shipped in the ``jsbsim`` wheel) behind the same Plant contract.

What drives what
----------------
JSBSim's ``aircraft/F450/FlightControl.xml`` sums its own (disengaged) mixer output and the
external inputs ``fcs/cmd{FR,AL,FL,AR}_ext_nd`` into ``fcs/cmdEsc*_nd``; ``Effectors.xml`` clips
those to [0, 1] and writes ``fcs/throttle-pos-norm[i]``, which the ``DJI_E305`` brushless motor
model turns into a voltage ``V = 14.63 V * throttle``. The rotor speed follows from JSBSim's
motor/propeller torque balance, so an ``ext_nd`` value is an *ESC duty*, not a thrust.

Our motor command ``u`` in [0, 1] is thrust-linearised (:mod:`ni_mav.airframe`): it asks for the
steady thrust ``F_max u``, i.e. the static rotor speed ``w_max sqrt(u)``. :data:`ESC_CURVE_SPEED`
is JSBSim's measured static rotor speed versus ``ext_nd`` (:data:`ESC_CURVE_EXT`); ``u`` is mapped
to ``ext_nd`` by inverse interpolation of it (:func:`motor_command_to_esc`).

Rotor order and spin: JSBSim's engines 0..3 are front-right, aft-left, front-left, aft-right =
PX4 motors 1..4. Their ``<sense>`` is +1, +1, -1, -1; JSBSim's propeller reaction torque is
``-sense * Q`` about the thrust axis (up), i.e. ``+sense * Q`` about body +z (FRD): sense +1 is our
``spin = +1`` (counter-clockwise seen from above, nose-right reaction), matching
``rotor_spin = [1, 1, -1, -1]`` of ``configs/airframes/f450.toml``. The unit test checks the signs.

Calibration procedure (:func:`measure_esc_curve`, run once, the results stored below)
-------------------------------------------------------------------------------------
JSBSim 1.3.3, ``dt`` = 1 ms, vehicle on a "test stand": all four JSBSim integrators
(``simulation/integrator/{rate,position}/{rotational,translational}``) set to 0 (none), so the
airframe stays still at 10 m (zero advance ratio, sea-level air) while the rotors spin. For each
``ext_nd`` in 0, 0.025, ..., 1 (plus four points below 0.025, where the motor's no-load current
makes a dead band up to about 0.004) the rotors run 1.5 s (> 25 motor time constants) and the
steady ``propulsion/engine[0]/propeller-rpm`` is recorded. Linear interpolation of the table
reproduces a fresh measurement at 157 other points within 0.15 rad/s. Results: static
``kf`` = 1.2976e-5 N/(rad/s)^2, ``km`` = 2.5496e-7 N m/(rad/s)^2 (both constant: JSBSim uses
CT(0), CP(0) at J = 0), ``w_max`` = 1100.4 rad/s at ``ext_nd`` = 1, so ``F_max`` = 15.71 N per
rotor. The rotor-speed step response around hover is first-order-like with a 63 % time of
0.052-0.060 s (JSBSim's motor torque limit over the 6.05e-5 kg m^2 rotor inertia), hence
``motor_time_constant_s = 0.054`` in the airframe file.

Known differences from the built-in plant: JSBSim's thrust falls with the axial inflow
(advance ratio), so a climbing rotor or the rising side of a rolling airframe pushes less
(about 7 % less roll rate after a 0.2 s torque pulse); its motor model rounds the rpm error to
whole rpm, so rotors settle anywhere within +-0.5 rpm of equilibrium; its body drag is quadratic
and it has no rotor drag. Its motor torque does accelerate the rotor inertia, so the yaw
reaction to a rotor-speed change matches the built-in plant's ``rotor_reaction`` term.

Frames and units: JSBSim works in ft, lbf, slug and its own local frame; this module converts to
SI, NED (from geodetic latitude/longitude relative to a fixed origin) and FRD body rates
(``velocities/{p,q,r}-rad_sec``, relative to the Earth). The origin latitude is chosen so that
WGS-84 normal gravity equals the airframe's ``g`` (JSBSim's gravity varies with latitude).

Additions made through a generated copy of the aircraft directory (a temporary directory of
symbolic links plus three rewritten files): an ``<external_reactions>`` block with a body-frame
moment and a NED force for the disturbances of :class:`~sitl.vehicle.plant.PlantInput`, and the
model-mismatch factors (``Mass.xml`` mass/inertia, ``DJI_9450.xml`` rotor inertia, which sets
the rotor time constant).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
import weakref
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim
import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion, quaternion_to_euler
from sitl.vehicle.dynamics import check_rig, check_scale
from sitl.vehicle.plant import PlantInput, VehicleState

log = logging.getLogger(__name__)

FT = 0.3048                      #: metres per foot
LBF = 4.4482216152605            #: newtons per pound-force
LBF_FT = LBF * FT                #: N m per lbf ft
SLUG = 14.593902937206364        #: kg per slug
RPM = math.pi / 30.0             #: rad/s per rpm
ENGINES = ("FR", "AL", "FL", "AR")   #: JSBSim engine names = PX4 motors 1..4
GEAR_CG_HEIGHT = 0.1524          #: CG height above the ground when resting on the gear [m] (Gear.xml)
_INTEGRATORS = ("rate/rotational", "rate/translational", "position/rotational", "position/translational")

#: Measured static rotor speed [rad/s] of JSBSim's F450 versus ``fcs/cmd*_ext_nd`` (module notes).
ESC_CURVE_EXT = (0.0, 0.004, 0.008, 0.0125, 0.01875) + tuple(i / 40.0 for i in range(1, 41))
ESC_CURVE_SPEED = (
    0.00, 0.59, 6.46, 13.04, 22.14,
    31.18, 66.90, 101.89, 136.19, 169.86, 202.91, 235.39, 267.32, 298.73, 329.64,
    360.08, 390.07, 419.62, 448.76, 477.51, 505.87, 533.86, 561.50, 588.80, 615.78,
    642.44, 668.79, 694.85, 720.62, 746.11, 771.34, 796.31, 821.03, 845.50, 869.74,
    893.74, 917.53, 941.09, 964.45, 987.59, 1010.54, 1033.29, 1055.85, 1078.23, 1100.42,
)
#: Static thrust coefficient measured on the test stand [N/(rad/s)^2].
JSBSIM_KF = 1.2976e-5
#: Static rotor speed at full ESC command [rad/s].
JSBSIM_MAX_SPEED = ESC_CURVE_SPEED[-1]

_EXTERNAL_REACTIONS = """
  <external_reactions>
    <moment name="nimav_moment" frame="BODY">
      <direction><x>1</x><y>0</y><z>0</z></direction>
    </moment>
    <force name="nimav_force" frame="LOCAL">
      <location unit="M"><x>0</x><y>0</y><z>0</z></location>
      <direction><x>0</x><y>0</y><z>1</z></direction>
    </force>
  </external_reactions>
"""


def motor_command_to_esc(motors) -> np.ndarray:
    """Thrust-linearised motor commands ``u`` in [0, 1] -> JSBSim ``ext_nd`` ESC commands.

    ``u`` asks for the static rotor speed ``JSBSIM_MAX_SPEED * sqrt(u)`` (thrust ``F_max u``);
    :data:`ESC_CURVE_SPEED` is inverted by linear interpolation.
    """
    u = np.clip(np.asarray(motors, dtype=float), 0.0, 1.0)
    return np.interp(JSBSIM_MAX_SPEED * np.sqrt(u), ESC_CURVE_SPEED, ESC_CURVE_EXT)


def esc_to_rotor_speed(ext_nd) -> np.ndarray:
    """JSBSim ``ext_nd`` -> steady static rotor speed [rad/s] (the stored :data:`ESC_CURVE_SPEED`)."""
    return np.interp(np.clip(ext_nd, 0.0, 1.0), ESC_CURVE_EXT, ESC_CURVE_SPEED)


def normal_gravity(latitude: float) -> float:
    """WGS-84 normal gravity at sea level [m/s^2] (Somigliana) at geodetic ``latitude`` [rad]."""
    s2 = math.sin(latitude) ** 2
    return 9.7803253359 * (1.0 + 0.00193185265241 * s2) / math.sqrt(1.0 - 0.00669437999013 * s2)


def latitude_for_gravity(gravity: float) -> float:
    """Geodetic latitude [rad] where :func:`normal_gravity` equals ``gravity`` (clamped to 0..pi/2)."""
    low, high = 0.0, math.pi / 2.0
    if gravity <= normal_gravity(low):
        return low
    if gravity >= normal_gravity(high):
        return high
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if normal_gravity(mid) < gravity else (low, mid)
    return 0.5 * (low + high)


# ------------------------------------------------------------------------------ JSBSim set-up
class _QuietLogger(jsbsim.FGLogger):
    """JSBSim log sink: start-up chatter is dropped, errors go to Python logging at debug level.

    (The F450 model triggers harmless "Failed to tie property" errors from its sensor systems.)
    """

    def __init__(self) -> None:
        super().__init__()
        self._level = 0
        self._parts: list[str] = []

    def set_level(self, level) -> None:
        self._level = int(level)
        self._parts = []

    def file_location(self, filename, line) -> None:
        pass

    def message(self, message) -> None:
        self._parts.append(message)

    def format(self, fmt) -> None:
        pass

    def flush(self) -> None:
        text = "".join(self._parts).strip()
        if text and self._level >= int(jsbsim.LogLevel.ERROR):
            log.debug("JSBSim: %s", text)
        self._parts = []


def build_aircraft_tree(directory: Path, mass_scale: float = 1.0, inertia_scale: float = 1.0,
                        rotor_inertia_scale: float = 1.0) -> tuple[Path, Path, Path]:
    """Write a copy of JSBSim's F450 into ``directory`` (links plus rewritten files).

    Returns ``(aircraft_path, engine_path, systems_path)`` for ``load_model_with_paths``.
    """
    root = Path(jsbsim.get_default_root_dir())
    aircraft = directory / "aircraft" / "F450"
    engine = directory / "engine"
    aircraft.mkdir(parents=True)
    engine.mkdir()
    for source in (root / "aircraft" / "F450").iterdir():
        if source.name not in ("F450.xml", "Mass.xml"):
            os.symlink(source, aircraft / source.name)
    text = (root / "aircraft" / "F450" / "F450.xml").read_text()
    (aircraft / "F450.xml").write_text(text.replace("</fdm_config>", _EXTERNAL_REACTIONS + "</fdm_config>"))
    _scaled_copy(root / "aircraft" / "F450" / "Mass.xml", aircraft / "Mass.xml",
                 {"emptywt": mass_scale, "ixx": inertia_scale, "iyy": inertia_scale, "izz": inertia_scale})
    os.symlink(root / "engine" / "DJI_E305.xml", engine / "DJI_E305.xml")
    _scaled_copy(root / "engine" / "DJI_9450.xml", engine / "DJI_9450.xml", {"ixx": rotor_inertia_scale})
    return directory / "aircraft", engine, root / "systems"


def _scaled_copy(source: Path, target: Path, factors: dict[str, float]) -> None:
    tree = ET.parse(source)
    for tag, factor in factors.items():
        element = tree.getroot().find(tag)
        element.text = repr(float(element.text) * factor)
    tree.write(target)


def new_fdm(physics_dt: float, mass_scale: float = 1.0, inertia_scale: float = 1.0,
            rotor_inertia_scale: float = 1.0):
    """A loaded, quiet ``FGFDMExec`` running our F450 copy; returns ``(fdm, temp_directory)``."""
    jsbsim.set_logger(_QuietLogger())
    directory = Path(tempfile.mkdtemp(prefix="ni-mav-jsbsim-"))
    try:
        paths = build_aircraft_tree(directory, mass_scale, inertia_scale, rotor_inertia_scale)
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        if not fdm.load_model_with_paths("F450", *(str(p) for p in paths)):
            raise RuntimeError("JSBSim could not load the F450 model")
    except Exception:
        shutil.rmtree(directory, ignore_errors=True)
        raise
    fdm.set_dt(physics_dt)
    return fdm, directory


def measure_esc_curve(ext_values=ESC_CURVE_EXT, settle_time: float = 1.5,
                      physics_dt: float = 0.001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Re-run the calibration of :data:`ESC_CURVE_SPEED` (see the module notes).

    Returns
    -------
    ext, speed, thrust : numpy.ndarray
        ESC commands, steady rotor speeds [rad/s] and thrust per rotor [N], on the test stand.
    """
    fdm, directory = new_fdm(physics_dt)
    try:
        fdm["ic/h-agl-ft"] = 10.0 / FT
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        for name in _INTEGRATORS:
            fdm["simulation/integrator/" + name] = 0
        speeds, thrusts = [], []
        for ext in ext_values:
            for name in ENGINES:
                fdm[f"fcs/cmd{name}_ext_nd"] = float(ext)
            for _ in range(int(round(settle_time / physics_dt))):
                fdm.run()
            speeds.append(fdm["propulsion/engine[0]/propeller-rpm"] * RPM)
            thrusts.append(fdm["propulsion/engine[0]/thrust-lbs"] * LBF)
        return np.asarray(ext_values, float), np.array(speeds), np.array(thrusts)
    finally:
        shutil.rmtree(directory, ignore_errors=True)


# ------------------------------------------------------------------------------ the plant
class JsbsimF450:
    """JSBSim's F450 as a :class:`~sitl.vehicle.plant.Plant`.

    JSBSim keeps its own state, so :meth:`step` advances the one simulation this instance owns.
    Stepping from the state the previous call returned is cheap; stepping from any other state
    re-seats JSBSim there first (initial conditions, rotors spun up to the state's speeds on the
    test stand), which costs a few milliseconds.

    Parameters
    ----------
    airframe : Airframe
        The nominal airframe (checked against JSBSim's F450 and used for its gravity).
    rig : {"free", "gimbal"}
        Free flight, or the attitude test stand (JSBSim's translational integrators off).
    physics_rate_hz : float
        JSBSim's integration rate [Hz]; :meth:`step` runs ``dt * rate`` JSBSim frames.
    inertia_scale, mass_scale, motor_lag_scale : float
        Model-mismatch factors (written into the generated aircraft files; ``motor_lag_scale``
        scales the rotor inertia, which sets JSBSim's rotor time constant and also its rotor
        gyroscopic and spin-up torques).
    wind_ned : array_like, shape (3,)
        Steady wind [m/s], NED.
    crash_speed : float
        Vertical impact speed [m/s] above which touching the ground is a crash.
    """

    name = "jsbsim"

    def __init__(self, airframe: Airframe, rig: str = "free", physics_rate_hz: float = 1000.0,
                 inertia_scale: float = 1.0, mass_scale: float = 1.0, motor_lag_scale: float = 1.0,
                 wind_ned=(0.0, 0.0, 0.0), crash_speed: float = 3.0) -> None:
        self.airframe = airframe
        self.rig = check_rig(rig)
        if not physics_rate_hz > 0:
            raise ValueError("physics_rate_hz must be positive")
        self.physics_dt = 1.0 / float(physics_rate_hz)
        self.mass_scale = check_scale("mass_scale", mass_scale)
        self.inertia_scale = check_scale("inertia_scale", inertia_scale)
        self.motor_lag_scale = check_scale("motor_lag_scale", motor_lag_scale)
        self.wind_ned = np.asarray(wind_ned, dtype=float).reshape(3)
        self.crash_speed = float(crash_speed)
        self._check_airframe()
        self.origin_latitude = latitude_for_gravity(airframe.gravity)
        self.fdm = None
        self._finalizer = None
        self._last: VehicleState | None = None
        self._load()

    def _load(self) -> None:
        """(Re)create JSBSim with the current model-mismatch factors."""
        self.close()
        self.fdm, directory = new_fdm(self.physics_dt, self.mass_scale, self.inertia_scale,
                                      self.motor_lag_scale)
        self._finalizer = weakref.finalize(self, shutil.rmtree, directory, True)
        self._dt = self.physics_dt
        self._nodes = _PropertyNodes(self.fdm)
        self._integrators = {name: self.fdm["simulation/integrator/" + name] for name in _INTEGRATORS}
        self.mass = self.fdm["inertia/mass-slugs"] * SLUG
        self._esc = np.full(4, -1.0)
        self._disturbance = (np.zeros(3), np.zeros(3))

    def close(self) -> None:
        """Drop JSBSim and delete the generated aircraft directory."""
        self.fdm = None
        if self._finalizer is not None:
            self._finalizer()

    def set_model_scales(self, mass_scale: float | None = None, inertia_scale: float | None = None,
                         motor_lag_scale: float | None = None) -> None:
        """Change the model-mismatch factors at run time (``None`` keeps a factor).

        JSBSim reads mass, inertia and rotor inertia from its XML files only, so this rebuilds
        the simulation (about 10 ms) and re-seats it in the last returned state: the next
        :meth:`step` from that state continues the flight with the new factors.
        """
        new = (self.mass_scale if mass_scale is None else check_scale("mass_scale", mass_scale),
               self.inertia_scale if inertia_scale is None else check_scale("inertia_scale", inertia_scale),
               self.motor_lag_scale if motor_lag_scale is None else check_scale("motor_lag_scale",
                                                                                 motor_lag_scale))
        if new == (self.mass_scale, self.inertia_scale, self.motor_lag_scale):
            return
        self.mass_scale, self.inertia_scale, self.motor_lag_scale = new
        last = self._last
        self._load()
        if last is not None:
            self._seat(last)
            self._last = last

    def _check_airframe(self) -> None:
        f_max = JSBSIM_KF * JSBSIM_MAX_SPEED**2
        if abs(self.airframe.max_rotor_thrust / f_max - 1.0) > 0.02:
            log.warning("airframe %s: max rotor thrust %.2f N differs from JSBSim's F450 (%.2f N); "
                        "the controller's model and the plant disagree", self.airframe.name,
                        self.airframe.max_rotor_thrust, f_max)

    # ------------------------------------------------------------------ Plant protocol
    def hover_command(self) -> np.ndarray:
        """Motor commands (4,) whose static thrust carries this plant's weight."""
        u = self.mass * self.airframe.gravity / (4.0 * JSBSIM_KF * JSBSIM_MAX_SPEED**2)
        return np.full(4, min(1.0, u))

    def initial_state(self, altitude: float = 10.0, euler=(0.0, 0.0, 0.0),
                      on_ground: bool = False) -> VehicleState:
        """Reset JSBSim: hovering at ``altitude`` [m] with rotors at hover speed, or on the ground."""
        if on_ground and self.rig == "free":
            state = VehicleState(time=0.0, position=np.zeros(3), velocity=np.zeros(3),
                                 quaternion=euler_to_quaternion((0.0, 0.0, float(euler[2]))),
                                 angular_velocity=np.zeros(3), rotor_speeds=np.zeros(4), landed=True)
        else:
            speed = esc_to_rotor_speed(motor_command_to_esc(self.hover_command()))
            state = VehicleState(time=0.0, position=np.array([0.0, 0.0, -float(altitude)]),
                                 velocity=np.zeros(3), quaternion=euler_to_quaternion(euler),
                                 angular_velocity=np.zeros(3), rotor_speeds=speed)
        return self._seat(state)

    def step(self, state: VehicleState, command: PlantInput, dt: float) -> VehicleState:
        """Advance JSBSim by ``dt`` [s] (whole JSBSim frames of at most ``1/physics_rate_hz``)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, not {dt!r}")
        if state is not self._last:
            log.debug("JSBSim re-seated at t = %.4f s", state.time)
            self._seat(state)
        frames = max(1, math.ceil(dt / self.physics_dt - 1e-9))
        self._set_dt(dt / frames)
        self._command(command)
        was_on_ground = self._on_ground()
        for _ in range(frames):
            self.fdm.run()
        self._last = self._read(state.time + dt, state, was_on_ground)
        return self._last

    # ------------------------------------------------------------------ internals
    def _set_dt(self, dt: float) -> None:
        if abs(dt - self._dt) > 1e-12:
            self.fdm.set_dt(dt)
            self._dt = dt

    def _command(self, command: PlantInput) -> None:
        esc = motor_command_to_esc(command.motors)
        if not np.array_equal(esc, self._esc):
            for name, value in zip(ENGINES, esc):
                self._nodes.set(f"fcs/cmd{name}_ext_nd", float(value))
            self._esc = esc
        torque = np.asarray(command.torque_disturbance, float)
        force = np.asarray(command.force_disturbance, float)
        if not (np.array_equal(torque, self._disturbance[0]) and np.array_equal(force, self._disturbance[1])):
            self._set_vector("external_reactions/nimav_moment", ("l", "m", "n"), "magnitude-lbsft",
                             torque / LBF_FT)
            self._set_vector("external_reactions/nimav_force", ("x", "y", "z"), "magnitude", force / LBF)
            self._disturbance = (torque.copy(), force.copy())

    def _set_vector(self, base: str, axes, magnitude_name: str, vector: np.ndarray) -> None:
        magnitude = float(np.linalg.norm(vector))
        direction = vector / magnitude if magnitude > 0 else np.array([0.0, 0.0, 1.0])
        for axis, value in zip(axes, direction):
            self._nodes.set(f"{base}/{axis}", float(value))
        self._nodes.set(f"{base}/{magnitude_name}", magnitude)

    def _seat(self, state: VehicleState) -> VehicleState:
        """Put JSBSim into ``state`` (rotors spun up to its speeds on the held test stand)."""
        fdm = self.fdm
        self._set_dt(self.physics_dt)
        roll, pitch, yaw = quaternion_to_euler(state.quaternion)
        lat, lon = self._geodetic(state.position)
        height = max(0.0, -float(state.position[2])) + GEAR_CG_HEIGHT
        for key, value in (("ic/lat-geod-rad", lat), ("ic/long-gc-rad", lon), ("ic/h-agl-ft", height / FT),
                           ("ic/phi-rad", roll), ("ic/theta-rad", pitch), ("ic/psi-true-rad", yaw),
                           ("ic/vn-fps", state.velocity[0] / FT), ("ic/ve-fps", state.velocity[1] / FT),
                           ("ic/vd-fps", state.velocity[2] / FT),
                           ("ic/p-rad_sec", state.angular_velocity[0]),
                           ("ic/q-rad_sec", state.angular_velocity[1]),
                           ("ic/r-rad_sec", state.angular_velocity[2])):
            fdm[key] = float(value)
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        self._spin_up(np.asarray(state.rotor_speeds, float))
        fdm.run_ic()
        for axis, value in zip(("north", "east", "down"), self.wind_ned):   # run_ic resets the wind
            fdm[f"atmosphere/wind-{axis}-fps"] = float(value) / FT
        self._apply_rig()
        self._disturbance = (np.full(3, np.nan), np.full(3, np.nan))
        self._seated_position = np.asarray(state.position, float).copy()
        self._last = self._read(state.time, state, was_on_ground=state.landed)
        self._last = self._last.evolve(landed=state.landed or self._last.landed, crashed=state.crashed)
        return self._last

    def _spin_up(self, speeds: np.ndarray, duration: float = 0.8) -> None:
        """Run the rotors to ``speeds`` [rad/s] with every integrator off (airframe held)."""
        fdm = self.fdm
        for name in _INTEGRATORS:
            fdm["simulation/integrator/" + name] = 0
        esc = np.interp(np.clip(speeds, 0.0, JSBSIM_MAX_SPEED), ESC_CURVE_SPEED, ESC_CURVE_EXT)
        for name, value in zip(ENGINES, esc):
            fdm[f"fcs/cmd{name}_ext_nd"] = float(value)
        self._esc = np.full(4, -1.0)
        for _ in range(int(round(duration / self.physics_dt))):
            fdm.run()
        for name, value in self._integrators.items():
            fdm["simulation/integrator/" + name] = value

    def _apply_rig(self) -> None:
        # Gimbal: JSBSim's translational integrators off hold the *inertial* position and
        # velocity; the Earth (JSBSim models its rotation) then turns away underneath, so the
        # reported position is the seated one, not JSBSim's drifting geodetic location.
        if self.rig == "gimbal":
            self.fdm["simulation/integrator/rate/translational"] = 0
            self.fdm["simulation/integrator/position/translational"] = 0

    def _geodetic(self, position) -> tuple[float, float]:
        lat0 = self.origin_latitude
        north_radius, east_radius = _earth_radii(lat0)
        return (lat0 + float(position[0]) / north_radius,
                float(position[1]) / (east_radius * math.cos(lat0)))

    def _on_ground(self) -> bool:
        return any(self._nodes.get(f"gear/unit[{i}]/WOW") > 0.5 for i in range(3))

    def _read(self, time: float, before: VehicleState, was_on_ground: bool) -> VehicleState:
        get = self._nodes.get
        north_radius, east_radius = _earth_radii(self.origin_latitude)
        north = (get("position/lat-geod-rad") - self.origin_latitude) * north_radius
        east = get("position/long-gc-rad") * east_radius * math.cos(self.origin_latitude)
        down = GEAR_CG_HEIGHT - get("position/h-agl-ft") * FT
        velocity = np.array([get("velocities/v-north-fps"), get("velocities/v-east-fps"),
                             get("velocities/v-down-fps")]) * FT
        euler = (get("attitude/phi-rad"), get("attitude/theta-rad"), get("attitude/psi-rad"))
        omega = np.array([get("velocities/p-rad_sec"), get("velocities/q-rad_sec"),
                          get("velocities/r-rad_sec")])
        rotors = np.array([get(f"propulsion/engine[{i}]/propeller-rpm") for i in range(4)]) * RPM
        if self.rig == "gimbal":
            return VehicleState(time=time, position=self._seated_position.copy(), velocity=np.zeros(3),
                                quaternion=euler_to_quaternion(euler), angular_velocity=omega,
                                rotor_speeds=rotors)
        on_ground = self._on_ground()
        crashed = before.crashed or (on_ground and not was_on_ground and velocity[2] > self.crash_speed)
        thrust = sum(get(f"propulsion/engine[{i}]/thrust-lbs") for i in range(4)) * LBF
        landed = on_ground and thrust < self.mass * self.airframe.gravity
        return VehicleState(time=time, position=np.array([north, east, down]), velocity=velocity,
                            quaternion=euler_to_quaternion(euler), angular_velocity=omega,
                            rotor_speeds=rotors, landed=bool(landed), crashed=bool(crashed))


class _PropertyNodes:
    """Cached JSBSim property nodes (much faster than looking a name up on every access)."""

    def __init__(self, fdm) -> None:
        self._manager = fdm.get_property_manager()
        self._nodes: dict[str, object] = {}

    def _node(self, name: str):
        node = self._nodes.get(name)
        if node is None:
            node = self._manager.get_node(name, False)
            if node is None:
                raise KeyError(f"JSBSim has no property {name!r}")
            self._nodes[name] = node
        return node

    def get(self, name: str) -> float:
        return self._node(name).get_double_value()

    def set(self, name: str, value: float) -> None:
        self._node(name).set_double_value(value)


def _earth_radii(latitude: float) -> tuple[float, float]:
    """WGS-84 meridian and prime-vertical radii [m] at geodetic ``latitude`` [rad]."""
    a, e2 = 6378137.0, 0.00669437999013
    s2 = math.sin(latitude) ** 2
    return a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5, a / math.sqrt(1.0 - e2 * s2)
