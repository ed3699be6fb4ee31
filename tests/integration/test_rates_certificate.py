"""Rates mode over real UDP: the service certifies its gains through the rate loop the vehicle
reports, and what the certificate refuses is what misbehaves in flight.

ArduCopter's default yaw loop on the F450 is lightly damped; a yaw law of kp 1.2 (the PX4 rates
config's yaw before it was tuned, certified on PX4's loop) drives it unstable. The certificate says so from the parameters the SITL reports, and the flight
shows the limit cycle; the ArduPilot config's gains are certified and settle. On PX4 the
service reads ``MC_*RATE_K`` and divides by ``K P``. A rate loop retuned in flight is certified
again before the law flies it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import ScriptStep, default_config_path, load_config
from ni_mav.errors import ConfigError
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import mavlink_client, running_sitl

pytestmark = pytest.mark.integration

CONFIGS = default_config_path().parent
YAW_STEP = math.radians(20.0)
STEP_AT, FLY_FOR = 1.0, 9.0          # s after engagement: the step, the end of the flight
#: From this long after the step the yaw must have settled (the certified gains settle in ~5 s).
SETTLED_AFTER = 6.0
#: A yaw law (kp [N m/rad], Gamma, phi [rad/(N m)]) certified on PX4's default rate loop and not on
#: ArduCopter's (max |z| 1.008), which limit-cycles there.
CYCLING_YAW = (1.2, 10.0, 5.0)


def with_yaw(config, kp: float, gamma: float, phi: float):
    """``config`` with its yaw gains replaced (Gamma diagonal)."""
    c = config.controller
    gammas = [c.gamma_matrix[i, i] for i in range(3)]
    controller = replace(c, kp=(*c.kp[:2], kp), phi=(*c.phi[:2], phi),
                         gamma=tuple(tuple((gammas[:2] + [gamma])[i] if i == j else 0.0
                                           for j in range(3)) for i in range(3)))
    return config.with_overrides(controller=controller)


def yaw_step_config(path, allow_uncertified: bool = False):
    """``path``'s gains and output mode, a 20 deg yaw step 1 s after engagement."""
    config = load_config(path, certify=False)
    reference = replace(config.reference, mode="script",
                        script=(ScriptStep(0.0, (0.0, 0.0, 0.0)),
                                ScriptStep(STEP_AT, (0.0, 0.0, YAW_STEP))))
    controller = replace(config.controller, allow_uncertified=allow_uncertified)
    return config.with_overrides(reference=reference, controller=controller)


def fly_yaw_step(tmp_path, config, autopilot: str, caplog):
    truth = tmp_path / "truth.npz"
    with caplog.at_level("INFO"):
        # An external attitude 10 ms late, as the SITL gave until it had an estimator: the 83 deg
        # cycle below was measured that way. With the estimator's attitude, about 4 ms old, that
        # marginal yaw (|z| 1.008) does not cycle on ArduCopter (0.2 deg peak to peak).
        with running_sitl(autopilot=autopilot, truth_log=truth,
                          extra_args=("--attitude-source", "external")) as vehicle:
            flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=30,
                         until=lambda s: engaged_for(s) > FLY_FOR)
    assert flight.reason == "condition met", flight.service.machine.history
    data = np.load(truth)
    t = data["time_boot_ms"].ravel() / 1000.0
    yaw = np.unwrap(data["euler"][:, 2])
    late = t >= t[-1] - (FLY_FOR - STEP_AT - SETTLED_AFTER)
    return flight, float(np.degrees(np.ptp(yaw[late])))


def test_a_yaw_certified_on_px4_limit_cycles_on_ardupilot_and_the_certificate_says_so(tmp_path,
                                                                                         caplog):
    config = with_yaw(yaw_step_config(CONFIGS / "ni-f450-ardupilot.toml", allow_uncertified=True),
                      *CYCLING_YAW)
    flight, swing = fly_yaw_step(tmp_path, config, "ardupilot", caplog)
    print(f"measured: ArduCopter SITL, yaw kp 1.2: yaw swings {swing:.1f} deg "
          f"peak to peak {SETTLED_AFTER:g} s after a 20 deg step")
    assert "26 of 26 read" in caplog.text                      # the whole loop from the vehicle
    assert "!!! rates mode: the gains are NOT certified through the vehicle's rate loop (yaw:" \
        in caplog.text
    assert swing > 10.0                                        # a limit cycle, not a settled step


def test_the_ardupilot_config_is_certified_there_and_settles(tmp_path, caplog):
    config = yaw_step_config(CONFIGS / "ni-f450-ardupilot.toml")
    flight, swing = fly_yaw_step(tmp_path, config, "ardupilot", caplog)
    print(f"measured: ArduCopter SITL, ni-f450-ardupilot.toml: yaw swings {swing:.2f} deg peak to "
          f"peak {SETTLED_AFTER:g} s after a 20 deg step")
    assert "rates mode: the gains are certified through the vehicle's rate loop" in caplog.text
    assert swing < 1.0


def test_uncertified_gains_are_refused_before_anything_engages(tmp_path, caplog):
    """The default config's torque-loop gains flown as rates on ArduPilot: refused at configure."""
    config = load_config(default_config_path())
    with caplog.at_level("INFO"):
        with running_sitl(autopilot="ardupilot", truth_log=False) as vehicle:
            flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=20)
    assert flight.reason == "the service stopped by itself"
    error = flight.service.error
    assert isinstance(error, ConfigError) and "certified through the vehicle's rate loop" in str(error)
    assert "configs/ni-f450-ardupilot.toml" in str(error) and "yaw" in str(error)
    assert all(t.new is not State.ACTIVE for t in flight.service.machine.history)


def test_px4_rate_k_is_read_and_divides_the_rate_set_points(tmp_path, caplog):
    config = load_config(CONFIGS / "ni-f450-rates.toml")
    with caplog.at_level("INFO"):
        with running_sitl(truth_log=False, params={"COM_RCL_EXCEPT": 4, "MC_ROLLRATE_K": 0.5,
                                                  "MC_YAWRATE_FF": 0.05},
                          extra_args=["--px4-version", "1.15"]) as vehicle:
            flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=20,
                         until=lambda s: engaged_for(s) > 0.5)
    assert flight.reason == "condition met", flight.service.machine.history
    assert "K 0.5/1/1, FF 0/0/0.05" in caplog.text and "18 of 18 read" in caplog.text
    assert "the encoder divides by K P = 0.075/0.15/0.2" in caplog.text
    assert tuple(flight.service.encoder.rate_p) == pytest.approx((0.075, 0.15, 0.2), rel=1e-6)
    assert "rates mode: the gains are certified through the vehicle's rate loop" in caplog.text


def set_parameter(gcs, name: str, value: float) -> None:
    """PARAM_SET from the ground station; the autopilot broadcasts the new value on every link."""
    gcs.mav.param_set_send(1, 1, name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32)


def test_a_rate_loop_tuned_in_flight_is_certified_again_or_refused(tmp_path, caplog):
    """A ground station changes ATC_RAT_YAW_P mid-flight. 0.3 is certified: the service hands
    back, configures again (the encoder now divides by 0.3) and re-engages. 0.06 is not: it hands
    back and stops, refusing (``run`` would exit 2)."""
    config = load_config(CONFIGS / "ni-f450-ardupilot.toml")
    steps = []

    def tune(service):
        history = service.machine.history
        engagements = sum(t.new is State.ACTIVE for t in history)
        if engaged_for(service) > 1.0 and len(steps) < engagements:
            value = 0.3 if engagements == 1 else 0.06
            set_parameter(gcs, "ATC_RAT_YAW_P", value)
            steps.append(value)

    with caplog.at_level("INFO"):
        with running_sitl(autopilot="ardupilot", truth_log=False) as vehicle:
            gcs = mavlink_client(vehicle.gcs_url)
            assert gcs.wait_heartbeat(timeout=10) is not None
            flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=30, on_poll=tune)
    history = flight.service.machine.history
    print("measured: " + "; ".join(f"{t.old.name} -> {t.new.name}: {t.reason}" for t in history))
    assert flight.reason == "the service stopped by itself", history
    assert steps == [0.3, 0.06]
    failsafes = [t for t in history if t.new is State.FAILSAFE]
    assert len(failsafes) == 2 and all("rate loop changed" in t.reason for t in failsafes)
    assert "ATC_RAT_YAW_P 0.18 -> 0.3 on the vehicle" in caplog.text
    assert sum(t.new is State.ACTIVE for t in history) == 2          # re-engaged once, not twice
    assert flight.service.encoder.rate_p[2] == pytest.approx(0.3, rel=1e-6)
    error = flight.service.error
    assert isinstance(error, ConfigError) and "yaw: the sampled closed loop" in str(error)
