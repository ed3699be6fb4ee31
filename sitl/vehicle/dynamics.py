"""The built-in plant: a 6-DOF rigid-body quadrotor with rotor dynamics (pure ``step``).

Model (world NED, body FRD, SI)
-------------------------------
State: position ``p`` and velocity ``v`` (NED), attitude quaternion ``q = [w, x, y, z]`` (body to
world), body rates ``omega = (p, q, r)`` and the four rotor speeds ``w_i`` (PX4 quad-X order).

* Rotor ``i`` (at ``(x_i, y_i)``, spin ``s_i`` = +1 counter-clockwise seen from above) produces
  thrust ``f_i = kf w_i^2`` along body ``-z`` and the aerodynamic drag moment
  ``s_i km w_i^2`` about body ``+z`` (a CCW rotor yaws the airframe nose-right).
* Motor lag: ``w_i' = (w_cmd_i - w_i) / tau_m`` with ``w_cmd = Airframe.motor_commands_to_speeds(u)``
  (thrust-linearised ESC: the steady thrust is ``f_max u``).
* Rotor angular momentum. A CCW rotor's spin vector points up (body ``-z``), so the rotors carry
  ``h_r = -J_r Omega_s e_z`` with ``Omega_s = sum_i s_i w_i``. Euler's law for airframe plus
  rotors, ``d/dt (I omega + h_r) + omega x (I omega + h_r) = tau_ext``, gives

  ``I omega' = tau_thrust + tau_drag_rotors - omega x I omega + J_r Omega_s (omega x e_z)
  + J_r Omega_s' e_z + tau_dist - D_w omega``

  where ``J_r Omega_s (omega x e_z) = J_r Omega_s (q, -p, 0)`` is the rotor gyroscopic torque
  (``-omega x h_r``) and ``J_r Omega_s' e_z`` the reaction of the motors accelerating their rotors
  (``-h_r'``). JSBSim's F450 has it too (its motor torque accelerates the rotor inertia, and the
  yaw responses agree to 0.2 %); PX4 SIH and the paper's model omit it, ``rotor_reaction=False``
  does the same here. Compare the paper's model (Section 3.3, eq. ``state_space``), whose
  ``-J_r theta' g(u)`` / ``+J_r phi' g(u)`` terms are this gyroscopic torque with
  ``g(u) = -Omega_s`` (see :mod:`sitl.vehicle.paper_model`).
* Translation: ``m v' = -R e_z sum f_i + m g e_z - D_v (v - v_wind) + F_dist``.
* Ground plane at ``z = 0`` (free rig only): no penetration; an impact faster than
  ``crash_speed`` latches ``crashed``; on the ground the vehicle rests level (yaw kept), friction
  holds its horizontal position and heading, velocity and rates are zero, and it is ``landed``
  while the rotors' thrust is below its weight (more thrust lifts it off).
* ``rig="gimbal"``: the 3-DOF test stand: position and velocity are locked, attitude is free, no
  ground contact.

Integration is a fixed-step classical RK4 (hand-written: it is 20 lines, a fixed step is what a
lockstep simulator needs, and calling ``scipy.integrate.solve_ivp`` for every 1 ms step is about
ten times slower: 470 us against 55 us per step on the same derivative, measured on a loaded
2-core machine). The derivative is written with Python floats, unrolled over the rotors: for a
17-element state numpy's per-call overhead would dominate.
"""

from __future__ import annotations

import math

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion, quaternion_to_euler
from sitl.vehicle.plant import PlantInput, VehicleState

RIGS = ("free", "gimbal")
DEFAULT_PHYSICS_RATE_HZ = 1000.0


def check_rig(rig: str) -> str:
    """Validate a rig name (``"free"`` or ``"gimbal"``)."""
    if rig not in RIGS:
        raise ValueError(f"rig must be one of {RIGS}, not {rig!r}")
    return rig


def check_scale(name: str, value: float) -> float:
    """Validate a positive, finite model-mismatch factor."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite factor, not {value!r}")
    return value


def apply_model_scales(plant, mass_scale=None, inertia_scale=None, motor_lag_scale=None) -> None:
    """Set a plant's model-mismatch factors (``None`` keeps one) and its scaled mass [kg],
    inertia [kg m^2] and motor time constant [s], from ``plant.airframe``."""
    if mass_scale is not None:
        plant.mass_scale = check_scale("mass_scale", mass_scale)
    if inertia_scale is not None:
        plant.inertia_scale = check_scale("inertia_scale", inertia_scale)
    if motor_lag_scale is not None:
        plant.motor_lag_scale = check_scale("motor_lag_scale", motor_lag_scale)
    airframe = plant.airframe
    plant.mass = airframe.mass * plant.mass_scale
    plant.inertia = tuple(i * plant.inertia_scale for i in airframe.inertia)
    plant.motor_time_constant = airframe.motor_time_constant * plant.motor_lag_scale


def level_quaternion(quaternion) -> np.ndarray:
    """The attitude with roll and pitch zeroed and yaw kept (how a vehicle rests on flat ground)."""
    yaw = quaternion_to_euler(quaternion)[2]
    return euler_to_quaternion((0.0, 0.0, yaw))


class RigidBodyQuadrotor:
    """6-DOF quadrotor rigid body with first-order rotor dynamics (see the module notes).

    Parameters
    ----------
    airframe : Airframe
        Geometry, mass, inertia, rotor model.
    rig : {"free", "gimbal"}
        Free flight, or the 3-DOF attitude test stand (translation locked).
    inertia_scale, mass_scale, motor_lag_scale : float
        Model-mismatch factors applied to the airframe's inertia, mass and motor time constant.
    wind_ned : array_like, shape (3,)
        Steady wind [m/s], NED; drag acts on the air-relative velocity.
    crash_speed : float
        Vertical impact speed [m/s] above which a ground contact counts as a crash.
    physics_substeps : int
        RK4 steps per :meth:`step` call (each of ``dt / physics_substeps``); 1 by default, so one
        call is exactly one RK4 step of size ``dt``.
    rotor_reaction : bool
        Include the reaction torque of accelerating rotors (``J_r Omega_s'`` about z).
    """

    name = "builtin"

    def __init__(self, airframe: Airframe, rig: str = "free", inertia_scale: float = 1.0,
                 mass_scale: float = 1.0, motor_lag_scale: float = 1.0, wind_ned=(0.0, 0.0, 0.0),
                 crash_speed: float = 3.0, physics_substeps: int = 1,
                 rotor_reaction: bool = True) -> None:
        self.airframe = airframe
        self.rig = check_rig(rig)
        self.wind_ned = tuple(float(v) for v in wind_ned)
        if len(self.wind_ned) != 3:
            raise ValueError("wind_ned must have 3 components [m/s]")
        if crash_speed <= 0:
            raise ValueError("crash_speed must be positive [m/s]")
        self.crash_speed = float(crash_speed)
        if int(physics_substeps) < 1:
            raise ValueError("physics_substeps must be >= 1")
        self.physics_substeps = int(physics_substeps)
        self.rotor_reaction = bool(rotor_reaction)
        self._rotor_x = tuple(float(x) for x, _ in airframe.rotor_positions)
        self._rotor_y = tuple(float(y) for _, y in airframe.rotor_positions)
        self._spin = tuple(float(s) for s in airframe.rotor_spin)
        self.set_model_scales(mass_scale=mass_scale, inertia_scale=inertia_scale,
                              motor_lag_scale=motor_lag_scale)

    # ------------------------------------------------------------------ parameters
    def set_model_scales(self, mass_scale: float | None = None, inertia_scale: float | None = None,
                         motor_lag_scale: float | None = None) -> None:
        """Change the model-mismatch factors (e.g. a mid-flight fault); ``None`` keeps a factor."""
        apply_model_scales(self, mass_scale, inertia_scale, motor_lag_scale)

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed [rad/s] at which four rotors carry this plant's (scaled) weight."""
        return math.sqrt(self.mass * self.airframe.gravity / (4.0 * self.airframe.kf))

    def hover_command(self) -> np.ndarray:
        """Motor commands (4,) in [0, 1] that hold this plant in hover (its true, scaled mass)."""
        u = self.mass * self.airframe.gravity / (4.0 * self.airframe.max_rotor_thrust)
        return np.full(4, min(1.0, u))

    # ------------------------------------------------------------------ Plant protocol
    def initial_state(self, altitude: float = 10.0, euler=(0.0, 0.0, 0.0),
                      on_ground: bool = False) -> VehicleState:
        """At rest: hovering at ``altitude`` [m] with rotors at hover speed, or on the ground.

        On the ground the rotors are stopped and the attitude is level (``euler`` gives the yaw).
        """
        if on_ground and self.rig == "free":
            quaternion = euler_to_quaternion((0.0, 0.0, float(euler[2])))
            return VehicleState(time=0.0, position=np.zeros(3), velocity=np.zeros(3),
                                quaternion=quaternion, angular_velocity=np.zeros(3),
                                rotor_speeds=np.zeros(4), landed=True)
        return self.hover_state(altitude=altitude, euler=euler)

    def hover_state(self, altitude: float = 10.0, euler=(0.0, 0.0, 0.0)) -> VehicleState:
        """Airborne at ``altitude`` [m], at rest, attitude ``euler`` [rad], rotors at hover speed."""
        speed = min(self.hover_rotor_speed, self.airframe.rotor_speed_max)
        return VehicleState(time=0.0, position=np.array([0.0, 0.0, -float(altitude)]),
                            velocity=np.zeros(3), quaternion=euler_to_quaternion(euler),
                            angular_velocity=np.zeros(3), rotor_speeds=np.full(4, speed))

    def step(self, state: VehicleState, command: PlantInput, dt: float) -> VehicleState:
        """Advance ``dt`` [s] with ``command`` held: ``physics_substeps`` RK4 steps, then contact."""
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, not {dt!r}")
        y = _pack(state)
        inputs = (self._speed_setpoints(command.motors),
                  tuple(float(v) for v in command.torque_disturbance),
                  tuple(float(v) for v in command.force_disturbance))
        h = dt / self.physics_substeps
        for _ in range(self.physics_substeps):
            y = self._rk4(y, inputs, h)
            _normalise_quaternion(y)
            _clip_rotor_speeds(y, self.airframe.rotor_speed_min, self.airframe.rotor_speed_max)
        return self._finish(state, y, dt)

    # ------------------------------------------------------------------ internals
    def _speed_setpoints(self, motors) -> tuple[float, ...]:
        af = self.airframe
        speeds = []
        for u in motors:
            u = min(1.0, max(0.0, float(u)))
            speeds.append(min(af.rotor_speed_max, max(af.rotor_speed_min, af.rotor_speed_max * math.sqrt(u))))
        if len(speeds) != 4:
            raise ValueError(f"expected 4 motor commands, got {len(speeds)}")
        return tuple(speeds)

    def _rk4(self, y: list, inputs, h: float) -> list:
        f = self._derivative
        k1 = f(y, inputs)
        k2 = f([a + 0.5 * h * b for a, b in zip(y, k1)], inputs)
        k3 = f([a + 0.5 * h * b for a, b in zip(y, k2)], inputs)
        k4 = f([a + h * b for a, b in zip(y, k3)], inputs)
        h6 = h / 6.0
        return [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]

    def _derivative(self, y: list, inputs) -> list:
        """d/dt of the packed state (see :func:`_pack`) under constant inputs.

        Unrolled over the four rotors on purpose: this is the simulator's innermost loop.
        """
        (_, _, _, vn, ve, vd, qw, qx, qy, qz, p, q, r, w1, w2, w3, w4) = y
        (c1, c2, c3, c4), tau_d, force_d = inputs
        af = self.airframe
        inv_tau = 1.0 / self.motor_time_constant
        wd1, wd2 = (c1 - w1) * inv_tau, (c2 - w2) * inv_tau
        wd3, wd4 = (c3 - w3) * inv_tau, (c4 - w4) * inv_tau
        kf = af.kf
        f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        (x1, x2, x3, x4), (y1, y2, y3, y4), (s1, s2, s3, s4) = self._rotor_x, self._rotor_y, self._spin
        omega_s = s1 * w1 + s2 * w2 + s3 * w3 + s4 * w4
        jr = af.rotor_inertia
        damping = af.drag_angular
        tau_x = -(y1 * f1 + y2 * f2 + y3 * f3 + y4 * f4) + jr * omega_s * q + tau_d[0] - damping * p
        tau_y = (x1 * f1 + x2 * f2 + x3 * f3 + x4 * f4) - jr * omega_s * p + tau_d[1] - damping * q
        tau_z = (af.km * (s1 * w1 * w1 + s2 * w2 * w2 + s3 * w3 * w3 + s4 * w4 * w4)
                 + tau_d[2] - damping * r)
        if self.rotor_reaction:
            tau_z += jr * (s1 * wd1 + s2 * wd2 + s3 * wd3 + s4 * wd4)
        ixx, iyy, izz = self.inertia
        p_dot = (tau_x - (izz - iyy) * q * r) / ixx
        q_dot = (tau_y - (ixx - izz) * r * p) / iyy
        r_dot = (tau_z - (iyy - ixx) * p * q) / izz
        qw_dot = 0.5 * (-qx * p - qy * q - qz * r)
        qx_dot = 0.5 * (qw * p + qy * r - qz * q)
        qy_dot = 0.5 * (qw * q - qx * r + qz * p)
        qz_dot = 0.5 * (qw * r + qx * q - qy * p)
        if self.rig == "gimbal":
            return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, qw_dot, qx_dot, qy_dot, qz_dot,
                    p_dot, q_dot, r_dot, wd1, wd2, wd3, wd4]
        # Third column of R (body z in world): the thrust acts along -R e_z.
        r13 = 2.0 * (qx * qz + qw * qy)
        r23 = 2.0 * (qy * qz - qw * qx)
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        thrust = f1 + f2 + f3 + f4
        m = self.mass
        drag = af.drag_linear
        wind = self.wind_ned
        an = (-thrust * r13 - drag * (vn - wind[0]) + force_d[0]) / m
        ae = (-thrust * r23 - drag * (ve - wind[1]) + force_d[1]) / m
        ad = (-thrust * r33 - drag * (vd - wind[2]) + force_d[2]) / m + af.gravity
        return [vn, ve, vd, an, ae, ad, qw_dot, qx_dot, qy_dot, qz_dot,
                p_dot, q_dot, r_dot, wd1, wd2, wd3, wd4]

    def _finish(self, before: VehicleState, y: list, dt: float) -> VehicleState:
        position = np.array(y[0:3])
        velocity = np.array(y[3:6])
        quaternion = np.array(y[6:10])
        omega = np.array(y[10:13])
        rotors = np.array(y[13:17])
        landed, crashed = False, before.crashed
        if self.rig == "free" and position[2] >= 0.0:
            if not before.landed and velocity[2] > self.crash_speed:
                crashed = True
            resting = before.position[2] >= 0.0     # already on the ground: friction holds it
            position[:2] = before.position[:2] if resting else position[:2]
            position[2] = 0.0
            velocity[:] = 0.0
            omega[:] = 0.0
            quaternion = level_quaternion(before.quaternion if resting else quaternion)
            landed = self.airframe.kf * float(np.sum(rotors * rotors)) < self.mass * self.airframe.gravity
        return VehicleState(time=before.time + dt, position=position, velocity=velocity,
                            quaternion=quaternion, angular_velocity=omega, rotor_speeds=rotors,
                            landed=landed, crashed=crashed)


def _pack(state: VehicleState) -> list:
    """State -> flat list ``[p(3), v(3), q(4), omega(3), w(4)]`` of Python floats."""
    return [*np.asarray(state.position, float).tolist(), *np.asarray(state.velocity, float).tolist(),
            *np.asarray(state.quaternion, float).tolist(),
            *np.asarray(state.angular_velocity, float).tolist(),
            *np.asarray(state.rotor_speeds, float).tolist()]


def _normalise_quaternion(y: list) -> None:
    norm = math.sqrt(y[6] * y[6] + y[7] * y[7] + y[8] * y[8] + y[9] * y[9])
    for i in range(6, 10):
        y[i] /= norm


def _clip_rotor_speeds(y: list, low: float, high: float) -> None:
    for i in range(13, 17):
        y[i] = min(high, max(low, y[i]))
