"""Normal traffic of real autopilots is not counted as a link fault (over real UDP, real SITL).

PX4 (with ``-f``) and ArduPilot forward a ground station's HEARTBEAT onto the companion link, and
PX4 sends LINK_NODE_STATUS (id 8, absent from pymavlink's dialects) every second. Those land in
``forwarded`` and ``not_in_dialect``; ``foreign`` and ``unknown`` stay 0 on a good wire.
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config, rates_config_path
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import mavlink_client, running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())


def fly_with_a_gcs(autopilot: str, seconds: float):
    """Fly ``seconds`` while a ground station on the SITL's other link beats at 1 Hz."""
    # [output] mode = "auto"; on ArduPilot (rates) with the gains certified on its rate loop
    config = DEFAULT if autopilot == "px4" else DEFAULT.with_overrides(
        controller=load_config(rates_config_path("ardupilot")).controller)
    with running_sitl(autopilot=autopilot, truth_log=False) as vehicle:
        gcs = mavlink_client(vehicle.gcs_url)
        assert gcs.wait_heartbeat(timeout=10) is not None
        beats = {"next": 0.0}

        def beat(_service) -> None:
            now = time.monotonic()
            if now >= beats["next"]:
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                beats["next"] = now + 1.0
            while gcs.recv_match(blocking=False) is not None:
                pass

        flight = fly(config, vehicle.companion_url, timeout=30, on_poll=beat,
                     until=lambda s: engaged_for(s) > seconds)
    assert flight.reason == "condition met", flight.service.machine.history
    return flight.service.link.counters


def test_px4_forwarded_heartbeat_and_link_node_status_are_not_faults():
    counters = fly_with_a_gcs("px4", 3.0)
    print(f"measured: PX4 link counters: {counters.summary()}")
    assert counters.forwarded >= 3 and counters.not_in_dialect >= 3
    assert counters.foreign == 0 and counters.unknown == 0 and counters.bad_crc == 0
    assert counters.send_failed == 0


def test_ardupilot_forwarded_heartbeat_is_not_a_fault():
    counters = fly_with_a_gcs("ardupilot", 3.0)
    print(f"measured: ArduPilot link counters: {counters.summary()}")
    assert counters.forwarded >= 3 and counters.not_in_dialect == 0
    assert counters.foreign == 0 and counters.unknown == 0 and counters.bad_crc == 0
    assert counters.send_failed == 0
