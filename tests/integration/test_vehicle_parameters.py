"""Parameters as the real autopilots name them, read over real UDP from ``ni-mav-sitl``.

ArduCopter 4.8.0-dev renamed WPNAV_SPEED_UP/DN (cm/s) to WP_SPD_UP/DN (m/s) and answers a read of
a name it does not have with PARAM_ERROR; 4.5 has the old names and says nothing. The service
must read either, never wait out retries for a name that is gone, take the rate-loop gains from
the vehicle, and reach ACTIVE within 2 s of starting.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config, rates_config_path
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import mavlink_client, running_sitl, wait_message

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
RATES = DEFAULT.with_overrides(output=replace(DEFAULT.output, mode="rates"))
#: ArduPilot flies rates with the gains certified on its rate loop (the default config's are not).
ARDUPILOT = load_config(rates_config_path("ardupilot"))
START_TO_ACTIVE_S = 2.0


def active_after(flight) -> float:
    """Seconds from the autopilot's first HEARTBEAT (CONNECTING -> CONFIGURING) to the first
    ACTIVE (service clock). Before it, on ``udpin`` the service cannot speak first and waits for
    the autopilot's first packet; on a serial link or PX4's UDP streams its REQUEST_MESSAGE for
    HEARTBEAT makes that wait a round trip."""
    history = flight.service.machine.history
    started = history[0].time
    return next(t.time for t in history if t.new is State.ACTIVE) - started


def test_ardupilot_48_answers_an_unknown_read_with_param_error():
    with running_sitl(autopilot="ardupilot", truth_log=False,
                      extra_args=["--ardupilot-version", "4.8"]) as vehicle:
        client = mavlink_client(vehicle.gcs_url)
        assert client.wait_heartbeat(timeout=10) is not None
        client.mav.param_request_read_send(1, 1, b"WPNAV_SPEED_UP", -1)
        error = wait_message(client, "PARAM_ERROR", 3.0)
        client.mav.param_request_read_send(1, 1, b"WP_SPD_UP", -1)
        value = wait_message(client, "PARAM_VALUE", 3.0, lambda m: m.param_id == "WP_SPD_UP")
    assert error is not None and error.param_id == "WPNAV_SPEED_UP"
    assert error.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert value is not None and value.param_value == pytest.approx(2.5)


@pytest.mark.parametrize("version, speed_line", [
    ("4.8", "WP_SPD_UP = 2.5 m/s read"), ("4.5", "WPNAV_SPEED_UP = 250 cm/s read")])
def test_ardupilot_renamed_parameters_and_rate_gains_are_read(version, speed_line, caplog):
    with caplog.at_level("INFO"):
        with running_sitl(autopilot="ardupilot", truth_log=False,
                          params={"ATC_RAT_YAW_P": 0.3},
                          extra_args=["--ardupilot-version", version]) as vehicle:
            flight = fly(ARDUPILOT, vehicle.companion_url, timeout=20,
                         until=lambda s: engaged_for(s) > 0.5)
    assert flight.reason == "condition met", flight.service.machine.history
    text = caplog.text
    assert speed_line in text and "not present" not in text
    assert "rate-loop P 0.135/0.135/0.3 read from the vehicle" in text
    assert tuple(flight.service.encoder.rate_p) == pytest.approx((0.135, 0.135, 0.3), abs=1e-6)
    assert "no PARAM_VALUE" not in text
    elapsed = active_after(flight)
    print(f"measured: ArduCopter {version}: start -> ACTIVE {elapsed:.2f} s")
    assert elapsed < START_TO_ACTIVE_S


def test_px4_start_to_active_and_rate_gains(caplog):
    with caplog.at_level("INFO"):
        with running_sitl(truth_log=False, params={"COM_RCL_EXCEPT": 4,
                                                   "MC_ROLLRATE_P": 0.12}) as vehicle:
            flight = fly(RATES, vehicle.companion_url, timeout=20,
                         until=lambda s: engaged_for(s) > 0.5)
    assert flight.reason == "condition met", flight.service.machine.history
    assert "rate-loop P 0.12/0.15/0.2 read from the vehicle" in caplog.text
    elapsed = active_after(flight)
    print(f"measured: PX4 v1.13: start -> ACTIVE {elapsed:.2f} s")
    assert elapsed < START_TO_ACTIVE_S


def test_a_configured_rate_gain_overrides_the_vehicle_with_a_warning(caplog):
    config = RATES.with_overrides(output=replace(RATES.output, rate_loop_p=(0.2, 0.2, 0.25),
                                                 rate_loop_p_from_file=True))
    with caplog.at_level("INFO"):
        with running_sitl(truth_log=False) as vehicle:
            flight = fly(config, vehicle.companion_url, timeout=20,
                         until=lambda s: engaged_for(s) > 0.2)
    assert flight.reason == "condition met", flight.service.machine.history
    warning = next(r for r in caplog.records if "overrides the vehicle's" in r.getMessage())
    assert warning.levelname == "WARNING" and "MC_ROLLRATE_P = 0.15" in warning.getMessage()
    assert tuple(flight.service.encoder.rate_p) == (0.2, 0.2, 0.25)


@pytest.mark.parametrize("autopilot, args, flown", [
    ("px4", [], "actuator"), ("px4", ["--px4-version", "1.15"], "rates"),
    ("ardupilot", [], "rates")])
def test_auto_output_mode_follows_the_autopilot(autopilot, args, flown, caplog):
    assert DEFAULT.output.mode == "auto"
    with caplog.at_level("INFO"):
        with running_sitl(autopilot=autopilot, truth_log=False, extra_args=args) as vehicle:
            config = DEFAULT if autopilot == "px4" else DEFAULT.with_overrides(
                controller=ARDUPILOT.controller)        # "auto" flies rates on ArduPilot
            flight = fly(config, vehicle.companion_url, timeout=20,
                         until=lambda s: engaged_for(s) > 0.5)
    assert flight.reason == "condition met", flight.service.machine.history
    assert f'[output] mode = "auto": {flown} (' in caplog.text
    assert flight.service.encoder.mode == flown
    assert flight.report.loop["failsafes"] == 0


def test_px4_v115_mode_change_is_learnt_from_current_mode():
    """v1.15 streams CURRENT_MODE the moment its navigation state changes: a ground station's
    switch to AUTO.LOITER ends ACTIVE within a round trip, not at the next HEARTBEAT."""
    from ni_mav.service.testing import engaged_for as engaged

    with running_sitl(truth_log=False, extra_args=["--px4-version", "1.15"]) as vehicle:
        gcs = mavlink_client(vehicle.gcs_url)
        assert gcs.wait_heartbeat(timeout=10) is not None
        switched = {}

        def switch(service) -> None:
            if "at" not in switched and engaged(service) > 1.0:
                gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3,
                                          0, 0, 0, 0)
                switched["at"] = service.clock()
            while gcs.recv_match(blocking=False) is not None:
                pass

        flight = fly(RATES, vehicle.companion_url, timeout=20, on_poll=switch,
                     until=lambda s: "at" in switched and s.state is State.STANDBY)
    assert flight.reason == "condition met", flight.service.machine.history
    left = next(t for t in flight.service.machine.history
                if t.old is State.ACTIVE and t.new is State.STANDBY)
    assert "from CURRENT_MODE" in left.reason and "AUTO.LOITER" in left.reason
    assert flight.service.vehicle.current_mode_reports >= 2
    delay = left.time - switched["at"]
    print(f"measured: PX4 v1.15 mode change to the service's STANDBY: {1000 * delay:.0f} ms")
    assert delay < 0.1
