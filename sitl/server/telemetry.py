"""Telemetry messages built from the simulation, as PX4 fills them.

Every builder reads the :class:`sitl.simulation.Simulation` at the current step and returns a
pymavlink message object (packed later, once per link). What each message carries:

* ``ATTITUDE`` / ``ATTITUDE_QUATERNION``: angles from the attitude-estimator model
  (:class:`sitl.vehicle.sensors.AttitudeSensor`), rates from the gyro model
  (:class:`sitl.vehicle.sensors.GyroSensor`).
* ``HIGHRES_IMU``: the raw IMU the estimator reads (:attr:`Simulation.imu`: gyro, accelerometer
  and magnetometer with their noise and faults); barometer from the ISA at the true altitude.
* ``LOCAL_POSITION_NED``, ``GLOBAL_POSITION_INT``, ``VFR_HUD``: true position and velocity
  (no position estimator), the global position by a flat-Earth map around :data:`HOME`.
* ``ATTITUDE_TARGET``, ``SERVO_OUTPUT_RAW``, ``ACTUATOR_OUTPUT_STATUS``: the autopilot's reference
  and outputs; ``HEARTBEAT``, ``SYS_STATUS``, ``EXTENDED_SYS_STATE``: its state;
  ``RC_CHANNELS``: the RC model (:mod:`sitl.shared.rc`; PX4 sends none without a receiver).

``SYS_STATUS`` reports the SITL's counters: ``load`` is the real-time loop's load [permille],
``errors_comm`` the malformed datagrams/bytes refused on all links, ``errors_count1`` the
rejected (non-finite or unusable) set-points, ``errors_count2`` messages ignored because they
were addressed to another system, ``errors_count3`` messages refused by signing,
``errors_count4`` set-points ignored because the autopilot does not take them now (ArduPilot
flavour: SET_ATTITUDE_TARGET outside GUIDED/GUIDED_NOGPS, any SET_ACTUATOR_CONTROL_TARGET).

What differs between the PX4 and ArduPilot flavours (``HEARTBEAT`` identity and ``base_mode``,
``AUTOPILOT_VERSION``) comes from ``simulation.flavour`` (:mod:`sitl.server.flavour`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.control.angles import euler_to_quaternion
from ni_mav.modes import Px4MainMode, px4_decode
from sitl.shared.rc import rc_channels_message

#: Home position: PX4 SITL's default (Zurich), latitude/longitude [deg] and altitude AMSL [m].
HOME = (47.397742, 8.545594, 488.0)
EARTH_RADIUS = 6_378_137.0
#: PX4 v1.13.3, FIRMWARE_VERSION_TYPE_OFFICIAL (major << 24 | minor << 16 | patch << 8 | type).
FLIGHT_SW_VERSION = (1 << 24) | (13 << 16) | (3 << 8) | 255
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_ATTITUDE_IGNORED = 128
_RATES_IGNORED = 1 | 2 | 4


@dataclass
class ServerCounters:
    """Counters the server keeps for ``SYS_STATUS`` and the exit report."""

    load_permille: int = 0
    malformed: int = 0
    ignored: int = 0
    unsigned_rejected: int = 0
    unknown: int = 0


class Telemetry:
    """Builds the vehicle's telemetry messages.

    Parameters
    ----------
    simulation : sitl.simulation.Simulation
    counters : callable
        Returns the server's current :class:`ServerCounters` (read for each ``SYS_STATUS``).
    """

    def __init__(self, simulation, counters) -> None:
        self.sim = simulation
        self.counters = counters
        self._builders = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position,
            mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self.actuator_output_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
        }

    def can_build(self, msg_id: int) -> bool:
        """True if ``msg_id`` can be sent on request."""
        return msg_id in self._builders

    def build(self, msg_id: int):
        """The message ``msg_id`` for the current step."""
        return self._builders[msg_id]()

    # ----------------------------------------------------------------- helpers
    @property
    def _boot_ms(self) -> int:
        return self.sim.autopilot.time_boot_ms(self.sim.time) & 0xFFFFFFFF

    @property
    def _boot_us(self) -> int:
        return int(round((self.sim.time - self.sim.autopilot.boot_time) * 1e6))

    # ----------------------------------------------------------------- state
    def heartbeat(self, custom_mode: int | None = None):
        """``HEARTBEAT``; ``custom_mode`` overrides the mode reported (a stale heartbeat)."""
        autopilot, flavour = self.sim.autopilot, self.sim.flavour
        mode = autopilot.custom_mode if custom_mode is None else custom_mode
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, flavour.mav_autopilot, flavour.base_mode(autopilot),
            mode, autopilot.system_status, 3)

    def rc_channels(self):
        """``RC_CHANNELS`` from the RC model (:mod:`sitl.shared.rc`); None where none is sent."""
        return rc_channels_message(self.sim.autopilot.rc, self._boot_ms,
                                   ardupilot=self.sim.flavour.name == "ardupilot")

    def sys_status(self):
        c = self.counters()
        return mavlink.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, min(c.load_permille, 1000), 16200, 1000, 100, 0,
            min(c.malformed, 0xFFFF), min(self.sim.autopilot.rejected_setpoints, 0xFFFF),
            min(c.ignored, 0xFFFF), min(c.unsigned_rejected, 0xFFFF),
            min(self.sim.autopilot.ignored_setpoints, 0xFFFF))

    def extended_sys_state(self):
        landed = (mavlink.MAV_LANDED_STATE_ON_GROUND if self.sim.state.landed
                  else mavlink.MAV_LANDED_STATE_IN_AIR)
        return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_MC, landed)

    def system_time(self):
        return mavlink.MAVLink_system_time_message(int(self.sim.wall_time() * 1e6), self._boot_ms)

    def autopilot_version(self):
        flavour = self.sim.flavour
        version = getattr(self.sim.autopilot, "flight_sw_version", flavour.flight_sw_version)
        return mavlink.MAVLink_autopilot_version_message(
            flavour.capabilities, version, version, 0, 0,
            [0] * 8, [0] * 8, [0] * 8,
            0, 0, 0x4E494D4156000001, [0] * 18)

    # ----------------------------------------------------------------- attitude
    def attitude(self):
        roll, pitch, yaw = self.sim.attitude_estimate
        p, q, r = self.sim.gyro
        return mavlink.MAVLink_attitude_message(self._boot_ms, roll, pitch, yaw, p, q, r)

    def attitude_quaternion(self):
        w, x, y, z = euler_to_quaternion(self.sim.attitude_estimate)
        p, q, r = self.sim.gyro
        return mavlink.MAVLink_attitude_quaternion_message(self._boot_ms, w, x, y, z, p, q, r,
                                                           [0.0] * 4)

    def highres_imu(self):
        gyro, accel, mag = self.sim.imu
        altitude = HOME[2] + self.sim.state.altitude
        p, q, r = gyro
        return mavlink.MAVLink_highres_imu_message(
            self._boot_us, *accel, p, q, r, *mag, isa_pressure_hpa(altitude), 0.0, altitude,
            25.0, 0x1FFF, 0)

    def attitude_target(self):
        target = self.sim.autopilot.target
        type_mask = 0
        q = [1.0, 0.0, 0.0, 0.0]
        if np.all(np.isfinite(target.euler)):
            q = list(euler_to_quaternion(target.euler))
        else:
            type_mask |= _ATTITUDE_IGNORED
        rates = target.rates
        if not np.all(np.isfinite(rates)):
            type_mask |= _RATES_IGNORED
            rates = np.zeros(3)
        return mavlink.MAVLink_attitude_target_message(self._boot_ms, type_mask, q, *rates,
                                                       target.thrust)

    # ----------------------------------------------------------------- outputs
    def servo_output_raw(self):
        motors = self.sim.autopilot.motors
        pwm = [int(round(1000 + 1000 * u)) if self.sim.autopilot.armed else 900 for u in motors]
        return mavlink.MAVLink_servo_output_raw_message(self._boot_us & 0xFFFFFFFF, 0, *pwm,
                                                        0, 0, 0, 0)

    def actuator_output_status(self):
        actuators = list(self.sim.autopilot.motors) + [0.0] * 28
        return mavlink.MAVLink_actuator_output_status_message(self._boot_us, 4, actuators)

    # ----------------------------------------------------------------- position
    def local_position(self):
        s = self.sim.state
        return mavlink.MAVLink_local_position_ned_message(self._boot_ms, *s.position, *s.velocity)

    def global_position(self):
        s = self.sim.state
        lat, lon = local_to_global(s.position)
        heading = int(round(math.degrees(s.euler[2]) * 100)) % 36000
        return mavlink.MAVLink_global_position_int_message(
            self._boot_ms, lat, lon, int(round((HOME[2] + s.altitude) * 1000)),
            int(round(s.altitude * 1000)), *(int(round(v * 100)) for v in s.velocity), heading)

    def home_position(self):
        lat, lon = local_to_global(np.zeros(3))
        return mavlink.MAVLink_home_position_message(
            lat, lon, int(HOME[2] * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            self._boot_us)

    def vfr_hud(self):
        s = self.sim.state
        speed = float(np.linalg.norm(s.velocity[:2]))
        heading = int(round(math.degrees(s.euler[2]))) % 360
        throttle = int(round(100 * float(np.mean(self.sim.autopilot.motors))))
        return mavlink.MAVLink_vfr_hud_message(speed, speed, heading, throttle,
                                               HOME[2] + s.altitude, -float(s.velocity[2]))

    def battery_status(self):
        return mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 2500,
            [4050] * 4 + [65535] * 6, 1000, -1, -1, 100)


def px4_base_mode(autopilot) -> int:
    """``HEARTBEAT.base_mode`` as PX4 fills it: custom mode, the mode's flags, armed."""
    base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _mode_flags(autopilot.custom_mode)
    if autopilot.armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return base_mode


def _mode_flags(custom_mode: int) -> int:
    """``base_mode`` flags PX4 sets for a mode (commander ``get_mavlink_mode_state``)."""
    main, _ = px4_decode(custom_mode)
    if main == Px4MainMode.MANUAL:
        return mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if main in (Px4MainMode.STABILIZED, Px4MainMode.ALTCTL):
        return mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if main == Px4MainMode.POSCTL:
        return (mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
    return (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)


def local_to_global(position) -> tuple[int, int]:
    """NED position [m] -> (lat, lon) [degE7] by a flat-Earth map around :data:`HOME`."""
    lat0 = math.radians(HOME[0])
    lat = HOME[0] + math.degrees(float(position[0]) / EARTH_RADIUS)
    lon = HOME[1] + math.degrees(float(position[1]) / (EARTH_RADIUS * math.cos(lat0)))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def isa_pressure_hpa(altitude: float) -> float:
    """International Standard Atmosphere static pressure [hPa] at ``altitude`` AMSL [m]."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude) ** 5.25588
