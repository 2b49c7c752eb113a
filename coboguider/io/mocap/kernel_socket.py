"""What the Linux kernel tells about a UDP socket: each datagram's arrival time
(``SO_TIMESTAMPNS``) and the socket's queue and drop counters (``SO_MEMINFO``). Neither option
is named by Python's socket module; see socket(7) and sock_diag(7)."""

from __future__ import annotations

import logging
import socket
import struct
import time

logger = logging.getLogger(__name__)

SO_TIMESTAMPNS = 35
"""Linux socket option: a receive timestamp (``struct timespec``, wall clock) per datagram;
Python's socket module does not name it. Ancillary messages carry it as ``SCM_TIMESTAMPNS``
(the same number)."""

_TIMESPEC = struct.Struct("@qq")
STAMP_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)
"""Ancillary buffer size, bytes, that holds one ``SO_TIMESTAMPNS`` stamp (for ``recvmsg``)."""

SO_MEMINFO = 55
"""Linux socket option: the socket's memory counters (``SK_MEMINFO_*``, one u32 each); Python's
socket module does not name it. ``SK_MEMINFO_RMEM_ALLOC`` (index 0) is the bytes waiting in the
receive queue, ``SK_MEMINFO_DROPS`` (index 8) the datagrams the kernel dropped at this socket
(receive buffer full): the counter ``SO_RXQ_OVFL`` reports, readable at any time."""
_MEMINFO = struct.Struct("@9I")


def socket_meminfo(sock: socket.socket) -> tuple[int, int] | None:
    """(bytes queued, datagrams dropped by the kernel) of ``sock``; None where Linux's
    ``SO_MEMINFO`` is not available (or the socket is closed)."""
    try:
        info = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, _MEMINFO.size)
    except OSError:
        return None
    if len(info) < _MEMINFO.size:
        return None
    fields = _MEMINFO.unpack_from(info)
    return fields[0], fields[8]


def enable_kernel_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to timestamp every datagram's arrival; False (logged) where it cannot."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        return True
    except OSError as exc:
        logger.warning("mocap receiver: no kernel receive timestamps (%s): arrival = time read", exc)
        return False


def monotonic_minus_wall_ns() -> int:
    """The monotonic clock minus the wall clock now, ns: the ``offset_ns`` of
    :func:`kernel_arrival_s`. The wall clock is read first: a pause between the two reads (the
    process preempted) makes the difference larger than the true one, never smaller, so an arrival
    moved off the wall clock with it is never earlier than it was, and a sample never looks
    younger or less delayed than it is."""
    wall_ns = time.time_ns()
    return time.monotonic_ns() - wall_ns


def kernel_arrival_s(ancillary: list[tuple[int, int, bytes]], offset_ns: int, read_s: float) -> float:
    """Arrival on the monotonic clock, s: the kernel's wall-clock stamp plus ``offset_ns``
    (monotonic - wall, ns); ``read_s`` (the time the datagram was read) if there is no stamp.
    Never later than ``read_s``."""
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return min((sec * 1_000_000_000 + nsec + offset_ns) * 1e-9, read_s)
    return read_s
