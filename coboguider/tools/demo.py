"""``coboguider demo``: the live monitor on an emulated cell, end to end, no hardware.

Everything that talks to hardware is the real code path, against protocol-level emulators:

- the UR10: :mod:`coboguider.emulators.ur_controller` in its own process (RTDE, dashboard,
  script port) playing the simulated part-supply cycle; the real ur_rtde client talks to it;
- the RecyGlide bracelet: :class:`~coboguider.emulators.recyglide.RecyGlideEmulator` on a
  pseudo-terminal, driven by pyserial;
- the mocap: :class:`~coboguider.emulators.mocap_sender.MocapSender` streaming the simulated
  worker's hand (:class:`~coboguider.sim.HandModel`) over UDP at 500 Hz (:data:`MOCAP_RATE_HZ`), signed with a throw-away
  key made for the run (``mocap.key`` in the recording folder). The hand reacts to what
  the bracelet emulator renders: a cue switched on is a stimulus, so the worker withdraws
  after the reaction time, as in the paper's study.

The demo uses the recommended reaction (docs/cell-setup.md): the emulated cell runs its own
program, and a PSD breach drives a digital output low that is wired to the controller's
safeguard-stop input (``safeguard_output``); the robot's safety system stops it, and its
program continues where it was once the output is high again (the cell's Safeguard Reset left
unconfigured: automatic reset; UR's default is a reset button). The speed slider slows the
robot while WARN. Every stop is confirmed on the controller's own state and the joint speeds,
and escalated to a dashboard ``pause`` if it does not hold in time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from coboguider.config import CellConfig
from coboguider.core.latency import LatencySummary
from coboguider.core.processes import die_with_parent, realtime, terminate
from coboguider.core.reasons import format_stop_onsets, stop_onsets
from coboguider.core.state import Level
from coboguider.emulators.mocap_sender import MocapSender, Motion
from coboguider.errors import DeviceError
from coboguider.io.mocap.keys import SigningKey, load_key_file, new_key_ring, write_key_file
from coboguider.io.robot.probes import probe_rtde
from coboguider.live import Cell, LiveLoop, LoopStats, ViewerSink
from coboguider.sim import ForearmTracker, HandModel, RobotProgram, forearm_tracker

if TYPE_CHECKING:
    from coboguider.emulators.recyglide import RecyGlideEmulator

log = logging.getLogger(__name__)

DEMO_HOST = "127.0.0.1"
MOCAP_RATE_HZ = 500.0
"""Rate of the emulated mocap, Hz. The paper's tracker streams at 2 kHz, from its own machine; this
sender runs in the monitor's process, where 2 kHz of signing, sending, receiving and checking
takes the GIL from the monitor loop it feeds (measured on a 2-core VM: robot samples assessed up
to 1 s late, the reaction-time demo ending most trials as input faults). The monitor at 2 kHz is
measured with a sender in a process of its own (``coboguider bench --live``, tests/test_mocap_receiver.py)."""


@dataclass
class DemoResult:
    """What a live run (demo or real cell) did and where it left its recording; ``stimuli``
    and ``withdrawals`` are the simulated worker's (None on a real cell)."""

    recording: Path
    stats: LoopStats
    latency: dict
    stops_sent: int
    resumes_sent: int
    stimuli: int | None
    withdrawals: int | None
    mocap_counters: dict
    haptic_stats: object
    recorder_dropped: int
    mocap_authentication: str


def demo_config(host: str = DEMO_HOST) -> CellConfig:
    """The embedded defaults (the recommended safeguard-output reaction), slowing while WARN."""
    base = CellConfig()
    robot = dataclasses.replace(base.robot, host=host, speed_scaling=True)
    mocap = dataclasses.replace(base.mocap, bind_host=host, bind_port=0, allowed_sources=(host,))
    return dataclasses.replace(base, robot=robot, mocap=mocap)


def emulator_args(config: CellConfig, drives_robot: bool = False) -> list[str]:
    """Emulator options for the cell of ``config``: its robot model, the safeguard-stop input
    wired to the configured output when a reaction uses it, with automatic Safeguard Reset (as
    the integrator sets up the cell, docs/cell-setup.md), and no program running when CoboGuider
    drives the robot itself."""
    r = config.robot
    wired = "safeguard_output" in (r.reaction, *r.escalation)
    return (
        ["--model", r.model]
        + (["--safeguard-output", str(r.safeguard_output), "--safeguard-reset", "automatic"] if wired else [])
        + (["--program", "stopped"] if drives_robot else [])
    )


def start_robot_emulator(
    trajectory: Path, host: str, log_path: Path, timeout_s: float = 60.0, extra: list[str] | None = None
) -> subprocess.Popen:
    """Start the UR controller emulator process (``extra``: more of its options) and wait until RTDE answers."""
    log_file = open(log_path, "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "coboguider.emulators.ur_controller",
            "--host",
            host,
            "--trajectory",
            str(trajectory),
            "--log-level",
            "WARNING",
            *(extra or []),
        ],
        stdout=log_file,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        preexec_fn=die_with_parent,
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise DeviceError(f"robot emulator exited with code {proc.returncode}; see {log_path}")
        if probe_rtde(host, 0.5) is None:
            time.sleep(0.3)  # an emulator that could not bind (address in use) has exited by now
            if proc.poll() is None:
                return proc
            raise DeviceError(f"robot emulator exited (is another controller on {host}?); see {log_path}")
        time.sleep(0.1)
    proc.kill()
    raise DeviceError(f"robot emulator on {host} did not answer within {timeout_s:.0f} s; see {log_path}")


class SimulatedWorker:
    """Drives the hand model: follows the robot program, reacts to the bracelet's cues.

    Args:
        hand: the hand model streamed by the mocap sender.
        bracelet: the bracelet emulator (its rendered state is what the worker feels).
        loop: the live loop (for the robot's newest joint velocities).
        t0: the mocap sender's time origin (``time.monotonic()`` at its start), s.
    """

    def __init__(self, hand: HandModel, bracelet, loop: LiveLoop, t0: float, period_s: float = 0.002):
        self.hand, self.bracelet, self.loop, self.t0, self.period_s = hand, bracelet, loop, t0, period_s
        self.tau_s = 0.0
        self.stimuli = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="simulated-worker", daemon=True)

    def start(self) -> SimulatedWorker:
        self._thread.start()
        return self

    def _run(self) -> None:
        felt = False
        last = time.monotonic()
        while not self._stop.wait(self.period_s):
            now = time.monotonic()
            robot = self.loop.robot
            # The program time advances while the emulated robot moves (it pauses when stopped).
            if robot is not None and (abs(robot.qd).max() > 1e-3 or self.tau_s == 0.0):
                self.tau_s += now - last
            last = now
            t = now - self.t0
            self.hand.follow_program(self.tau_s, t)
            state = self.bracelet.state
            on = state.mode != "OFF" and (state.mode == "STOP" or state.left > 0 or state.right > 0)
            if on and not felt:
                self.hand.stimulate(t)
                self.stimuli += 1
            felt = on

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


class EmulatedCell:
    """The emulators of a cell and a :class:`~coboguider.live.Cell` on top, as a context manager.

    Args:
        folder: recording folder (new); the emulator log and trajectory go there too.
        config: cell configuration; robot host, serial port and mocap address are replaced
            by the emulators'. Without ``mocap.key_file`` (and without ``allow_unsigned``) a
            throw-away key file is written to ``folder/mocap.key``; the sender signs with the
            key file's first key (:attr:`mocap_key`, None when unsigned).
        trajectory: CSV ``t,q0..q5`` the emulated robot plays (default: the simulated
            part-supply cycle).
        motion: where the worker's hand is, elapsed time (s) -> (position m, velocity m/s); the
            sender streams the tracker that puts the configuration's ``hand`` part there
            (:func:`~coboguider.sim.forearm_tracker`: facing the robot from the bench).
        auto_resume, drives_robot, viewer: as for :class:`~coboguider.live.Cell`.
        bracelet_process: run the bracelet emulator in its own process (like a real device: it
            then competes for no CPU time in the monitor's process) instead of a thread whose
            rendered state tests can read (``self.bracelet``).
        emulator_options: the robot emulator's options (model, wiring...) instead of those
            :func:`emulator_args` derives from the configuration (a miswired cell, say).
    """

    def __init__(
        self,
        folder: str | Path,
        config: CellConfig | None = None,
        *,
        trajectory: Path | None = None,
        motion=None,
        auto_resume: bool = True,
        drives_robot: bool = False,
        viewer: ViewerSink | None = None,
        mocap_rate_hz: float = MOCAP_RATE_HZ,
        session: dict | None = None,
        bracelet_process: bool = False,
        emulator_options: list[str] | None = None,
    ):
        self.folder = Path(folder)
        self.config = config or demo_config()
        self.trajectory, self.motion = trajectory, motion
        self.auto_resume, self.drives_robot, self.viewer = auto_resume, drives_robot, viewer
        self.mocap_rate_hz = mocap_rate_hz
        self.session = session or {}
        self.bracelet_process = bracelet_process
        self.emulator_options = emulator_options
        self._bracelet_proc: subprocess.Popen[str] | None = None
        self._emulator: subprocess.Popen[bytes] | None = None
        self._scheduling = contextlib.ExitStack()
        self.bracelet: RecyGlideEmulator | None = None
        self._cell: Cell | None = None
        self.mocap_key: SigningKey | None = None

    def __enter__(self) -> EmulatedCell:
        from coboguider.emulators.recyglide import RecyGlideEmulator

        self.folder.mkdir(parents=True, exist_ok=False)
        # The emulators stand in for hardware with computers of its own (a controller with a
        # real-time OS, a mocap PC, the bracelet's microcontroller): they start at the cell's
        # real-time priority, so that a busy test machine does not delay them either.
        self._scheduling = contextlib.ExitStack()
        self._scheduling.enter_context(realtime(self.config.live.rt_priority, "the emulated cell"))
        if self.trajectory is None:
            self.trajectory = RobotProgram().write_trajectory_csv(self.folder / "program.csv", rate_hz=125.0)
        try:
            self._emulator = start_robot_emulator(
                self.trajectory,
                self.config.robot.host,
                self.folder / "robot-emulator.log",
                extra=self.emulator_options
                if self.emulator_options is not None
                else emulator_args(self.config, self.drives_robot),
            )
            link = self.folder / "recyglide"  # a symlink: stays valid when the bracelet comes back
            if self.bracelet_process:
                bracelet_proc = self._bracelet_proc = subprocess.Popen(
                    [sys.executable, "-m", "coboguider.emulators.recyglide", "--link", str(link)],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    text=True,
                    preexec_fn=die_with_parent,
                )
                assert bracelet_proc.stdout is not None  # narrows the type: stdout=PIPE
                bracelet_proc.stdout.readline()  # the pty path, once it is served
            else:
                self.bracelet = RecyGlideEmulator(link=link)
                self.bracelet.start()
            port = str(link)
            # the first worker wears the emulated bracelet; the others' bracelets are not emulated
            first, *others = self.config.workers
            workers = (
                dataclasses.replace(first, bracelet_port=port),
                *(dataclasses.replace(w, bracelet_port="") for w in others),
            )
            config = dataclasses.replace(self.config, workers=workers)
            config, self.mocap_key = with_mocap_key(config, self.folder / "mocap.key")
            self.config = config
            self._cell = Cell(
                config,
                self.folder,
                auto_resume=self.auto_resume,
                drives_robot=self.drives_robot,
                viewer=self.viewer,
                session={"kind": "emulated cell", **self.session},
            ).__enter__()
            self.t0 = time.monotonic()
            if self.motion is not None:
                tracker = forearm_tracker(config)
                self.sender = MocapSender(
                    self.cell.receiver.address,
                    motion=tracker_motion(self.motion, tracker),
                    rate_hz=self.mocap_rate_hz,
                    body_id=tracker.mocap_id,
                    orientation_xyzw=tuple(tracker.orientation_xyzw.tolist()),
                    source=(config.mocap.allowed_sources[0], 0),
                    key=self.mocap_key,
                ).start()
                self.cell.add_cleanup(self.sender.stop)
        except BaseException:
            self.__exit__()
            raise
        return self

    @property
    def cell(self) -> Cell:
        """The live cell on the emulators (inside the ``with`` block only)."""
        if self._cell is None:
            raise RuntimeError("EmulatedCell.cell is there only inside its with block")
        return self._cell

    @property
    def loop(self) -> LiveLoop:
        return self.cell.loop

    def __exit__(self, *exc: object) -> None:
        if self._cell is not None:
            self._cell.__exit__()  # the robot link disconnects before its emulator goes (field notes)
        if self.bracelet is not None:
            self.bracelet.stop()
        if self._bracelet_proc is not None:
            terminate(self._bracelet_proc)
        if self._emulator is not None:
            terminate(self._emulator)
            self._emulator = None
        self._scheduling.close()


def with_mocap_key(config: CellConfig, throw_away: Path) -> tuple[CellConfig, SigningKey | None]:
    """The configuration with a key file (a new throw-away one at ``throw_away`` unless it names
    one or allows unsigned datagrams) and the key a sender signs with (None: unsigned)."""
    m = config.mocap
    if not m.key_file and not m.allow_unsigned:
        write_key_file(throw_away, new_key_ring())
        config = dataclasses.replace(config, mocap=dataclasses.replace(m, key_file=str(throw_away)))
    key_file = config.mocap.key_file
    return config, (load_key_file(key_file).signing_key() if key_file else None)


def tracker_motion(hand_motion: Motion, tracker: ForearmTracker) -> Motion:
    """The motion of the tracker whose ``hand`` part follows ``hand_motion`` (same velocities: the
    tracker does not turn)."""

    def motion(t_s: float):
        state = hand_motion(t_s)
        return None if state is None else (tracker.position(state[0]), state[1])

    return motion


def run_demo(
    duration_s: float = 20.0,
    out_dir: str | Path | None = None,
    seed: int = 0,
    config: CellConfig | None = None,
    viewer: ViewerSink | None = None,
) -> DemoResult:
    """Run the emulated cell (``config``, default :func:`demo_config`) with the simulated worker
    for ``duration_s`` (s); Ctrl-C ends it early."""
    folder = Path(out_dir) if out_dir else Path("recordings") / time.strftime("demo-%Y%m%d-%H%M%S")
    program = RobotProgram()
    hand = HandModel(program, seed=seed, feedback="haptic")
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        with EmulatedCell(
            folder, config, motion=hand.state, viewer=viewer, session={"seed": seed, "duration_s": duration_s}
        ) as emulated:
            cell = emulated.cell
            worker = SimulatedWorker(hand, emulated.bracelet, cell.loop, emulated.t0).start()
            cell.add_cleanup(worker.stop)

            def stop_when_interrupted() -> None:
                interrupted.wait(duration_s + 5)
                cell.stop()

            threading.Thread(target=stop_when_interrupted, daemon=True).start()
            stats = cell.run(duration_s)
            withdrawals = sum(1 for s in hand.stimuli if s.outcome == "withdrew")
            return result_of(cell, stats, worker.stimuli, withdrawals)
    finally:
        signal.signal(signal.SIGINT, previous)


def result_of(cell: Cell, stats: LoopStats, stimuli: int | None = None, withdrawals: int | None = None) -> DemoResult:
    """Collect what a cell run did."""
    return DemoResult(
        Path(cell.folder),
        stats,
        LatencySummary.of(stats.latencies_s).as_us(),
        cell.reactions.stops_sent,
        cell.reactions.resumes_sent,
        stimuli,
        withdrawals,
        cell.receiver.counters(),
        cell.haptic.stats(),
        cell.recorder.dropped,
        cell.receiver.authentication,
    )


def recorded_stops(recording: Path) -> str:
    """The recording's STOP onsets split into proximity and fail-safe by their reasons' kinds, with
    counts per reason (a recording made before the kinds were recorded: counted apart)."""
    from coboguider.recording import ASSESSMENT_FILE, read_assessments

    try:
        table = read_assessments(Path(recording) / ASSESSMENT_FILE)
    except (OSError, ValueError) as exc:
        return f"STOPs by reason: not available ({exc})"
    return format_stop_onsets(stop_onsets((table.level == Level.STOP).tolist(), table.reason))


def format_demo(result: DemoResult) -> str:
    """A readable summary of a live run."""
    s = result.stats
    lines = [
        f"recording: {result.recording}",
        f"monitor steps: {s.steps} (robot samples {s.robot_samples}, mocap samples {s.body_samples}, "
        f"assessed newest-wins skips {s.skipped_newest_wins})",
        "time per level: " + ", ".join(f"{k} {v}" for k, v in s.levels.items()),
        f"robot stopped {result.stops_sent} times, resumed {result.resumes_sent} times",
        recorded_stops(result.recording),
        f"minimum distance: {s.min_distance_m:.3f} m"
        if math.isfinite(s.min_distance_m)
        else "minimum distance: none (no step had valid robot and body data)",
    ]
    for what, count in (("robot", s.robot_samples), ("body (mocap)", s.body_samples)):
        if count == 0:
            lines.append(f"WARNING: no {what} data ever arrived: every step was a fail-safe STOP")
    if result.stimuli is not None:
        lines.insert(
            -1, f"haptic stimuli felt by the simulated worker: {result.stimuli}, withdrawals: {result.withdrawals}"
        )
    lines += [f"  {link:16s} {d:.3f} m" for link, d in s.min_distance_per_link_m.items()]
    lat = result.latency
    lines.append(f"latency sample arrival -> haptic cue: median {lat['median_us']:.0f} µs, p99 {lat['p99_us']:.0f} µs")
    lines.append(
        f"mocap: {result.mocap_counters.get('accepted', 0)} accepted, "
        f"{sum(v for k, v in result.mocap_counters.items() if k not in ('accepted',))} dropped or counted; "
        f"{result.mocap_authentication}"
    )
    if result.mocap_authentication.startswith("UNSIGNED"):
        lines.append("WARNING: the mocap accepted unsigned datagrams: any host on its network could move the hand")
    if result.recorder_dropped:
        lines.append(f"WARNING: {result.recorder_dropped} rows could not be recorded")
    return "\n".join(lines)
