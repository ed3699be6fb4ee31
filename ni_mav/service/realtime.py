"""Real-time scheduling for ``ni-mav run``: SCHED_FIFO and locked memory, where permitted.

``[loop] realtime``:

* ``"auto"`` (default): ask the kernel for ``SCHED_FIFO`` at ``[loop] realtime_priority`` (with
  ``SCHED_RESET_ON_FORK``, so no child inherits it) and lock the process's memory
  (``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: a page once touched is never paged out);
  say plainly what was granted and what was not permitted, and run on either way;
* ``"on"``: the same, but a refusal is a configuration error (``ni-mav run`` exits 2);
* ``"off"``: leave the scheduling alone.

A process already under ``SCHED_FIFO`` / ``SCHED_RR`` (systemd's ``CPUSchedulingPolicy=fifo``,
``chrt``) keeps what it was given. Unprivileged processes are refused (``EPERM``) unless they
have ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``; ``mlockall`` needs ``CAP_IPC_LOCK`` or a large
enough ``RLIMIT_MEMLOCK`` (``LimitMEMLOCK=infinity`` in the unit). Applied by ``ni-mav run``
only, never inside a test process or the demo.

``MCL_ONFAULT`` (Linux 4.4+) locks pages as they are touched instead of faulting in every mapping
at once. Without it, the reservations numpy's OpenBLAS makes at import (32-64 MB buffers it
never touches in this service) were made resident and locked: 415 MB of RSS against 125 MB
unlocked, measured on this project's test machine; on a 1 GB Raspberry Pi that matters. The
loop's own pages are touched in the first seconds of flight and stay locked from then on. On an
older kernel (``EINVAL``) the lock falls back to ``MCL_CURRENT | MCL_FUTURE``.

Written with :mod:`os` (``sched_setscheduler``) and :mod:`ctypes` for ``mlockall``, which the
standard library does not wrap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
from errno import EINVAL
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

REALTIME_MODES = ("auto", "on", "off")
#: ``mlockall`` flags (Linux ``<sys/mman.h>``).
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4


class RealtimeError(RuntimeError):
    """``[loop] realtime = "on"`` and the kernel refused."""


@dataclass
class RealtimeResult:
    """What the process runs with: ``policy`` ("SCHED_FIFO", "SCHED_OTHER", ...), its
    ``priority``, whether memory is locked, and the lines logged."""

    policy: str
    priority: int
    memory_locked: bool
    said: list[str] = field(default_factory=list)


def policy_name(policy: int) -> str:
    """``os.SCHED_*`` value -> name."""
    names = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH",
                                         "SCHED_IDLE") if hasattr(os, n)}
    return names.get(policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0), f"policy {policy}")


def apply_realtime(mode: str, priority: int, sched=os, mlockall=None) -> RealtimeResult:
    """Ask for SCHED_FIFO and locked memory per ``mode`` (module docstring); log the outcome.

    Parameters
    ----------
    mode : {"auto", "on", "off"}
    priority : int
        SCHED_FIFO priority, 1..99.
    sched : module-like
        Provides ``sched_getscheduler``, ``sched_getparam``, ``sched_setscheduler``,
        ``sched_param`` and the ``SCHED_*`` constants (:mod:`os`; injectable for tests).
    mlockall : callable, optional
        ``mlockall(flags) -> 0 or -1`` (libc's by default).

    Raises
    ------
    RealtimeError
        ``mode == "on"`` and SCHED_FIFO was not permitted.
    """
    current = sched.sched_getscheduler(0)
    result = RealtimeResult(policy_name(current), sched.sched_getparam(0).sched_priority, False)
    if mode == "off":
        return result
    if result.policy in ("SCHED_FIFO", "SCHED_RR"):
        _say(result, f"real-time scheduling: already {result.policy} priority {result.priority} "
                     "(set by systemd CPUSchedulingPolicy or chrt); kept")
    else:
        try:
            sched.sched_setscheduler(0, sched.SCHED_FIFO | getattr(sched, "SCHED_RESET_ON_FORK", 0),
                                     sched.sched_param(priority))
            result.policy, result.priority = "SCHED_FIFO", priority
            _say(result, f"real-time scheduling: SCHED_FIFO priority {priority}")
        except PermissionError:
            text = ("real-time scheduling not permitted (needs root, CAP_SYS_NICE or "
                    "RLIMIT_RTPRIO; systemd: CPUSchedulingPolicy=fifo): running "
                    f"{result.policy}, so other load can delay the loop")
            if mode == "on":
                raise RealtimeError(f"[loop] realtime = \"on\": {text}") from None
            _say(result, text, logging.WARNING)
    result.memory_locked = _lock_memory(result, mlockall)
    return result


def _lock_memory(result: RealtimeResult, mlockall) -> bool:
    if mlockall is None:
        mlockall = _libc_mlockall()
    if mlockall is None:
        _say(result, "memory not locked: mlockall is not available here", logging.WARNING)
        return False
    if mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
        _say(result, "memory locked (mlockall, as pages are touched): no page faults in the loop")
        return True
    errno = ctypes.get_errno()
    if errno == EINVAL and mlockall(MCL_CURRENT | MCL_FUTURE) == 0:    # before Linux 4.4
        _say(result, "memory locked (mlockall): no page faults in the loop")
        return True
    errno = ctypes.get_errno()
    _say(result, f"memory not locked (mlockall: {os.strerror(errno) if errno else 'refused'}; "
                 "needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)", logging.WARNING)
    return False


def _libc_mlockall():
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    libc = ctypes.CDLL(name, use_errno=True)
    return getattr(libc, "mlockall", None)


def _say(result: RealtimeResult, text: str, level: int = logging.INFO) -> None:
    result.said.append(text)
    log.log(level, "%s", text)
