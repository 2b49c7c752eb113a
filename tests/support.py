"""Small helpers shared by the tests."""

import contextlib
import os
import time
import tty

import pytest

WHOLE_CELL = pytest.mark.flaky(reruns=2, reruns_delay=1)
"""Mark of the modules that drive the emulated cell end to end (controller, mocap sender and
bracelet in processes of their own) against the monitor's 50 ms stale limit. A machine busy
elsewhere can starve one of those processes for longer, and the monitor rightly answers with a
fail-safe STOP the test did not ask for; such a test is run again, at most twice (listed as R in
the summary). A real regression fails every repeat. See docs/testing.md."""


def wait_for(predicate, timeout_s: float, poll_s: float = 0.001) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes; its final value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()


def speed_fraction(robot) -> float:
    """The speed slider a robot link reports; NaN while it cannot say (``status()`` is None: no
    live link, or the link child missed the call's deadline on a busy machine)."""
    status = robot.status()
    return float("nan") if status is None else status.target_speed_fraction


def datagrams_accounted(counters: dict) -> int:
    """Datagrams a MocapReceiver's counters account for: every datagram that reached its socket
    adds to exactly one of ``accepted``, a rejection reason, ``internal_error`` or
    ``kernel_dropped`` (the other counters, ``lost``, ``restarts``..., count events, not datagrams)."""
    from coboguider.io.mocap import Reason

    return sum(counters.get(k, 0) for k in ("accepted", "internal_error", "kernel_dropped", *(r.value for r in Reason)))


@contextlib.contextmanager
def raw_pty():
    """A pseudo-terminal in raw mode: (master fd, non-blocking, playing the device; slave path)."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


def _shared_folder():
    """``shared/`` beside the repository (as CI lays it), else the session's /work/shared."""
    from pathlib import Path

    for candidate in (Path(__file__).resolve().parents[2] / "shared", Path("/work/shared")):
        if candidate.is_dir():
            return candidate
    return Path(__file__).resolve().parents[2] / "shared"


REAL_TRACE = _shared_folder() / "data" / "ur3e_real" / "trayectoria_011_result.csv"
"""The real UR3e joint trace of shared/data (see its README)."""
