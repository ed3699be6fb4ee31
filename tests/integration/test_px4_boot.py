"""PX4's boot and companion-link messages, as the real v1.13 SITL does them, over real UDP.

PX4's SITL boots on the ground in MANUAL and denies arming for about 12 s ("Preflight: GPS fix
too low"; "Arming denied! manual control lost" in MANUAL without RC) until it switches itself to
AUTO.LOITER; it says "Connection to mission computer lost" COM_OBC_LOSS_T after the companion's
last HEARTBEAT and "Onboard controller regained" when it is back.
"""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import PX4_COMPANION_SETUP, mavlink_client, running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
PREFLIGHT_S = 3.0


def drain_texts(client, texts: list) -> None:
    while (message := client.recv_match(blocking=False)) is not None:
        if message.get_type() == "STATUSTEXT":
            texts.append((time.monotonic(), message.text))


def test_arm_true_waits_out_the_preflight_checks_and_engages_on_the_ground():
    config = DEFAULT.with_overrides(engage=replace(DEFAULT.engage, arm=True))
    params = {**PX4_COMPANION_SETUP, "SITL_PREFLIGHT_S": PREFLIGHT_S}
    texts: list = []
    with running_sitl(start="ground", params=params, truth_log=False) as vehicle:
        gcs = mavlink_client(vehicle.gcs_url)
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        flight = fly(config, vehicle.companion_url, timeout=30,
                     on_poll=lambda s: drain_texts(gcs, texts),
                     until=lambda s: engaged_for(s) > 1.0)
    assert flight.reason == "condition met", flight.service.machine.history
    said = [text for _, text in texts]
    assert "Preflight: GPS fix too low" in said
    assert flight.service.counters.requests >= 3        # denied arming, retried, then OFFBOARD
    active = next(t for t in flight.service.machine.history if t.new is State.ACTIVE)
    started = flight.service.machine.history[0].time
    print(f"measured: ground boot, preflight {PREFLIGHT_S:g} s: ACTIVE {active.time - started:.2f} s "
          f"after the first HEARTBEAT, {flight.service.counters.requests} requests")
    assert active.time - started >= PREFLIGHT_S - 1.5


def test_mission_computer_lost_and_regained_are_announced():
    # 1.5 s, not 1 s: the companion's HEARTBEAT comes at 1 Hz, so a 1 s timeout would be missed
    # by any millisecond of scheduling delay (PX4's default is 5 s).
    params = {**PX4_COMPANION_SETUP, "COM_OBC_LOSS_T": 1.5}
    texts: list = []
    with running_sitl(params=params, truth_log=False) as vehicle:
        gcs = mavlink_client(vehicle.gcs_url)
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        first = fly(DEFAULT, vehicle.companion_url, timeout=20,
                    on_poll=lambda s: drain_texts(gcs, texts), until=lambda s: engaged_for(s) > 0.5)
        stopped = time.monotonic()
        while time.monotonic() < stopped + 4.0 and not any(
                "mission computer lost" in text for _, text in texts):
            time.sleep(0.05)
            drain_texts(gcs, texts)
        lost = next((at for at, text in texts if text == "Connection to mission computer lost"),
                    None)
        second = fly(DEFAULT, vehicle.companion_url, timeout=20,
                     on_poll=lambda s: drain_texts(gcs, texts), until=lambda s: engaged_for(s) > 0.2)
    assert first.reason == "condition met" and second.reason == "condition met"
    assert lost is not None, texts
    print(f"measured: 'Connection to mission computer lost' {lost - stopped:.2f} s after the "
          "service stopped (COM_OBC_LOSS_T 1.5 s)")
    assert 0.5 < lost - stopped < 3.0
    assert "Onboard controller regained" in [text for _, text in texts]
