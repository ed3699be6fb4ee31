"""Reading autopilot parameters (``PARAM_REQUEST_READ`` -> ``PARAM_VALUE``) while CONFIGURING.

ArduPilot casts every value to the float ``param_value`` (``PARAM_ENCODE_C_CAST``), so integers
such as ``GUID_OPTIONS`` are read back with ``int(round(value))``. PX4 packs integers bytewise
(the int32's bits in the float, ``PARAM_ENCODE_BYTEWISE``): :func:`read_parameter` with
``bytewise=True`` unpacks them. Writing is ``PARAM_SET`` answered by the new ``PARAM_VALUE``
(:func:`write_parameter`, which reads the value back).

An autopilot that does not have a parameter either says nothing (PX4, ArduPilot before 4.7: the
request times out, retried :data:`PARAM_RETRIES` times) or answers ``PARAM_ERROR``
(``MAV_PARAM_ERROR_DOES_NOT_EXIST``, ArduPilot 4.7+): then the read ends at once with None and no
retry. :func:`read_first` reads the first of several names (a renamed parameter) that exists.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

log = logging.getLogger(__name__)

PARAM_TIMEOUT_S = 1.0
PARAM_RETRIES = 3
POLL_S = 0.01


#: Integer ``MAV_PARAM_TYPE``s (bytewise-packed by PX4).
INTEGER_TYPES = frozenset({mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8,
                           mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_INT16,
                           mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32})


@dataclass(frozen=True)
class ParamValue:
    """One ``PARAM_VALUE``: the wire value (as float), its ``MAV_PARAM_TYPE``, arrival [s]."""

    value: float
    arrival: float
    kind: int = mavlink.MAV_PARAM_TYPE_REAL32

    def decoded(self, bytewise: bool) -> float:
        """The parameter's value: integers unpacked from the float's bits when ``bytewise``."""
        if bytewise and self.kind in INTEGER_TYPES:
            return float(struct.unpack("<i", struct.pack("<f", self.value))[0])
        return self.value


def encode_value(value: float, kind: int, bytewise: bool) -> float:
    """``PARAM_SET.param_value`` for ``value`` of ``kind`` (inverse of :meth:`ParamValue.decoded`)."""
    if bytewise and kind in INTEGER_TYPES:
        return struct.unpack("<f", struct.pack("<i", int(round(value))))[0]
    return float(value)


def param_id_text(param_id) -> str:
    """``param_id`` as text (pymavlink gives str or bytes, NUL-padded to 16)."""
    if isinstance(param_id, (bytes, bytearray)):
        param_id = bytes(param_id).decode("ascii", errors="replace")
    return param_id.rstrip("\x00")


@dataclass(frozen=True)
class ParamError:
    """One ``PARAM_ERROR``: its ``MAV_PARAM_ERROR`` code and arrival [s]."""

    error: int
    arrival: float


class ParameterCache:
    """The latest ``PARAM_VALUE`` (and ``PARAM_ERROR``) of each parameter name (fed by the
    vehicle view)."""

    def __init__(self) -> None:
        self.values: dict[str, ParamValue] = {}
        self.errors: dict[str, ParamError] = {}
        #: PARAM_VALUE messages stored so far (lets a watcher skip the ticks when none came).
        self.updates = 0

    def on_param_error(self, message, arrival: float) -> None:
        """Store one PARAM_ERROR."""
        self.errors[param_id_text(message.param_id)] = ParamError(int(message.error), arrival)

    def error_since(self, name: str, moment: float) -> ParamError | None:
        """The PARAM_ERROR for ``name`` if it arrived at or after ``moment``."""
        error = self.errors.get(name)
        return error if error is not None and error.arrival >= moment else None

    def on_param_value(self, message, arrival: float) -> None:
        """Store one PARAM_VALUE."""
        self.values[param_id_text(message.param_id)] = ParamValue(
            float(message.param_value), arrival, int(message.param_type))
        self.updates += 1

    def since(self, name: str, moment: float) -> ParamValue | None:
        """The value of ``name`` if it arrived at or after ``moment``."""
        value = self.values.get(name)
        return value if value is not None and value.arrival >= moment else None


def param_request_read(mav, target: tuple[int, int], name: str):
    """``PARAM_REQUEST_READ`` of ``name`` by id (``param_index`` -1)."""
    return mav.param_request_read_encode(target[0], target[1], name.encode("ascii"), -1)


async def read_parameter(link, cache: ParameterCache, target: tuple[int, int], name: str,
                         timeout: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES,
                         clock=time.monotonic, bytewise: bool = False) -> float | None:
    """Ask for ``name`` up to ``retries`` times, ``timeout`` [s] each; its value, or None."""
    request = param_request_read(link.mav, target, name)
    answer = await _exchange(link, cache, request, name, timeout, retries, clock)
    if isinstance(answer, ParamError):
        log.info("%s: the autopilot has no such parameter (PARAM_ERROR %s)", name,
                 _error_name(answer.error))
        return None
    if answer is None:
        log.warning("no PARAM_VALUE for %s after %d requests", name, retries)
        return None
    return answer.decoded(bytewise)


@dataclass(frozen=True)
class ParamName:
    """One name a parameter has had, and the factor from its unit to SI."""

    name: str
    to_si: float = 1.0
    unit: str = ""


async def read_first(link, cache: ParameterCache, target: tuple[int, int],
                     names: tuple[ParamName, ...], clock=time.monotonic,
                     bytewise: bool = False) -> tuple[ParamName, float] | None:
    """The first of ``names`` the autopilot has: (its name, its value in SI), or None."""
    for candidate in names:
        value = await read_parameter(link, cache, target, candidate.name, clock=clock,
                                     bytewise=bytewise)
        if value is not None:
            return candidate, value * candidate.to_si
    return None


def _error_name(code: int) -> str:
    entry = mavlink.enums.get("MAV_PARAM_ERROR", {}).get(code)
    return entry.name if entry is not None else str(code)


async def write_parameter(link, cache: ParameterCache, target: tuple[int, int], name: str,
                          value: float, kind: int, bytewise: bool = False,
                          timeout: float = PARAM_TIMEOUT_S, retries: int = PARAM_RETRIES,
                          clock=time.monotonic) -> float | None:
    """``PARAM_SET`` ``name`` = ``value``; the value the autopilot answers with (read back), or
    None if it never answered."""
    request = link.mav.param_set_encode(target[0], target[1], name.encode("ascii"),
                                        encode_value(value, kind, bytewise), kind)
    answer = await _exchange(link, cache, request, name, timeout, retries, clock)
    return None if not isinstance(answer, ParamValue) else answer.decoded(bytewise)


async def _exchange(link, cache, request, name, timeout, retries,
                    clock) -> ParamValue | ParamError | None:
    for _attempt in range(retries):
        sent_at = clock()
        link.send(request)
        while clock() - sent_at < timeout:
            answer = cache.since(name, sent_at) or cache.error_since(name, sent_at)
            if answer is not None:
                return answer
            await asyncio.sleep(POLL_S)
    return None
