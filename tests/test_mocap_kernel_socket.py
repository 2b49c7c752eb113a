"""What the kernel tells about a UDP socket (coboguider.io.mocap.kernel_socket), on real sockets."""

from __future__ import annotations

import socket
import time

from support import wait_for

from coboguider.io.mocap import kernel_socket
from coboguider.io.mocap.kernel_socket import (
    STAMP_SPACE,
    enable_kernel_timestamps,
    kernel_arrival_s,
    monotonic_minus_wall_ns,
    socket_meminfo,
)


def test_arrival_stamp_and_queued_bytes_of_a_real_datagram():
    rx, tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        assert enable_kernel_timestamps(rx)
        assert socket_meminfo(rx) == (0, 0)
        before_ns = time.time_ns()
        tx.sendto(b"x" * 100, rx.getsockname())
        assert wait_for(lambda: socket_meminfo(rx)[0] > 0, 5.0)  # the datagram waits in the queue
        time.sleep(0.05)  # read late: the stamp is the arrival, not the read
        data, ancillary, _, _ = rx.recvmsg(65535, STAMP_SPACE)
        read_s = time.time()
        arrival_s = kernel_arrival_s(ancillary, 0, read_s)  # offset 0: stays on the wall clock
        assert data == b"x" * 100
        assert before_ns * 1e-9 - 0.001 <= arrival_s <= read_s - 0.045
        assert kernel_arrival_s([], 0, read_s) == read_s  # no stamp: the read time
    finally:
        rx.close()
        tx.close()
    assert socket_meminfo(rx) is None  # closed


def test_the_clock_offset_errs_towards_later_arrivals_when_the_reads_are_apart(monkeypatch):
    """Clocks that both advance 1 ms between any two reads (the process paused between them):
    the offset is the true one or larger, so arrivals moved off the wall clock are never early.
    Read in the other order it would be 1 ms too small (a datagram 0.3 s on its way would read
    as 0.299 s)."""
    true_offset_ns, now_ns = 5_000_000_000_000, [1_700_000_000_000_000_000]

    def tick() -> int:
        now_ns[0] += 1_000_000
        return now_ns[0]

    monkeypatch.setattr(kernel_socket.time, "time_ns", tick)
    monkeypatch.setattr(kernel_socket.time, "monotonic_ns", lambda: tick() + true_offset_ns)
    assert monotonic_minus_wall_ns() >= true_offset_ns
