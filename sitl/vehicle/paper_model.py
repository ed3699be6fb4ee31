"""The paper's reduced quadrotor model (Ghallab & Petersen, Section 3.3) behind the Plant contract.

The 12-state model, paper eq. ``state_space`` / ``f(x, u)``, with
``x = (phi, phi', theta, theta', psi, psi', z, z', x, x', y, y')``::

    phi''   = theta' psi' a1 - theta' a2 g(u) + b1 u2
    theta'' = phi' psi' a3   + phi' a4 g(u)   + b2 u3
    psi''   = phi' theta' a5 + b3 u4
    z''     = g - cos(phi) cos(theta) u1 / m
    x''     = -(cos(phi) sin(theta) cos(psi) + sin(phi) sin(psi)) u1 / m
    y''     =  (sin(phi) cos(psi) - cos(phi) sin(theta) sin(psi)) u1 / m

with ``a1 = (Jy - Jz)/Jx``, ``a2 = Jr/Jx``, ``a3 = (Jz - Jx)/Jy``, ``a4 = Jr/Jy``,
``a5 = (Jx - Jy)/Jz``, ``b1 = l/Jx``, ``b2 = l/Jy``, ``b3 = 1/Jz``. Positions are NED (z down), as
in the paper (``z'' = g - ...``).

Mapping to our X airframe (documented choice)
---------------------------------------------
The paper mixes a '+' frame: ``u2 = b (w2^2 - w4^2)``, ``u3 = b (w1^2 - w3^2)``, with torques
``l u2``, ``l u3``. Our F450 is an X frame, so the inputs are formed from the rotor thrusts
``f_i = kf w_i^2`` through the airframe's effectiveness ``B`` (:attr:`Airframe.effectiveness`)::

    u1 = sum f_i,   u2 = tau_x / l,   u3 = tau_y / l,   u4 = tau_z,   [T, tau] = B f

with ``l`` the rotors' moment arm about body x (0.1651 m for the F450). Then ``b1 u2 = tau_x/Jx``
and ``b2 u3 = tau_y/Jy`` exactly: the X-frame torques enter the paper's equations unchanged and
the choice of ``l`` cancels; the '+' mixing itself is replaced by the X allocation.

``g(u)``, the paper's residual rotor speed, is not defined in the paper. Matching its gyroscopic
terms to the rigid-body law ``-omega x h_r`` (see :mod:`sitl.vehicle.dynamics`) at small angles fixes
``g(u) = -sum_i s_i w_i`` (``s_i`` = +1 for a counter-clockwise rotor): with PX4 quad-X spins
``(+1, +1, -1, -1)``, ``g(u) = -w1 - w2 + w3 + w4``.

Additions needed to make it comparable with the other plants (all documented):
* first-order motor lag on rotor speed (``tau_m`` from the airframe), as in the built-in plant;
* external torque disturbances enter as ``tau_dist / J`` per axis (the paper's small-angle
  identification of body and Euler torques), force disturbances as ``F / m``;
* the same ground plane and crash rule as :mod:`sitl.vehicle.dynamics`; the gimbal rig locks translation.
No drag: the paper's model has none.

Conversion to and from :class:`~sitl.vehicle.plant.VehicleState`: Euler angles <-> quaternion (ZYX),
Euler rates <-> body rates by ``omega = W(eta) eta'`` (:func:`ni_mav.control.angles.euler_rate_matrix`).
Integrated with the same fixed-step RK4 as the built-in plant (see there for why hand-written).
"""

from __future__ import annotations

import math

import numpy as np

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_rate_matrix, euler_to_quaternion, quaternion_to_euler
from sitl.vehicle.dynamics import apply_model_scales, check_rig
from sitl.vehicle.plant import PlantInput, VehicleState


class PaperModel:
    """The paper's 12-state Euler-angle model (Section 3.3) plus rotor lag, as a Plant.

    Parameters
    ----------
    airframe : Airframe
        Mass, inertia, rotor model and geometry.
    rig : {"free", "gimbal"}
        Free flight or the attitude test stand (translation locked).
    inertia_scale, mass_scale, motor_lag_scale : float
        Model-mismatch factors.
    crash_speed : float
        Vertical impact speed [m/s] above which a ground contact is a crash.
    physics_substeps : int
        RK4 steps per :meth:`step`.
    """

    name = "paper"

    def __init__(self, airframe: Airframe, rig: str = "free", inertia_scale: float = 1.0,
                 mass_scale: float = 1.0, motor_lag_scale: float = 1.0, crash_speed: float = 3.0,
                 physics_substeps: int = 1) -> None:
        self.airframe = airframe
        self.rig = check_rig(rig)
        if crash_speed <= 0:
            raise ValueError("crash_speed must be positive [m/s]")
        self.crash_speed = float(crash_speed)
        if int(physics_substeps) < 1:
            raise ValueError("physics_substeps must be >= 1")
        self.physics_substeps = int(physics_substeps)
        self.arm_length = float(np.mean(np.abs([y for _, y in airframe.rotor_positions])))
        self._effectiveness = airframe.effectiveness
        self._spin = np.asarray(airframe.rotor_spin, dtype=float)
        self.mass_scale = self.inertia_scale = self.motor_lag_scale = 1.0
        self._last: tuple | None = None     # (last returned VehicleState, its paper state)
        self.set_model_scales(mass_scale=mass_scale, inertia_scale=inertia_scale,
                              motor_lag_scale=motor_lag_scale)

    # ------------------------------------------------------------------ paper coefficients
    def set_model_scales(self, mass_scale: float | None = None, inertia_scale: float | None = None,
                         motor_lag_scale: float | None = None) -> None:
        """Change the model-mismatch factors; ``None`` keeps a factor."""
        apply_model_scales(self, mass_scale, inertia_scale, motor_lag_scale)
        jx, jy, jz = self.inertia
        jr, l = self.airframe.rotor_inertia, self.arm_length
        #: The paper's a1..a5, b1..b3 (Section 3.3) for this airframe, scaled inertia.
        self.coefficients = {"a1": (jy - jz) / jx, "a2": jr / jx, "a3": (jz - jx) / jy,
                             "a4": jr / jy, "a5": (jx - jy) / jz, "b1": l / jx, "b2": l / jy,
                             "b3": 1.0 / jz}

    def inputs(self, rotor_speeds) -> tuple[np.ndarray, float]:
        """Rotor speeds [rad/s] -> paper inputs ``u = (u1..u4)`` [N, N, N, N m] and ``g(u)`` [rad/s]."""
        speeds = np.asarray(rotor_speeds, dtype=float)
        wrench = self._effectiveness @ (self.airframe.kf * speeds * speeds)
        u = np.array([wrench[0], wrench[1] / self.arm_length, wrench[2] / self.arm_length, wrench[3]])
        return u, float(-self._spin @ speeds)

    def hover_command(self) -> np.ndarray:
        """Motor commands (4,) that hold this plant in hover."""
        u = self.mass * self.airframe.gravity / (4.0 * self.airframe.max_rotor_thrust)
        return np.full(4, min(1.0, u))

    # ------------------------------------------------------------------ Plant protocol
    def initial_state(self, altitude: float = 10.0, euler=(0.0, 0.0, 0.0),
                      on_ground: bool = False) -> VehicleState:
        """At rest hovering at ``altitude`` [m] (rotors at hover speed), or landed, rotors stopped."""
        if on_ground and self.rig == "free":
            return VehicleState(time=0.0, position=np.zeros(3), velocity=np.zeros(3),
                                quaternion=euler_to_quaternion((0.0, 0.0, float(euler[2]))),
                                angular_velocity=np.zeros(3), rotor_speeds=np.zeros(4), landed=True)
        speed = min(math.sqrt(self.mass * self.airframe.gravity / (4.0 * self.airframe.kf)),
                    self.airframe.rotor_speed_max)
        return VehicleState(time=0.0, position=np.array([0.0, 0.0, -float(altitude)]),
                            velocity=np.zeros(3), quaternion=euler_to_quaternion(euler),
                            angular_velocity=np.zeros(3), rotor_speeds=np.full(4, speed))

    def step(self, state: VehicleState, command: PlantInput, dt: float) -> VehicleState:
        """Advance ``dt`` [s] with ``command`` held (RK4 on the paper's f(x, u) plus rotor lag)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, not {dt!r}")
        if self._last is not None and state is self._last[0]:
            x = list(self._last[1])         # our own last output: skip the conversion round trip
        else:
            x = self.to_paper_state(state).tolist()
        w_cmd = self.airframe.motor_commands_to_speeds(command.motors).tolist()
        disturbance = (tuple(float(v) for v in command.torque_disturbance),
                       tuple(float(v) for v in command.force_disturbance))
        low, high = self.airframe.rotor_speed_min, self.airframe.rotor_speed_max
        h = dt / self.physics_substeps
        for _ in range(self.physics_substeps):
            x = self._rk4(x, w_cmd, disturbance, h)
            x[12:] = [min(high, max(low, w)) for w in x[12:]]
        after = self.from_paper_state(np.array(x), state, dt)
        if after.position[2] < 0.0 or self.rig == "gimbal":     # not touched by ground contact
            self._last = (after, x)
        else:
            self._last = None
        return after

    # ------------------------------------------------------------------ conversions
    def to_paper_state(self, state: VehicleState) -> np.ndarray:
        """VehicleState -> ``[x1..x12, w1..w4]`` (paper ordering, then rotor speeds)."""
        eta = quaternion_to_euler(state.quaternion)
        eta_dot = np.linalg.solve(euler_rate_matrix(eta), np.asarray(state.angular_velocity, float))
        pos, vel = np.asarray(state.position, float), np.asarray(state.velocity, float)
        return np.array([eta[0], eta_dot[0], eta[1], eta_dot[1], eta[2], eta_dot[2],
                         pos[2], vel[2], pos[0], vel[0], pos[1], vel[1],
                         *np.asarray(state.rotor_speeds, float)])

    def from_paper_state(self, x: np.ndarray, before: VehicleState, dt: float) -> VehicleState:
        """``[x1..x12, w1..w4]`` -> VehicleState at ``before.time + dt``, with ground contact."""
        eta = np.array([x[0], x[2], x[4]])
        eta_dot = np.array([x[1], x[3], x[5]])
        position = np.array([x[8], x[10], x[6]])
        velocity = np.array([x[9], x[11], x[7]])
        omega = euler_rate_matrix(eta) @ eta_dot
        landed, crashed = False, before.crashed
        if self.rig == "free" and position[2] >= 0.0:
            if not before.landed and velocity[2] > self.crash_speed:
                crashed = True
            if before.position[2] >= 0.0:           # already on the ground: friction holds it
                position[:2] = before.position[:2]
                eta[2] = quaternion_to_euler(before.quaternion)[2]
            position[2] = 0.0
            velocity[:] = 0.0
            omega[:] = 0.0
            eta[:2] = 0.0
            thrust = self.airframe.kf * float(np.sum(x[12:] ** 2))
            landed = thrust < self.mass * self.airframe.gravity
        return VehicleState(time=before.time + dt, position=position, velocity=velocity,
                            quaternion=euler_to_quaternion(eta), angular_velocity=omega,
                            rotor_speeds=x[12:].copy(), landed=landed, crashed=crashed)

    # ------------------------------------------------------------------ the model
    def _rk4(self, x: list, w_cmd: list, disturbance, h: float) -> list:
        f = self._derivative
        k1 = f(x, w_cmd, disturbance)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1)], w_cmd, disturbance)
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2)], w_cmd, disturbance)
        k4 = f([a + h * b for a, b in zip(x, k3)], w_cmd, disturbance)
        h6 = h / 6.0
        return [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]

    def derivative(self, x, w_cmd, disturbance=((0.0,) * 3, (0.0,) * 3)) -> np.ndarray:
        """Paper eq. ``f(x, u)`` (Section 3.3) extended by rotor lag and disturbances.

        Parameters
        ----------
        x : array_like, shape (16,)
            ``[x1..x12, w1..w4]`` (see :meth:`to_paper_state`).
        w_cmd : array_like, shape (4,)
            Rotor-speed set-points [rad/s].
        disturbance : (torque (3,), force (3,))
            External body torque [N m] and NED force [N].
        """
        return np.array(self._derivative(list(map(float, x)), list(map(float, w_cmd)), disturbance))

    def _derivative(self, x: list, w_cmd: list, disturbance) -> list:
        """:meth:`derivative` on Python floats (numpy's per-call overhead dominates at this size)."""
        c = self.coefficients
        torque_d, force_d = disturbance
        jx, jy, jz = self.inertia
        m = self.mass
        phi, dphi, theta, dtheta, psi, dpsi = x[:6]
        w1, w2, w3, w4 = x[12:16]
        kf = self.airframe.kf
        f1, f2, f3, f4 = kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4
        (x1, y1), (x2, y2), (x3, y3), (x4, y4) = self.airframe.rotor_positions
        s1, s2, s3, s4 = self.airframe.rotor_spin
        l = self.arm_length
        u1 = f1 + f2 + f3 + f4                                       # collective thrust [N]
        u2 = -(y1 * f1 + y2 * f2 + y3 * f3 + y4 * f4) / l             # tau_x / l [N]
        u3 = (x1 * f1 + x2 * f2 + x3 * f3 + x4 * f4) / l              # tau_y / l [N]
        u4 = self.airframe.km * (s1 * w1 * w1 + s2 * w2 * w2 + s3 * w3 * w3 + s4 * w4 * w4)
        g_u = -(s1 * w1 + s2 * w2 + s3 * w3 + s4 * w4)               # residual rotor speed g(u)
        inv_tau = 1.0 / self.motor_time_constant
        dx = [dphi,
              dtheta * dpsi * c["a1"] - dtheta * c["a2"] * g_u + c["b1"] * u2 + torque_d[0] / jx,
              dtheta,
              dphi * dpsi * c["a3"] + dphi * c["a4"] * g_u + c["b2"] * u3 + torque_d[1] / jy,
              dpsi,
              dphi * dtheta * c["a5"] + c["b3"] * u4 + torque_d[2] / jz]
        if self.rig == "gimbal":
            dx += [0.0] * 6
        else:
            cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
            cps, sps = math.cos(psi), math.sin(psi)
            dx += [x[7], self.airframe.gravity - cph * cth * u1 / m + force_d[2] / m,
                   x[9], -(cph * sth * cps + sph * sps) * u1 / m + force_d[0] / m,
                   x[11], (sph * cps - cph * sth * sps) * u1 / m + force_d[1] / m]
        dx += [(c_ - w) * inv_tau for c_, w in zip(w_cmd, (w1, w2, w3, w4))]
        return dx
