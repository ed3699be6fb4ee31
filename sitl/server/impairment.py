"""What the link faults do to one message: dropped, delayed, duplicated or held back.

The SITL's links are real loopback UDP or a pty, which neither lose nor delay anything; the link
faults of :mod:`sitl.vehicle.faults` (``packet_loss``, ``latency``, ``jitter``, ``duplicate``,
``reorder``, each ``down``, ``up`` or both) are applied here, per message, by the server: on what it
sends (``"down"``) before writing it, and on what it receives (``"up"``) before handling it. It
is the part of Linux ``netem`` a MAVLink link needs, inside the simulator so that a test needs no
privileges; no library does it for an asyncio MAVLink server.

Order is kept (a message is never delivered before the one sent before it on the same link and
direction, as on a serial radio or a router's queue: jitter and a latency that ends do not
reorder), except for the messages ``reorder`` holds back, which the next ones overtake.
"""

from __future__ import annotations

import math

from sitl.vehicle.faults import REORDER_HOLD_S, FaultState

#: Directions of :meth:`LinkImpairment.deliveries`.
DOWN, UP = "down", "up"


class LinkImpairment:
    """Draws, per message, what the link faults in force do to it (pure: the caller gives the time).

    Parameters
    ----------
    rng : numpy.random.Generator
        The draws (seeded by the server, so that a run can be repeated).
    """

    def __init__(self, rng) -> None:
        self.rng = rng
        self._last_due: dict[tuple[str, str], float] = {}
        self.duplicated = 0
        self.held_back = 0

    def deliveries(self, fault: FaultState, link: str, direction: str, now: float) -> tuple:
        """Delays [s] after ``now`` at which one message arrives: ``()`` lost, ``(0.0,)`` at once,
        two entries when duplicated.

        Parameters
        ----------
        fault : FaultState
            The faults in force.
        link : str
            The link's name.
        direction : {"down", "up"}
        now : float
            The time [s] of a monotonic clock.
        """
        key = (link, direction)
        queued = self._last_due.get(key, -math.inf) - now     # the previous message's delay
        if not fault.link_events:
            if queued > 0.0:
                return (queued,)
            self._last_due.pop(key, None)                      # the queue has drained
            return (0.0,)
        if fault.unplugged(link) or self._draw(fault.loss_probability(link, direction)):
            return ()
        delay = fault.latency_for(link, direction)
        jitter = fault.jitter_for(link, direction)
        if jitter > 0.0:
            delay += float(self.rng.uniform(0.0, jitter))
        delay = max(delay, queued, 0.0)
        if self._draw(fault.reorder_probability(link, direction)):
            self.held_back += 1
            delay += REORDER_HOLD_S                # not queued: the next messages overtake it
        else:
            self._last_due[key] = now + delay
        if self._draw(fault.duplicate_probability(link, direction)):
            self.duplicated += 1
            return (delay, delay)
        return (delay,)

    @property
    def idle(self) -> bool:
        """No message is held in a queue: with no link fault in force, everything goes at once."""
        return not self._last_due

    def _draw(self, probability: float) -> bool:
        return probability > 0.0 and self.rng.random() < probability
