"""MavlinkConnection over a real pty: raw mode, packets split across reads, writes both ways."""

import asyncio
import os
import termios
import tty

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link import IdentityFilter, MavlinkConnection, Source


def test_serial_link_over_a_pty():
    async def scenario():
        master, slave = os.openpty()
        tty.setraw(master)
        connection = MavlinkConnection(f"{os.ttyname(slave)}:921600", IdentityFilter(1, 191, 1, 1))
        await connection.open()
        attrs = termios.tcgetattr(connection.transport._fd)
        assert attrs[4] == termios.B921600 and not attrs[3] & termios.ICANON
        autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        stream = b"".join(autopilot.attitude_encode(i, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(autopilot)
                          for i in range(20))
        for i in range(0, len(stream), 13):  # split packets across reads
            os.write(master, stream[i:i + 13])
            await asyncio.sleep(0.001)
        got = []
        while len(got) < 20:
            got.append(await asyncio.wait_for(connection.receive(), 2.0))
        assert all(r.source is Source.AUTOPILOT for r in got)
        assert [r.message.time_boot_ms for r in got] == list(range(20))
        assert connection.counters.bad_crc == 0
        assert connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        await asyncio.sleep(0.05)
        [reply] = mavlink.MAVLink(None).parse_buffer(os.read(master, 1024))
        assert reply.get_type() == "HEARTBEAT" and reply.get_srcComponent() == 191
        connection.close()
        os.close(master)
        os.close(slave)

    asyncio.run(scenario())


def test_unsupported_baud_rate_is_refused():
    async def scenario():
        master, slave = os.openpty()
        connection = MavlinkConnection(f"{os.ttyname(slave)}:12345", IdentityFilter(1, 191, 1, 1))
        try:
            await connection.open()
        except ValueError as exc:
            assert "12345" in str(exc)
        else:
            raise AssertionError("baud 12345 accepted")
        finally:
            os.close(master)
            os.close(slave)

    asyncio.run(scenario())


def test_a_device_that_goes_away_is_opened_again_by_its_name(tmp_path, monkeypatch):
    """Pulled: the pty closed (reads fail with EIO); plugged in again: a new pty under the same
    stable name. The transport is down meanwhile, then reads the new device."""
    import ni_mav.link.serial as serial

    monkeypatch.setattr(serial, "REOPEN_INTERVAL_S", 0.02)
    name = tmp_path / "ttyUSB"

    def plug():
        master, slave = os.openpty()
        tty.setraw(master)
        if name.is_symlink():
            name.unlink()
        name.symlink_to(os.ttyname(slave))
        return master, slave

    async def scenario():
        master, slave = plug()
        connection = MavlinkConnection(f"{name}:921600", IdentityFilter(1, 191, 1, 1))
        await connection.open()
        os.close(slave)                       # only the service holds the device now
        os.close(master)                      # pulled: the service's reads fail with EIO
        name.unlink()
        for _ in range(50):
            await asyncio.sleep(0.01)
            if connection.device_lost:
                break
        assert connection.device_lost and not connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        await asyncio.sleep(0.1)              # still away: looked for, not found
        assert connection.device_lost and connection.reconnects == 0
        master, slave = plug()
        for _ in range(100):
            await asyncio.sleep(0.01)
            if not connection.device_lost:
                break
        assert not connection.device_lost and connection.reconnects == 1
        autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        os.write(master, autopilot.attitude_encode(7, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0).pack(autopilot))
        received = await asyncio.wait_for(connection.receive(), 2.0)
        assert received.message.time_boot_ms == 7
        connection.close()
        os.close(master)
        os.close(slave)

    asyncio.run(scenario())
