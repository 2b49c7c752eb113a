"""RobotLinkProcess (coboguider.io.robot.link_process: ur_rtde in a child process) against the UR
controller emulator (a subprocess).

Each emulator runs on its own loopback address 127.0.0.51-.57. Measured numbers are printed
(run with ``-s``): latency child -> parent, CPU, and the point of the module: the largest gap of
a 1 ms ticker thread in this process while an in-process ``URRobot.reconnect()`` runs, against
the same while the child reconnects.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support import speed_fraction
from ur_link_support import (  # noqa: F401
    BLOCK_S,
    RAMP_RAD_S,
    dashboard,
    fault_emulator,
    idle_emulator,
    link_to,
    ramp_emulator_on,
    trajectory_q,
    wait_for,
)

from coboguider.io.robot import RobotStatus, URLinkConfig, URRobot
from coboguider.io.robot.link_process import RobotLinkProcess


@pytest.fixture(scope="module", autouse=True)
def no_child_left():
    """Every test's children are gone (reaped, not zombies) when the module ends."""
    yield
    assert not [p for p in multiprocessing.active_children() if p.name == "robot-link"]


@pytest.fixture(scope="module")
def ramp_emulator(tmp_path_factory):
    """Emulator playing the ramp test trajectory of ur_link_support, on 127.0.0.51."""
    yield from ramp_emulator_on(tmp_path_factory, "127.0.0.51")


def cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def gone(pid: int) -> bool:
    """True if no process ``pid`` exists, not even a zombie."""
    return not Path(f"/proc/{pid}").exists()


def running(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie (an orphan's zombie is init's to reap)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def moving(link: RobotLinkProcess) -> bool:
    state = link.wait(0.1)
    return state is not None and float(np.max(np.abs(state.qd))) > 0.05


def still(link: RobotLinkProcess) -> bool:
    state = link.wait(0.1)
    return state is not None and float(np.max(np.abs(state.qd))) < 1e-9


def flowing(link: RobotLinkProcess) -> bool:
    return link.wait(0.1) is not None and link.is_alive()


def streaming(config: URLinkConfig, **kw) -> RobotLinkProcess:
    """A connected link whose samples flow (closed again if they do not)."""
    link = RobotLinkProcess(config, **kw)
    try:
        # the deadlines under test are short (0.3 s): a busy machine may miss them while connecting,
        # which is not what these tests are about (a refused connect leaves no child behind)
        wait_for(link.connect, period_s=0.1)
        wait_for(lambda: flowing(link))
    except BaseException:
        link.close()
        raise
    return link


FAULT_CONFIG = dict(
    reaction="slider", stale_limit_s=0.05, connect_deadline_s=0.3, disconnect_deadline_s=0.5, call_deadline_s=0.3
)


class Ticker:
    """A thread ticking every 1 ms in this process; ``gap_s`` is the largest interval since ``reset``."""

    def __init__(self) -> None:
        self.gap_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(0.001)
            now = time.monotonic()
            self.gap_s, last = max(self.gap_s, now - last), now

    def reset(self) -> None:
        self.gap_s = 0.0

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def test_samples_stream_match_and_share_the_parent_clock(ramp_emulator):
    with streaming(link_to(ramp_emulator, reaction="observe")) as link:
        pid = link.stats().child_pid
        rows, end = [], time.monotonic() + 2.0
        cpu0_child, cpu0_parent, t0 = cpu_s(pid), time.process_time(), time.monotonic()
        while time.monotonic() < end:
            state = link.wait(0.1)
            if state is not None:
                rows.append((time.monotonic(), link.controller_timestamp_s, state))
        wall_s = time.monotonic() - t0
        child_cpu, parent_cpu = (cpu_s(pid) - cpu0_child) / wall_s, (time.process_time() - cpu0_parent) / wall_s
        got = np.array([r[0] for r in rows])
        ts = np.array([r[1] for r in rows])
        t = np.array([r[2].t for r in rows])
        q = np.array([r[2].q for r in rows])
        latency = np.array(link.stats().latencies_s[-len(rows) :])
        # The same sample never comes twice, and each is newer than the last.
        assert np.all(np.diff(ts) > 0) and np.all(np.diff(t) > 0)
        tau = (q[:, 0] + 1.0) / RAMP_RAD_S
        np.testing.assert_allclose(q, trajectory_q(tau), atol=1e-4)
        # RobotState.t is the child's time.monotonic(): on the parent's clock, before receipt, close to it.
        assert np.all(t <= got) and np.all(latency > 0)
        # Each sample is passed on as it comes: a child that batched or a parent that polled would
        # hold them for tens of milliseconds; a busy machine adds milliseconds, and the median
        # ignores the worst of them (idle: ~0.1-0.2 ms, printed below).
        assert np.median(latency) < 0.02
        # Controller -> child: the sample's age when first seen, above the best case in the run.
        age = (t - ts) - np.min(t - ts)
        # The live loop's way: select() on fileno(), then take_all() what waits.
        link.take_all()
        taken, end = [], time.monotonic() + 0.3
        while (left := end - time.monotonic()) > 0:
            if select.select([link.fileno()], [], [], left)[0]:
                batch = link.take_all()
                assert batch, "fileno() was readable with nothing to take"
                taken += batch
        assert taken and np.all(np.diff([s.t for s in taken]) > 0)
    print(
        f"\nprocess link: {len(rows) / wall_s:.0f} samples/s; child -> parent latency median "
        f"{np.median(latency) * 1e6:.0f} µs, p99 {np.percentile(latency, 99) * 1e6:.0f} µs; sample age at the "
        f"child above the best case median {np.median(age) * 1e6:.0f} µs, p99 {np.percentile(age, 99) * 1e6:.0f} µs; "
        f"CPU child {child_cpu:.1%} (ur_rtde's threads included), parent {parent_cpu:.1%} of a core"
    )
    assert gone(pid)


@pytest.mark.parametrize("fault_emulator", ["127.0.0.52"], indirect=True)
def test_commands_stop_slow_release(fault_emulator):
    host = fault_emulator
    with streaming(link_to(host, reaction="pause", speed_slider=True)) as link:
        wait_for(lambda: moving(link))
        t0 = time.monotonic()
        assert link.stop()
        wait_for(lambda: still(link))
        print(f"\npause through the child: command -> qd == 0 in {(time.monotonic() - t0) * 1e3:.0f} ms")
        status = link.status()
        assert isinstance(status, RobotStatus) and not status.protective_stop and status.runtime_state == 4
        assert link.set_speed_fraction(0.4)
        wait_for(lambda: speed_fraction(link) == pytest.approx(0.4))
        assert link.set_speed_fraction(0.0)  # clamped by the child's URRobot, never 0
        wait_for(lambda: speed_fraction(link) == pytest.approx(0.01))
        assert link.set_speed_fraction(1.0)
        assert link.release()
        wait_for(lambda: moving(link))
        assert dashboard(host, "programState") == "PLAYING cell.urp"
        assert "Safetystatus: NORMAL" == dashboard(host, "safetystatus")


@pytest.mark.parametrize("idle_emulator", ["127.0.0.53"], indirect=True)
def test_parent_threads_run_while_the_child_reconnects(idle_emulator):
    host, ticker = idle_emulator, Ticker()
    try:
        robot = URRobot(link_to(host, reaction="stop_j", drives_robot=True))
        assert robot.connect()
        wait_for(lambda: robot.read() is not None)
        cpu0, t0, n = time.process_time(), time.monotonic(), 0
        while time.monotonic() - t0 < 1.0:  # the former RobotReader: poll every 0.5 ms
            n += robot.read() is not None
            time.sleep(0.0005)
        inproc_cpu = (time.process_time() - cpu0) / (time.monotonic() - t0)
        ticker.reset()
        t0 = time.monotonic()
        assert robot.reconnect()
        inproc_s, inproc_gap_s = time.monotonic() - t0, ticker.gap_s
        robot.close()

        with RobotLinkProcess(link_to(host, reaction="stop_j", drives_robot=True)) as link:
            ticker.reset()
            assert link.connect()
            start_gap_s = ticker.gap_s
            wait_for(lambda: flowing(link))
            ticker.reset()
            t0 = time.monotonic()
            assert link.reconnect()
            wait_for(lambda: flowing(link))
            child_s, child_gap_s = time.monotonic() - t0, ticker.gap_s
            assert link.stats().reconnects == 1
    finally:
        ticker.stop()
    print(
        f"\nlargest gap of a 1 ms ticker thread in this process: in-process URRobot.reconnect() "
        f"{inproc_gap_s * 1e3:.0f} ms (reconnect took {inproc_s:.2f} s); child reconnect {child_gap_s * 1e3:.1f} ms "
        f"(until samples flowed again: {child_s:.2f} s); child start + connect {start_gap_s * 1e3:.1f} ms. "
        f"In-process polling cost {inproc_cpu:.1%} of a core ({n} samples/s)"
    )
    # In-process, ur_rtde's constructors hold the GIL while they block: the ticker stops for
    # that long (~0.5 s) on top of the machine's scheduling. Through the child only scheduling
    # delays it (a few ms idle, printed above): compared with the in-process baseline of the
    # same run, not with a fixed bound a busy machine could break.
    assert child_gap_s < inproc_gap_s


@pytest.mark.parametrize("fault_emulator", ["127.0.0.54"], indirect=True)
def test_silence_stale_then_reconnect_after_limit(fault_emulator, caplog):
    host = fault_emulator
    with streaming(link_to(host, **FAULT_CONFIG), reconnect_after_s=0.6) as link:
        # Short silence: the monitor's business (stale -> STOP); the child does not reconnect.
        dashboard(host, "emulator silence")
        t0 = time.monotonic()
        wait_for(lambda: not link.is_alive())
        detect_s = time.monotonic() - t0
        assert detect_s < 0.05 + 0.1 + BLOCK_S  # the stale limit + a poll (idle), or a real block
        assert link.read() is None and link.wait(0.1) is None
        dashboard(host, "emulator resume")
        wait_for(lambda: flowing(link))
        assert link.stats().reconnects == 0
        # Longer than reconnect_after_s: the child reconnects once the controller answers again.
        with caplog.at_level(logging.WARNING):
            dashboard(host, "emulator silence")
            wait_for(lambda: "no new sample for" in caplog.text)
            assert not link.is_alive()
            dashboard(host, "emulator resume")
            back_s = wait_for(lambda: flowing(link))
        # the child reconnected, or (an interface it abandoned on the silent link keeps its RTDE
        # input fields: "already in use") it ended and a new child connected
        assert link.stats().reconnects + link.stats().respawns >= 1
        assert "robot link child" in caplog.text  # the child's log lines reach the parent's loggers
    print(
        f"\nsilence: stale after {detect_s * 1e3:.0f} ms (limit 50 ms); after a long silence samples "
        f"again {back_s:.2f} s after the controller came back"
    )


@pytest.mark.parametrize("fault_emulator", ["127.0.0.55"], indirect=True)
def test_dropped_link_reconnects_when_controller_returns(fault_emulator, caplog):
    host = fault_emulator
    with streaming(link_to(host, **FAULT_CONFIG)) as link:
        with caplog.at_level(logging.WARNING):
            dashboard(host, "emulator drop")
            t0 = time.monotonic()
            wait_for(lambda: not link.is_alive())
            detect_s = time.monotonic() - t0
            wait_for(lambda: "isConnected() is False" in caplog.text)
            time.sleep(0.5)  # the child retries against the refused port meanwhile
            assert link.read() is None and not link.is_alive()
            dashboard(host, "emulator resume")
            back_s = wait_for(lambda: flowing(link))
        stats = link.stats()
        # the child reconnects; on a busy machine its retries may outlast the hang limit, and a new
        # child connects instead: either way the link came back by itself
        assert stats.reconnects + stats.respawns >= 1, stats
        assert link.stop()  # the IO interface came back too
    print(f"\ndrop: stale after {detect_s * 1e3:.0f} ms; samples again {back_s:.2f} s after the controller returned")


@pytest.mark.parametrize("fault_emulator", ["127.0.0.56"], indirect=True)
def test_killed_or_frozen_child_is_replaced(fault_emulator, caplog):
    host = fault_emulator
    with streaming(link_to(host, **FAULT_CONFIG), hang_limit_s=2.5) as link:
        first = link.stats().child_pid
        with caplog.at_level(logging.WARNING):
            os.kill(first, signal.SIGKILL)
            t0 = time.monotonic()
            wait_for(lambda: not link.is_alive())
            detect_s = time.monotonic() - t0
            assert link.read() is None
            assert detect_s <= 0.05 + 0.1 + BLOCK_S  # the stale limit + a poll (idle), or a real block
            wait_for(lambda: "died (killed by SIGKILL)" in caplog.text)
            respawn_s = wait_for(lambda: flowing(link))
            second = link.stats().child_pid
            assert second != first and gone(first) and link.stats().respawns == 1
            # A frozen child: commands return False within their deadline, then it is killed and replaced.
            os.kill(second, signal.SIGSTOP)
            wait_for(lambda: not link.is_alive())
            t0 = time.monotonic()
            assert not link.stop()
            blocked_s = time.monotonic() - t0
            assert blocked_s < 0.1 + 0.3 + 0.05 + BLOCK_S  # the call's deadline; blocked for good without it
            wait_for(lambda: "(frozen): killing it" in caplog.text)
            wait_for(lambda: flowing(link))
            assert gone(second) and link.stats().respawns == 2
    print(
        f"\nSIGKILL of the child: stale after {detect_s * 1e3:.0f} ms, samples from a new child after "
        f"{respawn_s:.2f} s; stop() on a frozen child returned after {blocked_s * 1e3:.0f} ms"
    )


CALL_DEADLINE_S = 10.0
"""A call deadline far above any delay of a busy machine (the fail-fast check's yardstick)."""


def test_close_leaves_no_process_and_commands_fail_fast(ramp_emulator, caplog):
    link = RobotLinkProcess(link_to(ramp_emulator, reaction="slider", call_deadline_s=CALL_DEADLINE_S))
    assert link.connect()
    pid = link.stats().child_pid
    with caplog.at_level(logging.INFO, logger="coboguider.io.robot.link_process"):
        t0 = time.monotonic()
        link.close()
        close_s = time.monotonic() - t0
    assert "closed: exit code 0" in caplog.text  # it disconnected and exited by itself
    assert gone(pid) and link.stats().child_pid is None
    assert close_s < link.config.disconnect_deadline_s + 1.0 + BLOCK_S
    t0 = time.monotonic()
    assert not link.stop() and not link.set_speed_fraction(0.5) and link.status() is None
    # fail fast: none waits out a call's deadline (10 s here, so that a busy machine's delays cannot
    # pass for it), which a call waiting for the gone child would take
    assert time.monotonic() - t0 < CALL_DEADLINE_S
    assert link.read() is None and not link.is_alive()
    print(f"\nclose(): child disconnected and exited in {close_s:.2f} s")


def test_no_controller_connect_fails_within_budget():
    host = "127.0.0.57"  # nothing listens here
    with RobotLinkProcess(link_to(host, connect_deadline_s=0.3)) as link:
        t0 = time.monotonic()
        assert not link.connect()
        assert time.monotonic() - t0 < link.connect_budget_s + BLOCK_S
        assert not link.is_alive() and link.read() is None and link.wait(0.05) is None
        assert not link.stop()
        pid = link.stats().child_pid
        assert pid is not None  # the child keeps retrying in the background
    assert gone(pid)


PARENT_SCRIPT = """
import sys, time
sys.path.insert(0, sys.argv[2])
from coboguider.config import RobotConfig
from coboguider.io.robot import URLinkConfig
from coboguider.io.robot.link_process import RobotLinkProcess
if __name__ == "__main__":
    link = RobotLinkProcess(URLinkConfig(RobotConfig(host=sys.argv[1], reaction="observe", escalation=())))
    print(link.connect(), link.stats().child_pid, flush=True)
    time.sleep(30)
"""


def test_child_ends_when_its_parent_is_killed(ramp_emulator, tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT_SCRIPT)
    parent = subprocess.Popen(
        [sys.executable, str(script), ramp_emulator, str(Path(__file__).parents[1])], stdout=subprocess.PIPE, text=True
    )
    try:
        connected, pid = parent.stdout.readline().split()
        assert connected == "True" and running(int(pid))
    finally:
        parent.kill()
        parent.wait()
    exit_s = wait_for(lambda: not running(int(pid)), 5.0, period_s=0.01)
    print(f"\nparent SIGKILLed: its orphaned child disconnected and exited within {exit_s:.2f} s")


def test_wait_all_returns_every_sample_to_a_late_caller(ramp_emulator):
    link = streaming(link_to(ramp_emulator, reaction="observe"))
    try:
        link.wait_all(0.1)  # start from now
        before = link.stats()
        time.sleep(0.3)  # a caller that is late (a loaded machine)
        wait_for(lambda: link.stats().unread >= 2)  # (a starved emulator may have sent less meanwhile)
        samples = link.wait_all(0.0)
        after = link.stats()
        t = np.array([s.t for s in samples])
        # every sample received meanwhile is there (none overflowed), not just the newest
        taken = (after.samples - after.unread) - (before.samples - before.unread)
        assert len(samples) == taken > 1 and after.overflowed == before.overflowed
        assert np.all(np.diff(t) > 0)
        # and nothing is returned twice (the stream goes on: a sample newer than these may be there)
        assert all(s.t > t[-1] for s in link.wait_all(0.0))
    finally:
        link.close()
