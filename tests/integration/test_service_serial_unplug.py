"""A serial cable pulled in flight and plugged in again: the real service on a real pty.

The SITL's ``unplug`` fault closes the pty (the service's reads fail with EIO, as when a USB
adapter is pulled) and, after the outage, opens a new one under the same stable name (as udev's
``/dev/serial/by-id/...``), which is what the service was given. The service must fail safe at
once, open the device again when it is back, configure the autopilot again (a replugged USB link
may have lost its stream rates), and re-engage only through the normal, safe path."""

from __future__ import annotations

import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.service.safety import Fault
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

CONFIG = load_config(default_config_path())
UNPLUG_AT_S, UNPLUG_S = 9.0, 2.0        # SITL time; the service engages about 4 s after its start


def test_a_serial_device_pulled_in_flight_fails_safe_and_comes_back(tmp_path):
    name = tmp_path / "ttyNIMAV"
    with running_sitl(extra_args=["--link", f"serial=pty:{name}"],
                      faults=[f"unplug@{UNPLUG_AT_S:g}+{UNPLUG_S:g}:serial"]) as vehicle:
        flight = fly(CONFIG, f"{name}:921600", timeout=60,
                     until=lambda s: s.link.reconnects >= 1 and s.state is State.ACTIVE
                     and engaged_for(s) > 1.0)
        output = "\n".join(vehicle.output)
    history = flight.service.machine.history
    sequence = [t.new for t in history]
    assert flight.reason == "condition met", (history, flight.report.lines())
    assert "serial: unplugged" in output and "(plugged in again)" in output
    failsafe = sequence.index(State.FAILSAFE)
    assert sequence[:failsafe].count(State.ACTIVE) == 1                     # engaged, then pulled
    assert Fault.DEVICE_LOST.value in history[failsafe].reason
    configured = sequence.index(State.CONFIGURING, failsafe)                  # configured again
    assert State.ACTIVE in sequence[configured:] and flight.report.loop["engagements"] == 2
    assert State.ACTIVE not in sequence[failsafe:configured]
    assert flight.service.link.reconnects == 1
    assert flight.report.loop["substituted"] == 0
