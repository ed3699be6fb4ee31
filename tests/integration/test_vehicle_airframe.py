"""The vehicle's mixer and hover throttle, read over real UDP from ``ni-mav-sitl``.

The SITL mixes with the emulated autopilot's own table (PX4 v1.13: the ``SYS_AUTOSTART``
airframe's mixer; v1.15: its ``CA_ROTOR*`` allocator; ArduCopter: ``FRAME_TYPE``) and reports
the hover throttle the autopilot has learnt of the true vehicle. The service must refuse an
airframe file whose frame the vehicle does not mix for, fly a vehicle whose table couples yaw
into roll (PX4's quad_w on jMAVSim's square iris), and hover on the vehicle's hover throttle.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from ni_mav.config import ScriptStep, default_airframe_path, default_config_path, load_config
from ni_mav.records import read_loop_csv
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.config import default_sitl_config_path
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
AIRFRAMES = default_airframe_path().parent
IRIS = Airframe.from_toml(AIRFRAMES / "iris.toml")


def refused(config, **sitl) -> str:
    """Fly ``config`` against a SITL started with ``sitl``; the refusal's text (must refuse)."""
    with running_sitl(truth_log=False, **sitl) as vehicle:
        flight = fly(config, vehicle.companion_url, timeout=30, until=lambda s: s.error is not None)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.service.machine.history[-1].new is State.STOPPED
    assert State.ACTIVE not in {t.new for t in flight.service.machine.history}
    return str(flight.service.error)


def scaled_gains(controller, airframe: Airframe):
    """The F450 gains moved to another inertia: kp, gamma x r and phi / r (r = I / I_F450) keep
    the closed loop's poles (the torque per radian and per unit of filter state scale together)."""
    ratio = np.asarray(airframe.inertia) / np.asarray(DEFAULT.airframe.inertia)
    gamma = np.asarray(controller.gamma, dtype=float) * ratio[:, None]
    return replace(controller, kp=tuple(np.asarray(controller.kp) * ratio),
                   phi=tuple(np.asarray(controller.phi) / ratio),
                   gamma=tuple(tuple(row) for row in gamma),
                   torque_limit=tuple(airframe.hover_torque_authority))


# ------------------------------------------------------------------ a wrong file is refused
def test_px4_quad_w_vehicle_refuses_a_quad_x_file():
    text = refused(DEFAULT, extra_args=["--airframe", "iris"])
    assert "mixer = 'quad_x'" in text and '"quad_w"' in text
    assert "SYS_AUTOSTART = 10016" in text and "f450.toml" in text


def test_px4_quad_x_vehicle_refuses_a_quad_w_file():
    config = DEFAULT.with_overrides(airframe=IRIS)
    text = refused(config)
    assert "mixer = 'quad_w'" in text and '"quad_x"' in text and "SYS_AUTOSTART = 4001" in text


def test_px4_v115_allocator_geometry_is_checked():
    config = DEFAULT.with_overrides(output=replace(DEFAULT.output, mode="rates"))
    text = refused(config, extra_args=["--airframe", "iris", "--px4-version", "1.15"])
    assert "mixer = 'quad_x'" in text and "CA_ROTORn_PX/PY/KM" in text and '"quad_w"' in text


def test_ardupilot_plus_frame_refuses_an_x_file():
    config = DEFAULT.with_overrides(output=replace(DEFAULT.output, mode="rates"))
    text = refused(config, autopilot="ardupilot", extra_args=["--airframe", "ardupilot-quad"])
    assert "mixer = 'quad_x'" in text and "FRAME_TYPE = 0" in text and '"quad_plus"' in text


# ------------------------------------------------------------------ a right file flies
def test_iris_on_quad_w_holds_pitch_without_yaw_or_roll_error(tmp_path, caplog):
    """PX4's quad_w table on jMAVSim's square iris: one unit of yaw also rolls 0.219 N m. With
    the file saying so, the service undoes the coupling: a -20 deg pitch hold leaves roll and
    yaw where they were (seen on real PX4 + jMAVSim with a faked geometry: a growing 4 Hz
    yaw/roll oscillation; with a quad_x-assuming file: 1.65 deg yaw, 3.1 deg roll)."""
    pitch = math.radians(-20.0)
    reference = replace(DEFAULT.reference, mode="script",
                        script=(ScriptStep(0.0, (0.0, 0.0, 0.0)), ScriptStep(1.0, (0.0, pitch, 0.0))))
    config = DEFAULT.with_overrides(airframe=IRIS, reference=reference,
                                    controller=scaled_gains(DEFAULT.controller, IRIS))
    with caplog.at_level("INFO"):
        with running_sitl(extra_args=["--airframe", "iris"], truth_log=tmp_path / "truth.npz") as vehicle:
            flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                         until=lambda s: engaged_for(s) > 5.0)
    assert flight.reason == "condition met", flight.service.machine.history
    assert "SYS_AUTOSTART = 10016, PX4's quad_w table" in caplog.text
    assert "0.925 / 1.320 / 0.177 N m" in caplog.text and "couples the axes" in caplog.text
    truth = np.load(tmp_path / "truth.npz")
    columns = read_loop_csv(next(p for p in flight.report.records if p.suffix == ".csv"))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    ref_pitch = np.nan_to_num(np.asarray(columns["ref_pitch"], dtype=float))
    t_step = boot[np.flatnonzero(ref_pitch < pitch / 2)[0]]
    t = truth["time_boot_ms"].ravel() / 1000.0
    euler = np.degrees(truth["euler"])
    holding = (t >= t_step + 1.0) & (t <= t_step + 4.0)
    at_step = euler[np.searchsorted(t, t_step)]
    roll_error = np.max(np.abs(euler[holding, 0]))
    yaw_drift = np.max(np.abs(euler[holding, 2] - at_step[2]))
    pitch_error = np.max(np.abs(euler[holding, 1] - math.degrees(pitch)))
    print(f"measured: iris quad_w -20 deg pitch hold: pitch error {pitch_error:.2f} deg, "
          f"roll {roll_error:.2f} deg, yaw drift {yaw_drift:.2f} deg")
    assert pitch_error < 1.0 and roll_error < 0.5 and yaw_drift < 0.5


# ------------------------------------------------------------------ hover thrust
def heavier_vehicle_config(tmp_path, autopilot_lines: str = "") -> str:
    """The default SITL config with the true vehicle 8 % heavier than the airframe file."""
    text = default_sitl_config_path().read_text()
    text = text.replace('file = "airframes/f450.toml"', f'file = "{AIRFRAMES / "f450.toml"}"')
    assert text.count("mass_scale = 1.0 ") == 1
    text = text.replace("mass_scale = 1.0 ", "mass_scale = 1.08", 1)
    path = tmp_path / "sitl-heavy.toml"
    path.write_text(text + autopilot_lines)
    return str(path)


def steps_config(thrust_mode: str = "hover", **sections):
    """+-10 deg roll and pitch steps every 2 s for 20 s, on ``thrust_mode``."""
    angle = math.radians(10.0)
    script = [ScriptStep(0.0, (0.0, 0.0, 0.0))]
    for k in range(10):
        sign = 1.0 if k % 2 == 0 else -1.0
        script.append(ScriptStep(1.0 + 2.0 * k, (sign * angle, 0.0, 0.0) if k % 4 < 2
                                 else (0.0, sign * angle, 0.0)))
    reference = replace(DEFAULT.reference, mode="script", script=tuple(script))
    return DEFAULT.with_overrides(reference=reference,
                                  thrust=replace(DEFAULT.thrust, mode=thrust_mode), **sections)


def height_change_over(flight, truth, seconds: float) -> float:
    columns = read_loop_csv(next(p for p in flight.report.records if p.suffix == ".csv"))
    active = np.asarray(columns["state"]) == "ACTIVE"
    boot = np.asarray(columns["boot_ms"], dtype=float)[active] / 1000.0
    t = truth["time_boot_ms"].ravel() / 1000.0
    window = (t >= boot[0]) & (t <= boot[0] + seconds)
    height = -truth["position"][window, 2]
    assert t[window][-1] - t[window][0] > seconds - 0.5
    return float(np.max(np.abs(height - height[0])))


#: Open-loop "hover" cannot hold height: the torque dither through the rotors' w^2 curve (the
#: motor lag averages sqrt(u), and (mean sqrt u)^2 < mean u) costs ~0.24 % of the thrust here,
#: a 0.15 m/s sink against the drag, with or without a mass error; real PX4 + jMAVSim lost
#: 1.8-2.3 m in 20 s the same way. What the hover throttle decides is whether the error is that
#: (2-3 m in 20 s) or the file's (an 8 % heavier vehicle on m g / f_max falls tens of metres).
OPEN_LOOP_BOUND_M = 4.0
#: ArduCopter's rate loop reads its gyro through INS_GYRO_FILTER (20 Hz), so its D term dithers
#: the motors less than PX4's (measured 1.07 m in 20 s; 6.3 m before the SITL had the filter).
#: Both open-loop tests fly 10 s against half the 20 s bound: the adoption of the vehicle's hover
#: throttle is the point, and 10 s of a wrong one already falls metres.
ARDUPILOT_OPEN_LOOP_BOUND_M = OPEN_LOOP_BOUND_M
#: Open-loop flight time of the two hover-throttle tests [s].
OPEN_LOOP_S = 10.0


def heavier_vehicle_height_change(tmp_path, config, seconds: float = 20.0,
                                  **sitl_options) -> float:
    """Fly ``config`` for ``seconds`` against the 8 % heavier vehicle; the largest height
    change [m] over them."""
    with running_sitl(config=heavier_vehicle_config(tmp_path), truth_log=tmp_path / "truth.npz",
                      **sitl_options) as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=45,
                     until=lambda s: engaged_for(s) > seconds + 0.5)
    assert flight.reason == "condition met", flight.service.machine.history
    return height_change_over(flight, np.load(tmp_path / "truth.npz"), seconds)


def test_px4_hover_uses_mpc_thr_hover_of_a_heavier_vehicle(tmp_path, caplog):
    with caplog.at_level("INFO"):
        change = heavier_vehicle_height_change(tmp_path, steps_config(), seconds=OPEN_LOOP_S)
    assert "hover throttle 0.236 from MPC_THR_HOVER (the airframe file predicts 0.218, +8.0 %)" \
        in caplog.text
    print(f"measured: PX4, 8 % heavier vehicle, {OPEN_LOOP_S:g} s of +-10 deg steps, thrust hover on "
          f"MPC_THR_HOVER: height change {change:.2f} m")
    assert change < OPEN_LOOP_BOUND_M / 2                      # open loop: 10 s, half the 20 s bound


def test_px4_altitude_mode_holds_a_heavier_vehicle_within_half_a_metre(tmp_path):
    # 12 s: the closed altitude loop settles in a few seconds (measured 4-9 cm over 20 s), and
    # the bound is absolute; the open-loop test above keeps its 20 s.
    change = heavier_vehicle_height_change(tmp_path, steps_config("altitude"), seconds=12.0)
    print(f"measured: PX4, 8 % heavier vehicle, 12 s of +-10 deg steps, thrust altitude: "
          f"height change {change:.3f} m")
    assert change < 0.5


#: ArduPilot's body-rate gains: the shipped config certified on ArduCopter's rate loop.
RATES_STEPS = dict(output=replace(DEFAULT.output, mode="rates"),
                   controller=load_config(default_config_path().parent /
                                          "ni-f450-ardupilot.toml").controller)


def test_ardupilot_thrust_semantics_hover_uses_mot_thst_hover(tmp_path, caplog):
    with caplog.at_level("INFO"):
        change = heavier_vehicle_height_change(tmp_path, steps_config(**RATES_STEPS), seconds=OPEN_LOOP_S,
                                               autopilot="ardupilot", params={"GUID_OPTIONS": 8})
    assert "hover throttle 0.236 from MOT_THST_HOVER" in caplog.text
    print(f"measured: ArduCopter (GUID_OPTIONS 8), 8 % heavier vehicle, 10 s of +-10 deg steps, "
          f"thrust hover on MOT_THST_HOVER: height change {change:.2f} m")
    assert change < ARDUPILOT_OPEN_LOOP_BOUND_M / 2            # open loop: 10 s, half the 20 s bound


def test_ardupilot_climb_rate_semantics_hover_holds_within_half_a_metre(tmp_path):
    """ArduCopter's default (GUID_OPTIONS 0): ``hover`` sends 0.5, "hold altitude", and
    ArduCopter's own altitude loop holds it whatever the mass."""
    change = heavier_vehicle_height_change(tmp_path, steps_config(**RATES_STEPS), seconds=12.0,
                                           autopilot="ardupilot")
    print(f"measured: ArduCopter (GUID_OPTIONS 0), 8 % heavier vehicle, 12 s of +-10 deg steps, "
          f"thrust hover (0.5, hold): height change {change:.3f} m")
    assert change < 0.5
