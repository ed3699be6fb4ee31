"""Non-blocking serial transport: ``termios`` raw mode, ``os.read`` from ``loop.add_reader``.

No dependency (pyserial is not needed): the port is opened ``O_NONBLOCK``, set to raw 8N1 at the
requested baud rate, and read whenever the event loop reports it readable. Writes never block:
what the kernel does not take at once waits in a small bounded buffer flushed by
``loop.add_writer``; when that buffer is full, new packets are refused (the fixed-rate loop sends a
fresh command next period, so queueing stale ones would only add latency).

An unplugged device (a USB adapter pulled: reads fail with EIO, the device node disappears) is
closed, and the path is opened again every :data:`REOPEN_INTERVAL_S` until the device is back
(udev gives a replugged adapter the same ``/dev/serial/by-id/...`` name; a pty's stable name does
the same in the SITL). While it is away, :attr:`SerialTransport.down` is true: the service fails
safe on it, and configures the autopilot again once it is back.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import termios
import time
import tty

from ni_mav.link.address import Endpoint
from ni_mav.link.udp import DataCallback

log = logging.getLogger(__name__)

READ_SIZE = 4096
#: Pending output bytes beyond which new packets are refused (~40 ms at 921600 baud).
MAX_PENDING = 4096
#: How often a lost device is looked for again [s].
REOPEN_INTERVAL_S = 0.5


def _baud_constant(baud: int) -> int:
    try:
        return getattr(termios, f"B{baud}")
    except AttributeError:
        raise ValueError(f"unsupported serial baud rate {baud}") from None


def configure_raw(fd: int, baud: int) -> None:
    """Put a tty into raw 8N1 mode at ``baud`` [bit/s], no flow control."""
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    speed = _baud_constant(baud)
    attrs[2] = (attrs[2] | termios.CLOCAL | termios.CREAD) & ~termios.CRTSCTS
    attrs[4] = speed  # ispeed
    attrs[5] = speed  # ospeed
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class SerialTransport:
    """A serial port (or pty) read and written without blocking the event loop.

    Attributes
    ----------
    down : bool
        The device is gone (unplugged) and is being looked for again.
    reconnects : int
        Times it came back.
    """

    whole_packets = False

    def __init__(self, endpoint: Endpoint, fd: int, on_data: DataCallback) -> None:
        self.endpoint = endpoint
        self.peer = endpoint.device
        self._fd: int | None = fd
        self._on_data = on_data
        self._pending = bytearray()
        self._loop = asyncio.get_running_loop()
        self._closed = False
        self.down = False
        self.reconnects = 0
        self._loop.add_reader(fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, READ_SIZE)
        except BlockingIOError:
            return
        except OSError as exc:  # device unplugged (EIO, ENODEV)
            self._lost(exc)
            return
        if not data:
            # A hang-up: the poll keeps reporting the descriptor readable and every read returns
            # nothing (a pty whose other end closed), so waiting on it would spin.
            self._lost(OSError(errno.EIO, "hang-up: end of file"))
            return
        self._on_data(data, self.peer, time.monotonic())

    def _lost(self, exc: OSError) -> None:
        """Close the dead descriptor and look for the device again."""
        log.warning("serial %s: lost (%s); opening it again every %g s", self.peer, exc,
                    REOPEN_INTERVAL_S)
        self._release()
        self.down = True
        self._loop.call_later(REOPEN_INTERVAL_S, self._reopen)

    def _reopen(self) -> None:
        if self._closed:
            return
        try:
            fd = open_raw(self.endpoint)
        except (OSError, termios.error, ValueError):
            self._loop.call_later(REOPEN_INTERVAL_S, self._reopen)
            return
        self._fd, self.down = fd, False
        self.reconnects += 1
        self._loop.add_reader(fd, self._readable)
        log.warning("serial %s: back (opened again)", self.peer)

    def _release(self) -> None:
        if self._fd is None:
            return
        self._loop.remove_reader(self._fd)
        self._loop.remove_writer(self._fd)
        self._pending.clear()
        try:
            os.close(self._fd)
        except OSError:
            pass
        self._fd = None

    def set_peer(self, addr) -> None:
        """Nothing to do: a serial line has exactly one peer."""

    def send(self, data: bytes) -> bool:
        """Write one packet without blocking; False when the output buffer is full."""
        if self._closed or self._fd is None or len(self._pending) + len(data) > MAX_PENDING:
            return False
        if self._pending:
            self._pending += data
            return True
        try:
            written = os.write(self._fd, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            log.debug("serial %s: write failed (%s)", self.peer, exc)
            if exc.errno in (errno.EIO, errno.ENXIO, errno.ENODEV):
                self._lost(exc)
            return False
        if written < len(data):
            self._pending += data[written:]
            self._loop.add_writer(self._fd, self._flush)
        return True

    def _flush(self) -> None:
        try:
            written = os.write(self._fd, self._pending)
        except BlockingIOError:
            return
        except OSError:
            written = len(self._pending)  # the line is gone; drop what was waiting
        del self._pending[:written]
        if not self._pending:
            self._loop.remove_writer(self._fd)

    def close(self) -> None:
        """Stop reading and close the device."""
        if self._closed:
            return
        self._closed = True
        self._release()


def open_raw(endpoint: Endpoint) -> int:
    """``endpoint.device`` opened non-blocking and set raw at ``endpoint.baud``; its descriptor."""
    fd = os.open(endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        configure_raw(fd, endpoint.baud)
    except (termios.error, ValueError):
        os.close(fd)
        raise
    return fd


async def open_serial(endpoint: Endpoint, on_data: DataCallback) -> SerialTransport:
    """Open ``endpoint.device`` raw at ``endpoint.baud``; ``on_data(data, device, t_arrival)``."""
    return SerialTransport(endpoint, open_raw(endpoint), on_data)
