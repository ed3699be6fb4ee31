"""CONNECTING and CONFIGURING: wait for the autopilot, set the message rates, measure them.

The I/O steps only; the service makes the state transitions around them. The autopilot's flavour
(:mod:`ni_mav.service.flavour`) decides which streams are asked for; on ArduPilot the thrust
semantics are read too (``GUID_OPTIONS``, ``WPNAV_SPEED_UP`` / ``_DN`` by PARAM_REQUEST_READ).

What is read from the vehicle, and logged in words (what was read, and what fell back):

* ``AUTOPILOT_VERSION`` (``MAV_CMD_REQUEST_MESSAGE``): PX4 v1.14+ has no
  ``SET_ACTUATOR_CONTROL_TARGET`` input, so ``[output] mode = "actuator"`` is refused there
  (a :class:`ConfigError` naming ``rates``);
* the hold time of a dead companion's last set-point (``COM_OF_LOSS_T`` / ``GUID_TIMEOUT``), set
  or refused per ``[safety] autopilot_hold`` (:mod:`ni_mav.service.autopilot_hold`), and the body
  rate ceiling of ``rates`` mode that follows from it;
* PX4's offboard-loss action (``COM_OBL_ACT`` on v1.13, ``COM_OBL_RC_ACT``) and RC-loss exception
  (``COM_RCL_EXCEPT``): a warning when a dead companion would leave a vehicle that nothing holds,
  or when PX4 will not enter OFFBOARD without RC;
* ``RC_CHANNELS`` is streamed (5 Hz) so that hand-back and refusals know whether a pilot is there;
* the mixer the vehicle runs (``SYS_AUTOSTART`` on PX4 v1.13, ``CA_ROTOR*`` on v1.14+,
  ``FRAME_CLASS``/``FRAME_TYPE`` on ArduPilot) against the airframe file's ``mixer``, refused on
  a mismatch (:mod:`ni_mav.service.vehicle_airframe`), and the autopilot's hover throttle
  (``MPC_THR_HOVER``, ``MOT_THST_HOVER``), which replaces the file's: :attr:`Configurator.airframe`;
* in ``rates`` mode, the autopilot's whole rate loop (gains, filters, loop rate; read at once),
  through which the gains must be certified before anything engages
  (:mod:`ni_mav.service.rate_loop_check`: refused with a :class:`ConfigError` otherwise), and
  the rates encoder's P (``K P`` on PX4).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.analysis.rate_loop_params import rate_loop_from_params, rate_loop_param_names
from ni_mav.errors import ConfigError
from ni_mav.service import engage as eng
from ni_mav.service.ardupilot.thrust import ClimbRateLimits, ThrustSemantics, semantics_from_guid_options
from ni_mav.service.autopilot_hold import (FLOAT32_SLACK, HOLD_PARAMETER, loss_action_warning,
                                           plan_hold, px4_loss_action, rate_ceiling)
from ni_mav.service.flavour import Px4Flavour
from ni_mav.service import param_names as names
from ni_mav.service.parameters import read_first, read_parameter, write_parameter
from ni_mav.service.rate_loop_check import check_rates_gains, describe_reading, encoder_rate_p
from ni_mav.service.refusal import RCL_EXCEPT_OFFBOARD
from ni_mav.service import vehicle_airframe as va

log = logging.getLogger(__name__)

#: Shortest window the ATTITUDE rate is measured over [s]; the parameter reads run inside it.
RATE_MEASURE_S = 0.5
#: While waiting for the first HEARTBEAT, ask for one this often [s] (MAV_CMD_REQUEST_MESSAGE;
#: PX4 and ArduPilot both answer it: ArduPilot's map_message_id_to_ap_message_id has HEARTBEAT),
#: so that configuring starts at once instead of on the autopilot's next 1 Hz beat.
HEARTBEAT_REQUEST_S = 0.25
ACK_TIMEOUT_S = 1.0
ACK_RETRIES = 3
CONNECT_HINT_S = 10.0
POLL_S = 0.01
#: RC_CHANNELS rate asked for [Hz] (pilot presence for hand-back and refusals).
RC_RATE_HZ = 5.0


class Configurator:
    """Talks the autopilot into streaming what the service needs.

    Parameters
    ----------
    link : ni_mav.link.MavlinkConnection
    vehicle : ni_mav.service.vehicle.VehicleView
    config : ni_mav.config.Config
    clock : callable
        Monotonic clock [s].
    """

    def __init__(self, link, vehicle, config, clock=time.monotonic) -> None:
        self.link = link
        self.vehicle = vehicle
        self.config = config
        self.clock = clock
        self.autopilot = (config.link.autopilot_system_id, config.link.autopilot_component_id)
        self.profile: eng.AutopilotProfile = Px4Flavour()
        #: ArduPilot only: what SET_ATTITUDE_TARGET.thrust means, and the climb-rate limits.
        self.thrust_semantics: ThrustSemantics | None = None
        self.climb_limits = ClimbRateLimits()
        #: The hold time the service assumes after configuring [s] (logged) and the rates-mode
        #: ceiling [rad/s] (None outside rates mode).
        self.hold_time = float("inf")
        self.rate_ceiling = None
        #: PX4 ``COM_RCL_EXCEPT`` (None: not read); for the refusal hint.
        self.rcl_except: int | None = None
        self.version: int | None = None
        #: The airframe as this vehicle flies it: its mixing table and hover throttle.
        self.airframe = config.airframe
        #: The rate-loop P gains the rates encoder assumes (read, or the config's).
        self.rate_loop_p = None
        #: Rates mode: the vehicle's rate loop as read (:class:`ni_mav.analysis.rate_loop.RateLoop`),
        #: the values read (name -> SI value) and when the reading ended [s].
        self.rate_loop = None
        self.rate_loop_values: dict[str, float] = {}
        self.rate_loop_read_at: float | None = None
        #: The output mode flown: ``[output] mode``, or what "auto" resolved to (read_version).
        self.output_mode = config.output.mode

    async def wait_for_heartbeat(self) -> eng.AutopilotProfile:
        """Wait for the autopilot's HEARTBEAT (hinting every 10 s); its mode profile."""
        started = next_hint = self.clock()
        request = eng.command_long(self.link.mav, self.autopilot, mavlink.MAV_CMD_REQUEST_MESSAGE,
                                   mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        next_request = started
        while self.vehicle.heartbeat_arrival is None:
            if self.clock() >= next_request and self.link.can_send:
                self.link.send(request)
                next_request = self.clock() + HEARTBEAT_REQUEST_S
            await asyncio.sleep(POLL_S)
            if self.clock() >= next_hint + CONNECT_HINT_S:
                next_hint = self.clock()
                log.warning("no HEARTBEAT from the autopilot %d/%d on %s after %.0f s (%s)%s",
                            *self.autopilot, self.link.endpoint, next_hint - started,
                            self.link.counters.summary(),
                            "; traffic from other systems arrives: check [link] autopilot_system_id"
                            " and autopilot_component_id" if self.link.counters.foreign else "")
        profile = eng.profile_for(self.config.link.autopilot, self.vehicle.autopilot_type,
                                  self.config.safety.ardupilot_handoff_mode)
        if self.config.output.mode != "auto":
            profile.check_output_mode(self.config.output.mode, self.config.source)  # ConfigError
        self.profile = profile
        return profile

    async def configure(self) -> float:
        """Ask for the flavour's streams (ATTITUDE at the loop rate, LOCAL_POSITION_NED for the
        altitude hold and always on ArduPilot); on ArduPilot read the thrust semantics; return
        the ATTITUDE rate measured over at least :data:`RATE_MEASURE_S` [Hz], the reads inside it."""
        rate = self.config.loop.rate_hz
        await self.read_version()
        await self.read_airframe()
        for request in self.profile.stream_requests(rate, self.config.thrust.mode):
            accepted = await self.request_interval(request.message_id, request.rate_hz)
            if not accepted and request.message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                log.warning("the autopilot refused ATTITUDE at %.0f Hz%s", request.rate_hz,
                            " (ArduPilot streams at most at SCHED_LOOP_RATE, 400 Hz by default, "
                            "and refuses an interval shorter than one loop: lower [loop] rate_hz "
                            "or raise SCHED_LOOP_RATE)" if self.profile.name == "ardupilot" else "")
        measuring = (self.vehicle.attitude_count, self.clock())
        await self.request_interval(mavlink.MAVLINK_MSG_ID_RC_CHANNELS, RC_RATE_HZ)
        if self.profile.name == "ardupilot":
            await self.read_thrust_semantics()
        if self.output_mode == "rates":
            await self.certify_rate_loop()
        await self.secure_hold_time()
        if self.profile.name == "px4":
            await self.check_px4_failsafes()
        measured = await self.measure_attitude_rate(*measuring)
        if measured == 0.0:
            log.error("no ATTITUDE from the autopilot: it must stream ATTITUDE on this link "
                      "(PX4: the MAVLink instance's mode, e.g. onboard); nothing will fly")
        elif measured < 0.9 * rate:
            log.warning("ATTITUDE arrives at %.0f Hz, less than 90%% of the %.0f Hz asked for",
                        measured, rate)
        return measured

    @property
    def bytewise(self) -> bool:
        """PX4 packs integer parameters bytewise; ArduPilot casts them."""
        return self.profile.name == "px4"

    async def read(self, name: str) -> float | None:
        """One parameter of the vehicle (None: not answered)."""
        return await read_parameter(self.link, self.vehicle.params, self.autopilot, name,
                                    clock=self.clock, bytewise=self.bytewise)

    async def read_version(self) -> int | None:
        """``AUTOPILOT_VERSION`` by REQUEST_MESSAGE; refuses actuator output on PX4 v1.14+."""
        command = eng.command_long(self.link.mav, self.autopilot, mavlink.MAV_CMD_REQUEST_MESSAGE,
                                   mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        for _attempt in range(ACK_RETRIES):
            self.link.send(command)
            deadline = self.clock() + ACK_TIMEOUT_S
            while self.vehicle.flight_sw_version is None and self.clock() < deadline:
                await asyncio.sleep(POLL_S)
            if self.vehicle.flight_sw_version is not None:
                break
        raw = self.vehicle.flight_sw_version
        if raw is None:
            log.warning("no AUTOPILOT_VERSION: autopilot version unknown")
            self._resolve_auto_output(None)
            return None
        major, minor, patch = (raw >> 24) & 0xFF, (raw >> 16) & 0xFF, (raw >> 8) & 0xFF
        log.info("autopilot: %s v%d.%d.%d (AUTOPILOT_VERSION)", self.profile.name, major, minor, patch)
        self.version = major * 100 + minor
        self._resolve_auto_output(self.version)
        if self.profile.name == "px4" and self.version >= 114 and self.output_mode == "actuator":
            raise ConfigError(self.config.source, "[output] mode", "actuator",
                              f"'rates' (or 'attitude') on PX4 v{major}.{minor}: PX4 v1.14+ has no "
                              "SET_ACTUATOR_CONTROL_TARGET input and answers OFFBOARD with "
                              "TEMPORARILY_REJECTED; 'actuator' needs PX4 v1.13 or older")
        return self.version

    def _resolve_auto_output(self, version: int | None) -> None:
        """``[output] mode = "auto"``: actuator on PX4 v1.13 and older (the NI law closes the whole
        loop), rates on PX4 v1.14+, ArduPilot, or an autopilot whose version is unknown."""
        if self.config.output.mode != "auto":
            return
        if self.profile.name == "px4" and version is not None and version < 114:
            self.output_mode = "actuator"
            why = f"PX4 v{version // 100}.{version % 100} takes SET_ACTUATOR_CONTROL_TARGET"
        else:
            self.output_mode = "rates"
            why = ("ArduPilot has no actuator input" if self.profile.name == "ardupilot" else
                   "PX4 v1.14+ has no actuator input" if version is not None else
                   "the PX4 version is unknown, and every PX4 takes body rates")
        log.info("[output] mode = \"auto\": %s (%s)", self.output_mode, why)

    async def read_airframe(self):
        """The vehicle's mixer (checked against the file) and hover throttle (module docstring)."""
        airframe = self.config.airframe
        if self.profile.name == "ardupilot":
            airframe, said = va.check_ardupilot_frame(airframe, await self.read("FRAME_CLASS"),
                                                      await self.read("FRAME_TYPE"))
        elif (self.version or 0) >= 114:
            count = await self.read("CA_ROTOR_COUNT")
            values = {}
            for name in va.ca_parameter_names() if count is not None else ():
                values[name] = await self.read(name)
            complete = count is not None and all(v is not None for v in values.values())
            airframe, said = va.check_px4_allocator(airframe, values if complete else None, count)
        else:
            airframe, said = va.check_px4_autostart(airframe, await self.read("SYS_AUTOSTART"))
        log.info("%s", said)
        airframe, said = va.adopt_hover_throttle(
            airframe, self.profile.name, await self.read(va.HOVER_PARAMETER[self.profile.name]))
        log.info("%s", said)
        scale = airframe.torque_scale
        log.info("one unit of normalised torque = %.3f / %.3f / %.3f N m (roll/pitch/yaw)%s", *scale,
                 "" if np.allclose(airframe.control_effectiveness, np.diag(scale))
                 else "; the table couples the axes and the service undoes it")
        self.airframe = airframe
        return airframe

    async def secure_hold_time(self) -> None:
        """Bound how long a dead companion's last set-point is flown (module docstring)."""
        safety = self.config.safety
        name, _floor = HOLD_PARAMETER[self.profile.name]
        value = await self.read(name)
        plan = plan_hold(self.profile.name, value, safety.max_autopilot_hold, safety.autopilot_hold,
                         self.config.source)
        if plan.write is None:
            within = plan.effective <= safety.max_autopilot_hold + FLOAT32_SLACK
            (log.info if within else log.warning)("%s", plan.message)
        else:
            log.warning("%s", plan.message)
            written = await write_parameter(self.link, self.vehicle.params, self.autopilot, name,
                                            plan.write, mavlink.MAV_PARAM_TYPE_REAL32,
                                            bytewise=self.bytewise, clock=self.clock)
            if written is None or abs(written - plan.write) > 1e-3:
                raise ConfigError(self.config.source, "[safety] autopilot_hold", "set",
                                  f"a vehicle that accepts {name} = {plan.write:g} (it answered "
                                  f"{'nothing' if written is None else f'{written:g}'}): set it "
                                  "by hand, or autopilot_hold = \"warn\"")
            log.warning("%s = %g s read back from the vehicle", name, written)
        self.hold_time = plan.effective
        if self.output_mode == "rates":
            self.rate_ceiling = rate_ceiling(self.config.output.max_rate, plan.effective,
                                             safety.max_hold_excursion)
            log.info("rates mode: body rates clipped to %s deg/s (a rate held %g s turns the "
                     "vehicle at most %.0f deg)",
                     "/".join(f"{math.degrees(v):.0f}" for v in self.rate_ceiling),
                     plan.effective, math.degrees(safety.max_hold_excursion))

    async def check_px4_failsafes(self) -> None:
        """PX4's offboard-loss action and RC-loss exception, in words (warnings only)."""
        rc_present = self.vehicle.rc_centred(self.clock()) is not None
        names = ["COM_OBL_RC_ACT", "COM_RCL_EXCEPT"] + (["COM_OBL_ACT"] if (self.version or 0) < 114 else [])
        params = {}
        for name in names:
            value = await self.read(name)
            if value is not None:
                params[name] = value
        described, action = px4_loss_action(self.version, params, rc_present)
        warning = loss_action_warning(described, action, rc_present)
        log.log(logging.WARNING if warning else logging.INFO, "%s",
                warning or f"PX4's offboard-loss action: {action} ({described})")
        self.rcl_except = None if "COM_RCL_EXCEPT" not in params else int(params["COM_RCL_EXCEPT"])
        if self.rcl_except is not None and not rc_present and not self.rcl_except & RCL_EXCEPT_OFFBOARD:
            log.warning("PX4 will not fly OFFBOARD without RC: COM_RCL_EXCEPT = %d (bit 2, "
                        "Offboard, clear) and no RC_CHANNELS; set COM_RCL_EXCEPT = %d",
                        self.rcl_except, self.rcl_except | RCL_EXCEPT_OFFBOARD)

    async def read_thrust_semantics(self) -> ThrustSemantics:
        """ArduPilot: ``GUID_OPTIONS`` bit 3 decides (unanswered: climb rate, with a warning)."""
        options = await read_parameter(self.link, self.vehicle.params, self.autopilot, "GUID_OPTIONS",
                                       clock=self.clock)
        semantics = semantics_from_guid_options(options)
        if options is None:
            log.warning("GUID_OPTIONS not readable: assuming 0, SET_ATTITUDE_TARGET thrust = %s",
                        semantics.value)
        else:
            speed_up = await self.read_renamed(names.ARDUPILOT_CLIMB_UP, ClimbRateLimits().speed_up)
            speed_down = await self.read_renamed(names.ARDUPILOT_CLIMB_DOWN,
                                                 ClimbRateLimits().speed_down)
            self.climb_limits = ClimbRateLimits.from_speeds(speed_up, speed_down)
            log.info("GUID_OPTIONS = %d: SET_ATTITUDE_TARGET thrust = %s", round(options), semantics.value)
        if semantics is ThrustSemantics.CLIMB_RATE:
            log.info("climb-rate limits %.2f m/s up, %.2f m/s down",
                     self.climb_limits.speed_up, self.climb_limits.speed_down)
        self.thrust_semantics = semantics
        return semantics

    async def read_renamed(self, candidates, fallback: float) -> float | None:
        """A parameter under its generation's name first, then the other (SI units)."""
        found = await read_first(self.link, self.vehicle.params, self.autopilot,
                                 names.ordered(candidates, self.version), clock=self.clock,
                                 bytewise=self.bytewise)
        if found is None:
            log.warning("%s: not present on the vehicle: using %g", names.described(candidates),
                        fallback)
            return None
        name, value = found
        log.info("%s = %g %s read (%g in SI)", name.name, value / name.to_si, name.unit, value)
        return value

    def take_rate_gains(self, values: dict[str, float]) -> tuple[float, float, float]:
        """The autopilot's rate-loop P gains for the rates encoder, from the parameters read
        (``values``: name -> value, absent names missing); the config overrides them, warned."""
        params = names.RATE_LOOP_P[self.profile.name]
        configured = self.profile.rate_loop_p(self.config.output)
        read = [values.get(name) for name in params]
        shown = ", ".join(f"{n} = {'absent' if v is None else f'{v:g}'}" for n, v in zip(params, read))
        if self.config.output.rate_loop_p_from_file:
            log.warning("rates mode: the config's rate-loop P %s overrides the vehicle's (%s)",
                        "/".join(f"{p:g}" for p in configured), shown)
            gains = configured
        else:
            gains = tuple(c if v is None or not math.isfinite(v) or v <= 0 else float(v)
                          for c, v in zip(configured, read))
            missing = [n for n, v in zip(params, read) if v is None]
            (log.warning if missing else log.info)(
                "rates mode: rate-loop P %s read from the vehicle (%s)%s",
                "/".join(f"{p:g}" for p in gains), shown,
                f"; not present: {', '.join(missing)}, using the config's default" if missing else "")
        self.rate_loop_p = gains
        return gains

    async def certify_rate_loop(self) -> None:
        """Read the vehicle's rate loop (every parameter at once, its P gains included), set the
        encoder's P from it, and certify the gains through it
        (:mod:`ni_mav.service.rate_loop_check`)."""
        flavour = self.profile.name
        wanted = rate_loop_param_names(flavour)
        values = await asyncio.gather(*(self.read(name) for name in wanted))
        self.rate_loop_values = {n: v for n, v in zip(wanted, values) if v is not None}
        self.rate_loop_read_at = self.clock()
        self.take_rate_gains(self.rate_loop_values)
        loop = rate_loop_from_params(flavour, self.rate_loop_values)
        log.info("%s", describe_reading(loop))
        from_file = self.config.output.rate_loop_p_from_file
        rate_p = encoder_rate_p(loop, self.rate_loop_p, from_file)
        if not from_file and not np.allclose(rate_p, self.rate_loop_p):
            scaled = "PX4 scales its rate P by MC_*RATE_K: " if flavour == "px4" else ""
            log.info("rates mode: %sthe encoder divides by K P = %s", scaled,
                     "/".join(f"{p:g}" for p in rate_p))
        self.rate_loop, self.rate_loop_p = loop, rate_p
        check_rates_gains(self.config, self.airframe, loop, rate_p)   # ConfigError: refused

    def rate_loop_change(self) -> str | None:
        """``"NAME old -> new"`` when the autopilot has announced (PARAM_VALUE, which it broadcasts
        on every change) a rate-loop value other than the one certified; None otherwise."""
        if self.rate_loop_read_at is None:
            return None
        for name, value in self.rate_loop_values.items():
            answer = self.vehicle.params.since(name, self.rate_loop_read_at)
            if answer is None:
                continue
            new = answer.decoded(self.bytewise)
            if not math.isclose(new, value, rel_tol=1e-6, abs_tol=1e-9):
                return f"{name} {value:g} -> {new:g}"
        return None

    async def request_interval(self, message_id: int, rate_hz: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL, retried until a COMMAND_ACK; True if accepted."""
        command = eng.message_interval_command(self.link.mav, self.autopilot, message_id, rate_hz)
        for _attempt in range(ACK_RETRIES):
            sent_at = self.clock()
            self.link.send(command)
            while self.clock() - sent_at < ACK_TIMEOUT_S:
                ack = self.vehicle.ack_since(eng.MAV_CMD_SET_MESSAGE_INTERVAL, sent_at)
                if ack is not None:
                    return ack.accepted
                await asyncio.sleep(POLL_S)
        log.warning("no COMMAND_ACK for SET_MESSAGE_INTERVAL(%d) after %d tries", message_id, ACK_RETRIES)
        return False

    async def measure_attitude_rate(self, start_count: int, start: float) -> float:
        """ATTITUDE messages per second since ``start`` [Hz], over at least
        :data:`RATE_MEASURE_S` (the parameter reads ran meanwhile)."""
        await asyncio.sleep(max(0.0, start + RATE_MEASURE_S - self.clock()))
        return (self.vehicle.attitude_count - start_count) / (self.clock() - start)
