"""Link counters: what arrived, what was refused and why, what was sent."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class LinkCounters:
    """Running totals of one MAVLink link.

    Attributes
    ----------
    received : int
        Messages decoded (valid framing and CRC), from anyone.
    bad_crc : int
        Parse errors: bad CRC, bad length, garbage bytes, truncated datagrams.
    unknown : int
        Packets with a message id no dialect here knows (their CRC cannot be checked), dropped.
    not_in_dialect : int
        Normal traffic pymavlink cannot decode but the autopilots send: ``LINK_NODE_STATUS``
        (PX4, 1 Hz) and ``EVENT`` (PX4 v1.14+), CRC-checked and ignored.
    forwarded : int
        Messages from other nodes of the network the autopilot forwards to us (a ground
        station's HEARTBEAT, a camera, another companion): from a source that announced itself
        with a HEARTBEAT, ignored. Normal: PX4 (with ``-f``) and ArduPilot forward a GCS's
        HEARTBEAT at 1 Hz.
    foreign : int
        Decoded messages from a source that never sent a HEARTBEAT, or that claims to be this
        service (spoofing or a loop), and not an accepted upstream message: ignored.
    dropped : int
        Decoded but unusable messages (e.g. an ATTITUDE with non-finite or out-of-range angles),
        or messages lost to a full receive queue.
    sent : int
        Messages written to the transport.
    send_failed : int
        Messages that could not be written (no peer yet, full buffer, transport error).
    unsigned_rejected : int
        Messages refused by MAVLink 2 signing (unsigned when signing is required, or a bad
        signature).
    out_of_order : int
        ATTITUDE samples no newer than the one in hand (``time_boot_ms`` equal or earlier, by
        less than a reboot's jump): duplicated or reordered datagrams, ignored.
    time_jumps : int
        ATTITUDE samples whose ``time_boot_ms`` jumped more than 1 s off the timeline and that
        the next sample did not confirm (a stray or spoofed packet), ignored.
    """

    received: int = 0
    bad_crc: int = 0
    unknown: int = 0
    not_in_dialect: int = 0
    forwarded: int = 0
    foreign: int = 0
    dropped: int = 0
    sent: int = 0
    send_failed: int = 0
    unsigned_rejected: int = 0
    out_of_order: int = 0
    time_jumps: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (for logs, STATUS and the exit report)."""
        return asdict(self)

    def summary(self) -> str:
        """One line: ``received=.. bad_crc=.. ...``."""
        return " ".join(f"{key}={value}" for key, value in self.as_dict().items())
