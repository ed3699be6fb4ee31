"""Hostile and unusual links against the real SITL: spoofers, garbage, signing, a serial pty."""

from __future__ import annotations

import random
import socket
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config
from ni_mav.link.signing import enable_signing
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

CONFIG = load_config(default_config_path())
KEY = bytes(range(100, 132))


class Intruder:
    """Sends datagrams to the service's port from a socket of its own."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.address = ("127.0.0.1", port)
        self.sent = {"foreign": 0, "garbage": 0, "unsigned": 0}
        self.rng = random.Random(7)

    def send(self, data: bytes, kind: str) -> None:
        self.sock.sendto(data, self.address)
        self.sent[kind] += 1

    def spoof(self, system: int, component: int) -> None:
        """A wild attitude and a HOLD heartbeat, from another system or component."""
        mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.send(mav.attitude_encode(1, 1.2, -0.9, 3.0, 0.0, 0.0, 0.0).pack(mav), "foreign")
        self.send(mav.heartbeat_encode(2, 12, 129, 0x04030000, 4).pack(mav), "foreign")

    def garbage(self) -> None:
        blob = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 120)))
        self.send(b"\xfd" + blob if self.rng.random() < 0.5 else blob, "garbage")

    def unsigned_autopilot(self) -> None:
        """What an attacker without the key would send: the autopilot's identity, unsigned."""
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.send(mav.attitude_encode(1, 1.2, -0.9, 3.0, 0.0, 0.0, 0.0).pack(mav), "unsigned")
        self.send(mav.heartbeat_encode(2, 12, 129, 0, 4).pack(mav), "unsigned")

    def wrongly_signed_autopilot(self) -> None:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        enable_signing(mav, bytes(32), require_signed=True)
        self.send(mav.heartbeat_encode(2, 12, 129, 0, 4).pack(mav), "unsigned")


def attack_while_active(intruder: Intruder, actions):
    """``on_poll`` hook: once ACTIVE, run every action each poll (50 Hz) for about 2 s."""
    def on_poll(service):
        if service.state is State.ACTIVE and 0.3 < engaged_for(service) < 2.3:
            for action in actions:
                action()
    return on_poll


def fly_and_attack(config, vehicle, actions):
    port = int(vehicle.companion_url.rsplit(":", 1)[1])
    intruder = Intruder(port)
    flight = fly(config, vehicle.companion_url, timeout=40,
                 until=lambda s: engaged_for(s) > 3.0,
                 on_poll=attack_while_active(intruder, [getattr(intruder, a) if isinstance(a, str)
                                                        else a(intruder) for a in actions]))
    return flight, intruder


def assert_flew_undisturbed(flight):
    history = flight.service.machine.history
    sequence = [t.new for t in history]
    assert flight.reason == "condition met", history
    assert sequence.count(State.ACTIVE) == 1 and State.FAILSAFE not in sequence, (history, flight.report)
    assert flight.report.loop["substituted"] == 0


def assert_counted(counted: int, sent: int):
    """Every datagram sent was counted; the kernel may drop a few if the loop was starved."""
    assert 0.95 * sent <= counted <= sent, (counted, sent)


def test_spoofed_systems_and_garbage_are_ignored_and_counted():
    with running_sitl() as vehicle:
        flight, intruder = fly_and_attack(CONFIG, vehicle, [
            lambda i: (lambda: i.spoof(2, 1)),      # another vehicle
            lambda i: (lambda: i.spoof(1, 154)),    # another component of ours (a gimbal)
            lambda i: (lambda: i.spoof(255, 190)),  # a ground station
            "garbage"])
    assert_flew_undisturbed(flight)
    counters = flight.report.link
    assert intruder.sent["foreign"] > 150 and intruder.sent["garbage"] > 30
    # Each intruder announces itself with a HEARTBEAT, so after its first one its traffic counts
    # as another node's (forwarded); either way it is ignored.
    assert_counted(counters["foreign"] + counters["forwarded"], intruder.sent["foreign"])
    assert counters["bad_crc"] >= intruder.sent["garbage"] * 0.9
    assert counters["dropped"] == 0
    # The spoofed wild attitude never reached the controller: the tilt stayed small.
    assert flight.service.vehicle.attitude.euler[0] < 0.2


def test_signing_required_ignores_unsigned_traffic(tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_bytes(KEY)
    config = CONFIG.with_overrides(link=replace(CONFIG.link, signing_key_file=key_file,
                                                require_signed=True))
    with running_sitl(signing_key=KEY) as vehicle:
        flight, intruder = fly_and_attack(config, vehicle, ["unsigned_autopilot",
                                                            "wrongly_signed_autopilot"])
    assert_flew_undisturbed(flight)
    counters = flight.report.link
    assert intruder.sent["unsigned"] > 100
    assert_counted(counters["unsigned_rejected"], intruder.sent["unsigned"])
    assert counters["received"] > 1000  # the SITL's signed traffic got through


def test_serial_link_through_the_sitl_pty():
    with running_sitl(pty=True) as vehicle:
        flight = fly(CONFIG, f"{vehicle.pty_path}:921600", timeout=40,
                     until=lambda s: engaged_for(s) > 2.0)
    assert_flew_undisturbed(flight)
    assert flight.report.attitude_rate_hz > 0.9 * CONFIG.loop.rate_hz
    assert flight.report.link["bad_crc"] == 0


class Twin:
    """A second companion with the service's own ids (1/191) on the SITL's ground-station link:
    the SITL forwards its HEARTBEAT to the service's link, as PX4's forwarding does."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=191)
        self.conn.mav.seq = 100
        self.sent = 0
        self.last = 0.0

    def poll(self, now: float) -> None:
        """HEARTBEAT at 5 Hz, and keep the link's receive buffer drained."""
        while self.conn.recv_msg() is not None:
            pass
        if now - self.last >= 0.2:
            self.conn.mav.heartbeat_send(18, 8, 0, 0, 4)
            self.sent, self.last = self.sent + 1, now


def test_a_second_companion_with_the_same_ids_stops_the_flight_until_it_is_gone():
    with running_sitl() as vehicle:
        twin = Twin(vehicle.gcs_url)
        window = {}

        def on_poll(service):
            now = service.clock()
            if service.state is State.ACTIVE and "start" not in window and engaged_for(service) > 1.0:
                window["start"] = now
            if "start" in window and now - window["start"] < 2.0:
                twin.poll(now)
            elif "start" in window:
                window.setdefault("end", now)

        flight = fly(CONFIG, vehicle.companion_url, timeout=60, on_poll=on_poll,
                     until=lambda s: "end" in window and s.state is State.ACTIVE)
    history = flight.service.machine.history
    sequence = [t.new for t in history]
    assert flight.reason == "condition met", history
    assert twin.sent >= 8
    failsafe = sequence.index(State.FAILSAFE)
    assert "second companion" in history[failsafe].reason
    assert history[failsafe].time - window["start"] < 1.0          # at its first HEARTBEAT
    back = [t for t in history[failsafe:] if t.new is State.ACTIVE][0]
    # Not while it talks: the fault lasts a heartbeat timeout (3 s) after its last HEARTBEAT.
    assert back.time >= window["end"] + CONFIG.safety.heartbeat_timeout
    assert flight.report.loop["engagements"] == 2
