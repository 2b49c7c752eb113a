"""A cell for the monitor's faults: the emulated controller behind a real network link, the
shipped configuration's ``coboguider run`` in a process group of its own, and the faults.

- The controller side lives in a network namespace of its own, reached over a veth pair (the
  PC's end in the caller's namespace), so that taking the PC's end down is a real network cut.
  It runs the UR controller emulator with the cell's program, the shipped heartbeat guard in it
  (``--cell-script``) and a watchdog relay on the heartbeat output, and an observer that asks the
  dashboard for ``safetymode`` and ``programState`` every :data:`OBSERVE_PERIOD_S` and prints each
  change with its ``time.monotonic()`` (one clock for every namespace).
- The monitor is ``python -m coboguider.cli run`` with ``models/ur10_cell.toml``, changed only
  where the cell differs (controller address, the mocap key, no bracelet), fed by a signed
  mocap stream of a hand far from the robot (CLEAR).
- The faults (:data:`FAULTS`): SIGSTOP of the monitor's process group; SIGKILL and SIGTERM of
  the monitor; the loop frozen while the process lives (its main thread, the loop's, stopped
  with ptrace: the other threads and the link child go on); the PC's network cut (its veth end
  down); the robot link child SIGKILLed.

Needs root (namespaces, veth, ptrace). Addresses 10.254.N.1 (controller) and .2 (the PC) on a
/30 that only this cell's veth pair carries; nothing else is ever sent to.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import datetime
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from coboguider.config import DEFAULT_CONFIG_PATH, load_config
from coboguider.core.processes import die_with_parent, realtime
from coboguider.emulators.mocap_sender import MocapSender
from coboguider.io.mocap.keys import load_key_file, new_key_ring, write_key_file
from coboguider.io.robot.guard import cell_guard
from coboguider.sim import forearm_tracker
from coboguider.tools.demo import tracker_motion

FAULTS = ("sigstop", "sigkill", "sigterm", "loop_frozen", "network_cut", "link_child_killed")
"""The monitor's faults, in the order of the table (see the module docstring)."""
OBSERVE_PERIOD_S = 0.02
"""The observer's pause between two dashboard questions, s."""
CONTROLLER_PRIORITY_ABOVE = 10
"""The emulated controller's real-time priority above the monitor's ``live.rt_priority``."""
_STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) ")
_LEFT_NORMAL = re.compile(r"controller WARNING (safeguard stop: |protective stop$)|urscript .*the program stops")
"""The emulator's log lines where the robot leaves normal running (a safety stop, the program ended)."""
_AT_REST = re.compile(r"controller INFO robot at rest")
"""The emulator's log line when the robot has come to rest outside normal running (its braking,
UR's stopping time, is over)."""
ALREADY_STOPPED = "not running normally when the fault came (a stop of its own)"
"""A trial's ``how`` when the robot had stopped between the last check and the fault."""
BACK_TO_NORMAL = re.compile(r"controller WARNING safeguard stop reset")
"""... where it goes back to it after a safeguard stop."""
FAR_HAND_M = (-2.5, 0.0, 0.4)
"""Where the streamed hand is: beyond the largest activation distance (CLEAR), m, mocap frame."""
NORMAL = ("NORMAL", "PLAYING")
"""The controller's state while the robot runs normally: safety mode, program state."""
_PTRACE_SEIZE, _PTRACE_INTERRUPT, _PTRACE_DETACH, _WALL = 0x4206, 0x4207, 17, 0x40000000


def observe(host: str) -> None:
    """The observer (run in the controller's namespace): print ``t safety program`` at each change."""
    with socket.create_connection((host, 29999), timeout=5.0) as sock:
        f = sock.makefile("rw")
        f.readline()  # the welcome line
        last = None
        while True:
            f.write("safetymode\nprogramState\n")
            f.flush()
            safety, program = f.readline().split()[-1], f.readline().split()[0]
            if (safety, program) != last:
                last = (safety, program)
                print(f"{time.monotonic():.6f} {safety} {program}", flush=True)
            time.sleep(OBSERVE_PERIOD_S)


def _unix_s(stamp: str) -> float:
    """A log line's time stamp (local time, milliseconds) as ``time.time()`` seconds."""
    return datetime.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


class ControllerSide:
    """The controller's namespace, the veth pair, the emulator and the observer (a context manager).

    Args:
        folder: where the guard file and the logs go.
        guard: run the shipped guard in the cell's program and the watchdog relay (False: the
            cell as it was before the heartbeat, the baseline).
    """

    def __init__(self, folder: Path, guard: bool = True) -> None:
        self.folder, self.guard = folder, guard
        n = os.getpid() % 250 + 1
        self.netns, self.veth_pc, self.veth_ctl = f"cg{os.getpid()}", f"cgp{os.getpid()}", f"cgc{os.getpid()}"
        self.host, self.pc_address = f"10.254.{n}.1", f"10.254.{n}.2"
        self.emulator_log = folder / "robot-emulator.log"
        self.state = ("", "")
        self.changes: list[tuple[float, tuple[str, str]]] = []
        self._cond = threading.Condition()
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> ControllerSide:
        self.folder.mkdir(parents=True, exist_ok=True)
        _ip("netns", "add", self.netns)
        try:
            _ip("link", "add", self.veth_pc, "type", "veth", "peer", "name", self.veth_ctl)
            _ip("link", "set", self.veth_ctl, "netns", self.netns)
            _ip("addr", "add", f"{self.pc_address}/30", "dev", self.veth_pc)
            _ip("link", "set", self.veth_pc, "up")
            for args in (("link", "set", "lo", "up"), ("addr", "add", f"{self.host}/30", "dev", self.veth_ctl)):
                _ip("netns", "exec", self.netns, "ip", *args)
            _ip("netns", "exec", self.netns, "ip", "link", "set", self.veth_ctl, "up")
            # A controller is a computer of its own with a real-time OS: the emulator and its
            # observer run above the monitor's real-time priority, so that neither the machine's
            # load nor the monitor's own processes (a respawned link child importing at start-up)
            # slow the controller's clock down.
            with realtime(load_config(DEFAULT_CONFIG_PATH).live.rt_priority + CONTROLLER_PRIORITY_ABOVE):
                self._start_emulator()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _start_emulator(self) -> None:
        config = load_config(DEFAULT_CONFIG_PATH)
        args = ["--model", config.robot.model, "--safeguard-output", str(config.robot.safeguard_output)]
        args += ["--safeguard-reset", "automatic"]  # the cell of docs/cell-setup.md: Safeguard Reset unconfigured
        if self.guard:
            script = self.folder / "guard.script"
            script.write_text(cell_guard(config.robot))
            args += ["--cell-script", str(script), "--watchdog-output", str(config.robot.heartbeat.output)]
            args += ["--watchdog-timeout", str(config.robot.heartbeat.timeout_s)]
        in_ns = ["ip", "netns", "exec", self.netns, sys.executable]
        log = open(self.emulator_log, "w")
        self._procs.append(
            subprocess.Popen(
                [*in_ns, "-m", "coboguider.emulators.ur_controller", "--host", self.host, *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=die_with_parent,
            )
        )
        deadline = time.monotonic() + 60.0
        while True:
            observer = subprocess.Popen(
                [*in_ns, "-c", f"from coboguider.tools.bench.guard_cell import observe; observe({self.host!r})"],
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
                preexec_fn=die_with_parent,
            )
            line = observer.stdout.readline() if observer.stdout else ""
            if line:
                break
            observer.wait()
            if time.monotonic() > deadline or self._procs[0].poll() is not None:
                raise RuntimeError(f"the emulated controller did not start (see {self.folder / 'robot-emulator.log'})")
            time.sleep(0.5)
        self._procs.append(observer)
        self._note(line)
        threading.Thread(target=self._follow, args=(observer,), daemon=True).start()

    def _note(self, line: str) -> None:
        t, safety, program = line.split()
        with self._cond:
            self.state = (safety, program)
            self.changes.append((float(t), self.state))
            self._cond.notify_all()

    def _follow(self, observer: subprocess.Popen) -> None:
        assert observer.stdout is not None
        for line in observer.stdout:
            self._note(line)

    def wait_normal(self, hold_s: float, timeout_s: float) -> bool:
        """True once the robot has run normally (:data:`NORMAL`) for ``hold_s`` on end, within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while time.monotonic() < deadline:
                since = self.changes[-1][0] if self.changes else time.monotonic()
                if self.state == NORMAL and time.monotonic() - since >= hold_s:
                    return True
                self._cond.wait(0.05)
        return False

    def left_normal_after(self, t0_unix_s: float, timeout_s: float) -> tuple[float, str] | None:
        """The first time at or after ``t0_unix_s`` (``time.time()``, s) the controller left normal
        running, from its own log (stamped when its control loop made the change: a busy machine
        delays the observer, not this), and the log line; None if it did not within ``timeout_s``.
        When the log says it was not running normally at ``t0_unix_s`` (a stop of its own came
        between the last check and the fault): ``t0_unix_s`` and :data:`ALREADY_STOPPED`."""
        if not self.normal_now(t0_unix_s):
            return t0_unix_s, ALREADY_STOPPED
        return self.logged_after(_LEFT_NORMAL, t0_unix_s, timeout_s)

    def normal_now(self, before_unix_s: float = math.inf) -> bool:
        """True when the controller's log says the robot runs normally (before ``before_unix_s``,
        s, ``time.time()``): its newest line of a safety stop or a program end is followed by a reset."""
        state = True
        for line in self.emulator_log.read_text(errors="replace").splitlines():
            stamp = _STAMP.match(line)
            if stamp and _unix_s(stamp[1]) > before_unix_s:
                break
            if _LEFT_NORMAL.search(line):
                state = False
            elif BACK_TO_NORMAL.search(line):
                state = True
        return state

    def logged_after(self, pattern: re.Pattern, t0_unix_s: float, timeout_s: float) -> tuple[float, str] | None:
        """The first line of the controller's log matching ``pattern`` at or after ``t0_unix_s``
        (s, ``time.time()``): its time and text, waited for up to ``timeout_s``; None if none came."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.emulator_log.read_text(errors="replace").splitlines():
                stamp = _STAMP.match(line)
                if stamp and pattern.search(line):
                    t = _unix_s(stamp[1])
                    if t >= t0_unix_s - 0.0005:  # the log's stamps are whole milliseconds
                        return max(t, t0_unix_s), line[stamp.end() :].strip()
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)

    def cut(self, down: bool) -> None:
        """Take the PC's end of the network link down (True) or up again."""
        _ip("link", "set", self.veth_pc, "down" if down else "up")

    def __exit__(self, *exc: object) -> None:
        for proc in reversed(self._procs):
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(5.0)
            if proc.poll() is None:
                proc.kill()
        subprocess.run(["ip", "link", "del", self.veth_pc], capture_output=True)
        subprocess.run(["ip", "netns", "del", self.netns], capture_output=True)


def cell_file(folder: Path, side: ControllerSide) -> tuple[Path, Path]:
    """The shipped configuration with this cell's controller address, a mocap key, a free mocap
    port and no bracelet: the configuration file and the key file."""
    key = folder / "mocap.key"
    if not key.exists():
        write_key_file(key, new_key_ring())
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a mocap port no other cell here uses
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    text = DEFAULT_CONFIG_PATH.read_text()
    for old, new in (
        (r"^bind_port = \d+", f"bind_port = {port}"),
        (r'^host = "127\.0\.0\.1"', f'host = "{side.host}"'),
        (r'^key_file = ""', f'key_file = "{key}"'),
        (r'^bracelet_port = "[^"]*"', 'bracelet_port = ""'),
    ):
        text, n = re.subn(old, new, text, count=1, flags=re.MULTILINE)
        if n != 1:
            raise ValueError(f"the shipped configuration has no line {old!r}")
    path = folder / "cell.toml"
    path.write_text(text)
    return path, key


class Monitor:
    """One ``coboguider run`` of the cell, in a process group of its own, with the mocap stream.

    Args:
        config_path, key_path: from :func:`cell_file`.
        folder: its recording folder (new) and log.
    """

    MARKER = "robot: sending safeguard_output"
    """Its log line at the first STOP onset (at start-up, before any input): its reactions are live."""

    def __init__(self, config_path: Path, key_path: Path, folder: Path) -> None:
        config = load_config(config_path)
        self.log_path = folder.with_suffix(".log")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "coboguider.cli", "run", "--config", str(config_path), "--out", str(folder)],
            stdout=subprocess.DEVNULL,
            stderr=open(self.log_path, "w"),
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        self.child_pid = -1
        """Its robot link child, for the fault ``link_child_killed``."""
        tracker = forearm_tracker(config)
        self.sender = MocapSender(
            (config.mocap.bind_host, config.mocap.bind_port),
            motion=tracker_motion(lambda t: (np.array(FAR_HAND_M), np.zeros(3)), tracker),
            rate_hz=500.0,
            body_id=tracker.mocap_id,
            orientation_xyzw=tuple(tracker.orientation_xyzw.tolist()),
            source=(config.mocap.allowed_sources[0], 0),
            key=load_key_file(key_path).signing_key(),
        ).start()

    def wait_live(self, timeout_s: float) -> bool:
        """True once its reactions have sent their first stop (read from its log), within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            if self.MARKER in self.log_path.read_text(errors="replace"):
                return True
            time.sleep(0.05)
        return False

    def link_child(self) -> int | None:
        """The pid of its robot link child (a spawned interpreter), or None."""
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                with contextlib.suppress(OSError):
                    stat = Path(f"/proc/{entry}/stat").read_text()
                    cmdline = Path(f"/proc/{entry}/cmdline").read_bytes()
                    if int(stat.rsplit(")", 1)[1].split()[1]) == self.proc.pid and b"spawn_main" in cmdline:
                        return int(entry)
        return None

    def inject(self, fault: str, side: ControllerSide) -> None:
        """Inject ``fault`` (one of :data:`FAULTS`)."""
        pid = self.proc.pid
        if fault == "sigstop":
            os.killpg(pid, signal.SIGSTOP)
        elif fault == "sigkill":
            os.kill(pid, signal.SIGKILL)
        elif fault == "sigterm":
            os.kill(pid, signal.SIGTERM)
        elif fault == "loop_frozen":
            freeze_thread(pid)
        elif fault == "network_cut":
            side.cut(True)
        elif fault == "link_child_killed":
            os.kill(self.child_pid, signal.SIGKILL)
        else:
            raise ValueError(f"unknown fault {fault!r} (one of {FAULTS})")

    def end(self, fault: str, side: ControllerSide) -> None:
        """Undo the fault and end the monitor and its children (SIGKILL of its group)."""
        self.sender.stop()
        if fault == "loop_frozen":
            thaw_thread(self.proc.pid)
        if fault == "network_cut":
            side.cut(False)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
            os.killpg(self.proc.pid, signal.SIGCONT)
        self.proc.wait(10.0)
        deadline = time.monotonic() + 10.0
        while self.link_child() is not None and time.monotonic() < deadline:
            time.sleep(0.05)


def _libc_ptrace(request: int, pid: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.ptrace.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
    libc.ptrace.restype = ctypes.c_long
    if libc.ptrace(request, pid, None, None) != 0:
        raise OSError(ctypes.get_errno(), f"ptrace({request:#x}, {pid})")


def freeze_thread(tid: int) -> None:
    """Stop one thread (``tid``) of a process, the others going on (ptrace seize and interrupt)."""
    _libc_ptrace(_PTRACE_SEIZE, tid)
    _libc_ptrace(_PTRACE_INTERRUPT, tid)
    os.waitpid(tid, _WALL)  # the thread is stopped


def thaw_thread(tid: int) -> None:
    """Let a thread stopped by :func:`freeze_thread` go on (nothing if it is not stopped)."""
    with contextlib.suppress(OSError):
        _libc_ptrace(_PTRACE_DETACH, tid)


@dataclasses.dataclass(frozen=True)
class Trial:
    """One fault: how long after it the robot left normal running (s; None: it did not within
    the trial's watch), the controller's log line saying how, and how long after the fault it
    was at rest (s; None: not seen, e.g. it was standing still at the fault)."""

    fault: str
    left_s: float | None
    how: str | None
    rest_s: float | None = None


def wait_running(monitor: Monitor, side: ControllerSide, timeout_s: float) -> None:
    """Wait until the robot runs normally under ``monitor``: its reactions live, then the
    observer's view (it may lag on a busy machine) and the controller's own log agree.

    Raises:
        RuntimeError: not within ``timeout_s`` (see the monitor's log).
    """
    deadline = time.monotonic() + timeout_s
    live = monitor.wait_live(timeout_s)
    while not (live and side.wait_normal(0.5, 10.0) and side.normal_now()):
        if time.monotonic() > deadline or monitor.proc.poll() is not None:
            raise RuntimeError(f"the robot did not run normally under the monitor (see {monitor.log_path})")


def run_trial(fault: str, side: ControllerSide, cell: tuple[Path, Path], folder: Path, watch_s: float) -> Trial:
    """Start a monitor, wait until the robot runs normally under it, inject ``fault``, watch for
    ``watch_s`` whether the robot leaves normal running, end the monitor.

    Raises:
        RuntimeError: the monitor did not get the robot running normally (see its log).
    """
    monitor = Monitor(*cell, folder)
    try:
        wait_running(monitor, side, 120.0)
        child = monitor.link_child()  # looked up before the fault: a scan of /proc takes time
        if child is None:
            raise RuntimeError("the monitor has no robot link child")
        monitor.child_pid = child
        t0 = time.time()
        monitor.inject(fault, side)
        left = side.left_normal_after(t0, watch_s)
        if left is None:
            return Trial(fault, None, None)
        rest = None if left[1] == ALREADY_STOPPED else side.logged_after(_AT_REST, left[0], watch_s)
        return Trial(fault, left[0] - t0, left[1], None if rest is None else rest[0] - t0)
    finally:
        monitor.end(fault, side)


@contextlib.contextmanager
def guard_cell(folder: Path, guard: bool = True) -> Iterator[tuple[ControllerSide, tuple[Path, Path]]]:
    """The controller side and the cell's configuration and key files, for :func:`run_trial`."""
    with ControllerSide(folder / ("guarded" if guard else "baseline"), guard) as side:
        yield side, cell_file(side.folder, side)
