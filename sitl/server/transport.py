"""The SITL's MAVLink links: UDP (``udpout``/``udpin``, spelled as in pymavlink's mavutil), a pty.

A link moves bytes only; the MAVLink codec, streams and faults live in :mod:`sitl.server.mavlink_server`.

* ``udpout:HOST:PORT`` - send to ``HOST:PORT`` from an ephemeral local port and listen on it.
  Like PX4, the destination follows whoever talks to us: valid MAVLink from another address makes
  that address the destination (garbage does not).
* ``udpin:HOST:PORT`` - bind ``HOST:PORT`` and listen; send to whoever last sent valid MAVLink
  (nothing is sent before that, as with mavutil ``udpin``).
* ``pty`` - a pseudo-terminal pair in raw mode; the slave's path (``/dev/pts/N``) is what a
  companion opens as its serial port, at any baud rate.

Each link has a name (``link0``, ``link1``... in command-line order, or ``NAME=URL``) used by the
per-link faults (:mod:`sitl.vehicle.faults`, :mod:`sitl.server.impairment`).

Receiving drains: every time a link's descriptor is readable, and whenever the server calls
:meth:`Link.drain` between physics steps, everything that has arrived is read and handed on, as
PX4's receive thread does (``MavlinkReceiver::run`` in PX4-Autopilot
``src/modules/mavlink/mavlink_receiver.cpp``: its own thread polls the socket and handles each
datagram as it comes, whatever the controllers are doing). asyncio's datagram transport reads
one datagram per event-loop pass instead; behind a busy physics batch the queue then grew by
every set-point sent faster than the passes came, and the companion's commands reached the
motors 60-230 ms late (the 60-minute soak's divergences).
"""

from __future__ import annotations

import asyncio
import os
import socket
import tty
from dataclasses import dataclass
from typing import Callable

from ni_mav.link.address import parse_connection

PTY = "pty"

#: Called with (link, data) for every datagram or chunk of bytes received.
ReceiveCallback = Callable[["Link", bytes], None]
#: Most datagrams one drain reads (a flood must not hold the physics back for ever).
MAX_DRAIN = 1000


@dataclass(frozen=True)
class LinkSpec:
    """One ``--link`` argument, parsed.

    Attributes
    ----------
    name : str
        Link name for faults and log lines.
    kind : str
        ``"udpout"``, ``"udpin"`` or ``"pty"``.
    host : str
        UDP host (empty for the pty).
    port : int
        UDP port (0 for the pty).
    """

    name: str
    kind: str
    host: str = ""
    port: int = 0
    path: str = ""

    @property
    def url(self) -> str:
        """The mavutil-style spelling (``udpout:127.0.0.1:14540``, ``pty``, ``pty:PATH``)."""
        if self.kind == PTY:
            return f"{PTY}:{self.path}" if self.path else PTY
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link_spec(text: str, index: int) -> LinkSpec:
    """Parse ``[NAME=]URL`` where URL is ``udpout:HOST:PORT``, ``udpin:HOST:PORT`` or ``pty``.

    Parameters
    ----------
    text : str
        The argument.
    index : int
        Position among the links; the default name is ``link{index}``.

    Raises
    ------
    ValueError
        For a malformed URL or a serial device (the SITL offers a pty instead).
    """
    name, separator, url = text.partition("=")
    if not separator:
        name, url = f"link{index}", text
    name, url = name.strip(), url.strip()
    if not name.isidentifier():
        raise ValueError(f"bad link name {name!r} in {text!r}: use letters, digits and _")
    if url == PTY:
        return LinkSpec(name, PTY)
    if url.startswith(PTY + ":"):
        path = url[len(PTY) + 1:]
        if not path:
            raise ValueError(f"bad link {text!r}: pty:PATH needs a path for the stable name")
        return LinkSpec(name, PTY, path=path)
    endpoint = parse_connection(url)
    if not endpoint.is_udp:
        raise ValueError(f"bad link {text!r}: the SITL offers udpout:HOST:PORT, udpin:HOST:PORT "
                         "or pty (a serial device of its own; see --pty)")
    return LinkSpec(name, endpoint.kind, endpoint.host, endpoint.port)


class Link:
    """Base of the transports: ``send`` bytes, deliver received bytes to ``on_receive``."""

    #: Datagram transports carry whole MAVLink packets per datagram; streams may split them.
    whole_packets = True

    def __init__(self, spec: LinkSpec, on_receive: ReceiveCallback) -> None:
        self.spec = spec
        self.name = spec.name
        self.on_receive = on_receive

    async def open(self) -> None:
        """Create the socket or pty."""
        raise NotImplementedError

    def send(self, data: bytes) -> bool:
        """Send one packet; False if there is nobody to send to or the transport refused."""
        raise NotImplementedError

    def accept_sender(self) -> None:
        """Called after received bytes decoded into valid MAVLink (UDP: learn the peer)."""

    def fileno(self) -> int | None:
        """The descriptor received bytes arrive on (None while closed)."""
        return None

    def drain(self) -> int:
        """Hand on everything received so far; returns how many datagrams or chunks it read."""
        return 0

    def describe(self) -> str:
        """One line for the console: where this link sends / listens."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the socket or pty."""


class UdpLink(Link):
    """``udpout`` or ``udpin`` over a non-blocking UDP socket that is drained when readable."""

    def __init__(self, spec: LinkSpec, on_receive: ReceiveCallback) -> None:
        super().__init__(spec, on_receive)
        self.sock: socket.socket | None = None
        outward = spec.kind == "udpout"
        self.peer: tuple[str, int] | None = (spec.host, spec.port) if outward else None
        self.last_sender: tuple[str, int] | None = None
        self.send_errors = 0

    async def open(self) -> None:
        local = (self.spec.host, self.spec.port) if self.spec.kind == "udpin" else ("0.0.0.0", 0)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(local)
        self.sock.setblocking(False)
        asyncio.get_running_loop().add_reader(self.sock.fileno(), self.drain)

    def fileno(self) -> int | None:
        return None if self.sock is None else self.sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        return self.sock.getsockname()[:2]

    def drain(self) -> int:
        count = 0
        while self.sock is not None and count < MAX_DRAIN:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # ICMP "port unreachable" for an earlier send while nobody listened on the
                # udpout destination: not an error of this datagram.
                self.send_errors += 1
                continue
            count += 1
            self.last_sender = (addr[0], addr[1])
            self.on_receive(self, data)
        return count

    def accept_sender(self) -> None:
        """The last datagram held valid MAVLink: reply to its sender from now on."""
        if self.last_sender is not None:
            self.peer = self.last_sender

    def send(self, data: bytes) -> bool:
        if self.sock is None or self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except (BlockingIOError, InterruptedError):
            return False                 # the socket buffer is full: lost, as on a busy link
        except OSError:
            self.send_errors += 1        # e.g. the ICMP error of an earlier datagram
            return False
        return True

    def describe(self) -> str:
        host, port = self.local_address
        if self.spec.kind == "udpout":
            return f"{self.name}: sending to {self.spec.host}:{self.spec.port} (from port {port})"
        return f"{self.name}: listening on {host}:{port}"

    def close(self) -> None:
        if self.sock is not None:
            try:
                asyncio.get_running_loop().remove_reader(self.sock.fileno())
            except RuntimeError:
                pass
            self.sock.close()
            self.sock = None


class PtyLink(Link):
    """A raw pseudo-terminal; the companion opens :attr:`path` as its serial port.

    With ``pty:PATH`` the link also keeps a symbolic link ``PATH`` to the pty, as udev keeps
    ``/dev/serial/by-id/...`` to a USB serial adapter: :meth:`unplug` takes the device away (the
    companion's reads fail with EIO, the name disappears) and :meth:`replug` brings a new pty
    back under the same name.
    """

    whole_packets = False

    def __init__(self, spec: LinkSpec, on_receive: ReceiveCallback) -> None:
        super().__init__(spec, on_receive)
        self.master: int | None = None
        self.slave: int | None = None
        self.path = ""
        self.unplugged = False

    async def open(self) -> None:
        self.replug()

    def replug(self) -> None:
        """A new pty (and the stable name pointing at it)."""
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.spec.path:
            staged = f"{self.spec.path}.{os.getpid()}.new"
            os.symlink(self.path, staged)
            os.replace(staged, self.spec.path)
        asyncio.get_running_loop().add_reader(self.master, self._readable)
        self.unplugged = False

    def unplug(self) -> None:
        """The cable pulled: the pty closed, its stable name gone."""
        self.close()
        self.unplugged = True

    def fileno(self) -> int | None:
        return self.master

    def _readable(self) -> None:
        self.drain()

    def drain(self) -> int:
        count = 0
        while self.master is not None and count < MAX_DRAIN:
            try:
                data = os.read(self.master, 65536)
            except (BlockingIOError, OSError):
                break
            if not data:
                break
            count += 1
            self.on_receive(self, data)
        return count

    def send(self, data: bytes) -> bool:
        # The slave end is kept open by us, so writes never fail with EIO; when the companion does
        # not read, the pty buffer fills and packets are dropped, as on a congested UART.
        if self.master is None:
            return False
        try:
            return os.write(self.master, data) == len(data)
        except (BlockingIOError, OSError):
            return False

    def describe(self) -> str:
        stable = f" (as {self.spec.path})" if self.spec.path else ""
        return f"{self.name}: pty: {self.path}{stable}"

    def close(self) -> None:
        if self.master is not None:
            try:
                asyncio.get_running_loop().remove_reader(self.master)
            except RuntimeError:
                pass
            os.close(self.master)
            os.close(self.slave)
            self.master = self.slave = None
        if self.spec.path and os.path.islink(self.spec.path):
            os.unlink(self.spec.path)


def make_link(spec: LinkSpec, on_receive: ReceiveCallback) -> Link:
    """The transport for ``spec`` (not yet opened)."""
    return PtyLink(spec, on_receive) if spec.kind == PTY else UdpLink(spec, on_receive)
