"""The cell configuration's dataclasses: safety parameters, robot, tool, tracked body parts and
hardware links, with the names of the monitored links and the allowed choices.

Every value is SI (m, s, m/s, rad). :mod:`coboguider.config.load` builds them from TOML,
:mod:`coboguider.config.validate` checks them.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field, replace
from typing import Any

from coboguider.config.kinds import (  # noqa: F401  (re-exported: the configuration's names)
    TCP_LINK,
    TOOL_LINK,
    UR10_LINKS,
    BodyShape,
    ConfigError,
    GuardStop,
    OnLost,
    PsdMode,
    Reaction,
    ToolShapeKind,
)
from coboguider.config.validate import validate
from coboguider.core.field import IsoSeparation
from coboguider.core.ur_models import ModelName, URModel, ur_model


@dataclass(frozen=True)
class SafetyConfig:
    """Safety parameters. Defaults are the paper's values (Rakhmatulin et al., CoboGuider).

    Attributes:
        psd_m: protective separation distance ``d_ps``, m (paper sec. V assembly study: 0.25;
            sec. IV reaction-time experiment: 0.20). Used when ``psd_mode == "constant"``.
        psd_mode: ``"constant"`` (``psd_m``) or ``"iso"`` (ISO/TS 15066 ``S_p`` from the
            measured speeds of every link and body and the stopping data in ``iso``).
        iso: ISO/TS 15066 stopping data, used when ``psd_mode == "iso"``.
        pdd_m: potentially dangerous distance, m (paper sec. V: 0.4); a study metric only.
        d_hmax_m: maximum haptic activation distance ``d_hmax``, m (UR10 reach: 1.3).
        reaction_time_s: the cell's reaction time ``t_r``, s (paper sec. IV: 0.3243 ± 0.0715, the
            mean): the HPF's for every worker without their own (:attr:`Worker.reaction_time_s`).
        hand_accel_m_s2: bound on a body part's acceleration towards the robot, m/s^2: where a
            part moves towards a link faster than ``hand_speed_threshold_m_s`` (``"iso"`` mode: the
            part's own speed; else the pair's approach speed), the HPF grows by what such a speed-up
            adds within ``t_r`` (closing in, and in ``"iso"`` mode the PSD's growth with the body's
            speed), so a WARN leads its STOP by ``t_r`` once a reach has started
            (:func:`~coboguider.core.field.haptic_radius`). 0: the paper's HPF (constant approach speed).
        hand_start_accel_m_s2: the same bound for a part that does not move towards the link
            (a reach not begun), m/s^2: the HPF of a part at rest grows by what a reach starting
            now at this acceleration adds within ``t_r``, so a STOP that follows a reach's start
            by less than ``t_r`` is warned of before it starts (docs/ssm.md: what it costs).
            0: none (the paper's HPF).
        robot_accel_m_s2: the robot's side of the same: the largest acceleration of a link's
            witness point towards the body part the HPF takes, m/s^2. The monitor measures each
            link's acceleration from the joint speeds of successive robot samples (``J(q) q̈``), and
            where the link speeds up towards the part the HPF grows by what that adds within ``t_r``
            (closing in, and in ``"iso"`` mode the PSD's growth with the robot's speed), taken up to
            this bound (docs/ssm.md, "The robot's side"). 0: none (the paper's HPF).
        k_r, k_h: weights of robot and body velocity in ``v_wRH`` (paper eq. 4: 1 and 1).
        hand_speed_threshold_m_s: hand speed that counts as an intentional movement, m/s
            (paper sec. IV: 0.1).
        hysteresis_m: a level is released only once every distance is this far, m, beyond
            the boundary that raised it.
        release_hold_s: ... and has stayed so for this long, s.
        stale_limit_s: a robot or body sample older than this means STOP, s.
        imu_only_limit_s: a tracker without optical fix for longer than this means STOP, s.
        fixed_d_ha_m: when set, a constant activation distance replacing eq. 3, m
            (the paper's reaction-time experiment used 0.40).
        screen_pairs: read witness points and velocities only for the pairs that could be inside,
            or within ``hysteresis_m`` of, their PSD or HPF at the largest link and body speeds
            (:func:`~coboguider.monitor.decision.screen_pairs`): the same levels, and the same
            deciding pair and values wherever it decides the level; live and replay alike. Off:
            on this project's VM the screen costs more than the reads it saves (docs/latency.md).
    """

    psd_m: float = 0.25
    psd_mode: PsdMode = "constant"
    iso: IsoSeparation = field(default_factory=IsoSeparation)
    pdd_m: float = 0.4
    d_hmax_m: float = 1.3
    reaction_time_s: float = 0.3243
    hand_accel_m_s2: float = 0.0
    hand_start_accel_m_s2: float = 0.0
    robot_accel_m_s2: float = 0.0
    k_r: float = 1.0
    k_h: float = 1.0
    hand_speed_threshold_m_s: float = 0.1
    hysteresis_m: float = 0.02
    release_hold_s: float = 0.2
    stale_limit_s: float = 0.05
    imu_only_limit_s: float = 0.2
    fixed_d_ha_m: float | None = None
    screen_pairs: bool = False


@dataclass(frozen=True)
class ToolShape:
    """A tool or payload on the flange, as a primitive in the ``tool0`` frame.

    Attributes:
        shape: ``"box"``, ``"cylinder"`` or ``"capsule"`` (axis along the shape's local z).
        size_m: box: full lengths (x, y, z); cylinder/capsule: (radius, length); m.
        xyz_m: position of the shape centre in ``tool0``, m.
        rpy_rad: orientation (roll, pitch, yaw) of the shape in ``tool0``, rad.
    """

    shape: ToolShapeKind
    size_m: tuple[float, ...]
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class HeartbeatConfig:
    """The heartbeat the robot side checks (``[robot.heartbeat]``, docs/cell-setup.md "Heartbeat").

    Attributes:
        enabled: the monitor writes the heartbeat (needs a reaction other than ``observe``).
        period_s: the monitor writes the counter (and toggles ``output``) at most this often, s.
        timeout_s: the guard in the cell's program stops the robot when the counter has not
            changed for this long, s (a few controller cycles above the stale limit).
        input_register: RTDE input integer register of the counter (ur_rtde's IO interface
            writes 18-22).
        guard_register: RTDE output integer register where the guard reports its state (0
            watching, 1 tripped, 2 tripped and STOP seen).
        guard_stop: the stop the guard brings the robot to: ``"safeguard_output"`` (the
            safeguard output low), ``"protective_stop"`` or ``"halt"`` (the program ends).
        output: standard digital output (0-7) carrying the square wave for an external
            watchdog relay; -1: none.
    """

    enabled: bool = True
    period_s: float = 0.02
    timeout_s: float = 0.1
    input_register: int = 18
    guard_register: int = 18
    guard_stop: GuardStop = "safeguard_output"
    output: int = 1


@dataclass(frozen=True)
class RobotConfig:
    """The robot and how CoboGuider talks to it.

    Attributes:
        model: the robot model, ``"ur10"`` (CB3) or ``"ur10e"`` (e-Series): kinematics,
            collision shapes, joint limits and default RTDE rate (:mod:`coboguider.core.ur_models`).
        links: monitored links (subset of :data:`UR10_LINKS`).
        tool: optional tool/payload shape, monitored as link ``"tool"``.
        tcp_xyz_m: tool centre point in ``tool0``, m (the paper's TCP-only baseline watches it).
        tcp_only: monitor the TCP point only, the paper's method, instead of the whole arm.
        model_check_limit_m: the controller's ``actual_TCP_pose`` and the monitor's forward
            kinematics of the same ``q`` with ``tcp_xyz_m`` may disagree by this much, m; beyond
            it the model, the TCP or the base is wrong: STOP (a factory calibration accounts
            for a few mm, on some robots centimetres: ``coboguider calibrate`` measures it over
            its poses and writes this limit, docs/frames-and-models.md).
        host: robot controller address (ur_rtde).
        frequency_hz: RTDE output frequency, Hz; unset: the model's rate (125 CB3, 500 e-Series).
            A CB3 streams at most 125 Hz: more is a configuration error.
        reaction: what a STOP sends (:data:`Reaction`): ``"safeguard_output"`` (recommended: a
            digital output wired to a safeguard-stop input), ``"pause"`` (dashboard pause),
            ``"slider"`` (speed slider to 0.01), the script reactions ``"stop_j"``,
            ``"speed_stop"``, ``"protective_stop"`` (only with ``external_control_urcap`` or
            where CoboGuider drives the robot itself), or ``"observe"`` (nothing is sent).
        escalation: reactions tried in turn when a stop is not confirmed (robot not at rest
            within ``stopping_time_s`` after ``stop_retries`` more attempts).
        safeguard_output: standard digital output (0-7) wired to the safeguard-stop input.
        external_control_urcap: the cell's program embeds ur_rtde's External Control URCap (the
            script reactions then act through it).
        stopping_time_s: a stop is confirmed when the robot is at rest within this time after
            it was sent, s: longer than the robot's stopping time (UR's stopping data,
            ``[safety.iso]``'s :attr:`~coboguider.core.field.IsoSeparation.stopping_time_s`: 0.5 s
            from 1.5 m/s at 10 kg on a UR10) plus its reaction and the link's round trip.
        stop_retries: attempts of a reaction beyond the first before escalating.
        rest_speed_rad_s: the robot is at rest when every joint is slower than this, rad/s.
        slider_release_s: the speed slider goes back up only once CLEAR has held this long, s.
        speed_scaling: scale the speed slider with the level (``warn_speed_fraction`` while
            WARN and STOP).
        warn_speed_fraction: speed slider while WARN, in [0.01, 1].
        separation_scaling: ISO/TS 15066 speed and separation monitoring: the speed slider keeps
            ``S_p <= d`` for every pair (needs ``safety.psd_mode = "iso"``;
            :mod:`coboguider.live.reaction_policy`).
        slider_stop_below: with ``separation_scaling``, where the slider would have to go below
            this the reaction is STOP, in [0.01, 1].
        slider_raise_per_s: with ``separation_scaling``, the slider's largest rise per second, 1/s (a rise
            is foreseen by the slider's prediction; this only damps chatter, and the controller's
            own acceleration limit keeps the robot's speed-up slower still).
        call_deadline_s: deadline of every blocking robot call, s.
        heartbeat: the heartbeat the cell's program and a watchdog relay check.
        pause_deadline_s: deadline of a dashboard ``pause``, s: the dashboard answers it once
            pausing is complete (UR's dashboard server, from 3.3), so it must be longer than the
            robot's stopping time from full speed at the cell's payload (UR's stopping-time data).
        upper_range_registers: ur_rtde's ``RTDEIOInterface`` claims input registers 42-47
            instead of 18-23 (for a cell whose fieldbus or other RTDE client holds those).
    """

    model: ModelName = "ur10e"
    links: tuple[str, ...] = UR10_LINKS
    tool: ToolShape | None = None
    tcp_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tcp_only: bool = False
    model_check_limit_m: float = 0.005
    host: str = "127.0.0.1"
    frequency_hz: float | None = None
    reaction: Reaction = "safeguard_output"
    escalation: tuple[Reaction, ...] = ("pause",)
    safeguard_output: int = 0
    external_control_urcap: bool = False
    stopping_time_s: float = 1.0
    stop_retries: int = 1
    rest_speed_rad_s: float = 0.01
    slider_release_s: float = 0.5
    speed_scaling: bool = False
    warn_speed_fraction: float = 0.3
    separation_scaling: bool = False
    slider_stop_below: float = 0.05
    slider_raise_per_s: float = 4.0
    call_deadline_s: float = 0.5
    heartbeat: HeartbeatConfig = field(default_factory=HeartbeatConfig)
    pause_deadline_s: float = 2.0
    upper_range_registers: bool = False

    @property
    def ur_model(self) -> URModel:
        """The published data of :attr:`model`."""
        return ur_model(self.model)

    @property
    def arm_links(self) -> tuple[str, ...]:
        """The whole-arm method's shapes, in the monitor's order: :attr:`links`, then ``"tool"``."""
        return tuple(self.links) + ((TOOL_LINK,) if self.tool else ())

    @property
    def monitored_links(self) -> tuple[str, ...]:
        """What the monitor watches, in the order of its per-pair columns: ``("tcp",)`` for the
        TCP-only method (:attr:`tcp_only`), else :attr:`arm_links`."""
        return (TCP_LINK,) if self.tcp_only else self.arm_links

    @property
    def rtde_frequency_hz(self) -> float:
        """The RTDE rate to ask for, Hz: :attr:`frequency_hz`, or the model's rate when unset."""
        return self.ur_model.rtde_frequency_hz if self.frequency_hz is None else self.frequency_hz


@dataclass(frozen=True)
class BodyPart:
    """A monitored body part: a sphere or a capsule placed in the frame of the tracker that carries it.

    The tracker frame (docs/body-parts.md, :mod:`coboguider.monitor.cues`): ``+x`` along the forearm from
    elbow to hand, ``+z`` out of the back of the forearm. A tracker may carry several parts; the
    parts of one tracker share its ``mocap_id`` and its ``tracker`` name.

    Attributes:
        name: part name, e.g. ``"hand"``; the name of the part's columns in recordings.
        radius_m: sphere radius, or the capsule's radius, m.
        mocap_id: id of the part's tracker in mocap datagrams.
        tracker: name of that tracker; empty: the part's own name (one part per tracker, the
            older form).
        shape: ``"sphere"`` or ``"capsule"`` (coal ``Capsule``: the segment of ``length_m``
            along its own ``z`` axis, swept by a ball of ``radius_m``).
        length_m: a capsule's segment length (between its two hemisphere centres), m.
        xyz_m: the part's centre in the tracker frame, m.
        rpy_rad: the part's orientation in the tracker frame (roll, pitch, yaw), rad; a capsule's
            axis is the ``z`` axis of this rotation (``(0, pi/2, 0)``: along the forearm).
        worker: name of the worker the part belongs to (``[[worker]]``).
    """

    name: str
    radius_m: float
    mocap_id: int = 0
    tracker: str = ""
    shape: BodyShape = "sphere"
    length_m: float = 0.0
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    worker: str = "worker"

    @property
    def tracker_name(self) -> str:
        """The name of the tracker that carries the part (``tracker``, or else ``name``)."""
        return self.tracker or self.name

    @property
    def on_tracker(self) -> bool:
        """True for a sphere centred on its tracker: placed without the tracker's orientation."""
        return self.shape == "sphere" and not any(self.xyz_m)


PAPER_BODY_PARTS = (
    BodyPart("hand", 0.09, tracker="forearm", xyz_m=(0.12, 0.0, 0.0)),
    BodyPart(
        "forearm",
        0.05,
        tracker="forearm",
        shape="capsule",
        length_m=0.22,
        xyz_m=(-0.09, 0.0, 0.0),
        rpy_rad=(0.0, 1.5707963267948966, 0.0),
    ),
)
"""The paper's set-up (sec. III: tracker and bracelet on the right forearm, near the wrist): the hand
as a sphere 0.12 m ahead of the tracker along the forearm (covering wrist to fingertips, 0.03 to
0.21 m ahead), the forearm as a capsule from the tracker back to the elbow (0.25 m)."""


@dataclass(frozen=True)
class Worker:
    """A worker: the body parts that name it, and the bracelet that warns them.

    Attributes:
        name: the worker's name (``BodyPart.worker``).
        bracelet_port: serial device of the worker's bracelet; empty: the worker has none (the
            worker's parts still raise the level and stop the robot). The bracelet's other
            settings are ``[haptic]``'s.
        bracelet_tracker: the tracker the bracelet is strapped on (its orientation tells the
            bracelet which side the threat is on); empty: the tracker of the worker's first part.
        reaction_time_s: the worker's own reaction time ``t_r`` for the HPF of the worker's parts
            (``r_h = V_a t_r``), s; unset: the cell's (``[safety] reaction_time_s``, the paper's
            mean). ``coboguider reaction-time --write-config`` writes a percentile of the
            worker's measured reaction times here.
        reaction_time_source: where :attr:`reaction_time_s` comes from (e.g. the percentile
            and the number of trials it was taken over), said in every run's summary.
    """

    name: str = "worker"
    bracelet_port: str = "/dev/rfcomm0"
    bracelet_tracker: str = ""
    reaction_time_s: float | None = None
    reaction_time_source: str = ""


@dataclass(frozen=True)
class MocapConfig:
    """Mocap UDP link.

    Attributes:
        bind_host, bind_port: address the receiver binds to (loopback by default).
        allowed_sources: sender IP addresses accepted; others are dropped.
        key_file: path of the key file whose keys sign the datagrams (``coboguider keygen``;
            mode 0600; see docs/mocap-protocol.md). Required unless ``allow_unsigned``.
        allow_unsigned: also accept unsigned (version 1) datagrams. On purpose only: anybody
            who can send to the port can then move the tracked body parts; every summary,
            recording and the viewer say so.
        rotation, translation_m: rigid transform mocap frame -> robot base frame
            (row-major 3x3 rotation, translation in m).
        cell_id: this cell's id (0 .. 2**32 - 1): every version 3 datagram names the cell it is
            for, inside its tag, and datagrams for another cell are dropped (``wrong_cell``).
            Give every cell that shares a key its own id; the bridge is told it (``--cell``).
        challenge_period_s: time between two freshness challenges to each bridge, s: every
            datagram's age is bounded by the round trip of the newest challenge it echoes.
        allow_unchallenged: also accept signed datagrams whose freshness no challenge proves
            (version 2 bridges, or bridges that cannot receive); on purpose only: a delay there
            from the first datagram goes unnoticed. Summaries and recordings say ``UNCHALLENGED``.
    """

    bind_host: str = "127.0.0.1"
    bind_port: int = 50555
    allowed_sources: tuple[str, ...] = ("127.0.0.1",)
    key_file: str = ""
    allow_unsigned: bool = False
    rotation: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cell_id: int = 1
    challenge_period_s: float = 0.01
    allow_unchallenged: bool = False


@dataclass(frozen=True)
class HapticConfig:
    """Serial link to the haptic bracelet (CoboGuider's haptic protocol, docs/haptic-protocol.md).

    Every bracelet's settings; each worker names its own bracelet's serial port
    (:attr:`Worker.bracelet_port`; ``port`` here is read as the one worker's port when no
    ``[[worker]]`` is configured, the older form).

    Attributes:
        baudrate: serial baud rate.
        on_lost: what the robot does while the bracelet is unreachable: ``"slow"`` or ``"stop"``.
        warn_floor: the weakest WARN cue, in [0, 1]: every WARN cue is at least this strong, so
            the bracelet says what the level says, also at the HPF boundary (where the graded
            intensity is 0) and while WARN is held by the hysteresis after the body left the
            field. 0: the paper's graded intensity alone (the worker feels nothing there).
    """

    baudrate: int = 115200
    on_lost: OnLost = "slow"
    warn_floor: float = 0.2


@dataclass(frozen=True)
class LiveConfig:
    """How the live monitor runs on its computer (see docs/latency.md).

    Attributes:
        cpus: CPU numbers the monitor process's threads run on while monitoring; empty: any.
            A core the other programs (and the robot link's child process) do not use keeps
            the loop's caches warm and its wake-ups prompt.
        busy_poll: the loop polls its inputs instead of sleeping between samples, using one
            core fully. Only with a core of its own (``cpus``): on a virtual machine, waking a
            sleeping core costs more than the monitor step. Not with ``rt_priority`` (the
            kernel stalls a real-time thread that never sleeps for 50 ms of every second).
        rt_priority: SCHED_FIFO priority (1-99) of the monitor process's threads and of the
            processes it starts (the robot link), 0: normal scheduling. A monitor that waits
            behind other busy programs takes samples late, and a late sample is a fail-safe
            STOP (:func:`coboguider.core.processes.realtime`). Needs ``CAP_SYS_NICE`` (root, or an
            ``rtprio`` limit); without it a warning says so and the monitor runs at normal priority.
    """

    cpus: tuple[int, ...] = ()
    busy_poll: bool = False
    rt_priority: int = 20


@dataclass(frozen=True)
class CellConfig:
    """The whole cell configuration."""

    safety: SafetyConfig = field(default_factory=SafetyConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    bodies: tuple[BodyPart, ...] = PAPER_BODY_PARTS
    workers: tuple[Worker, ...] = (Worker(),)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    haptic: HapticConfig = field(default_factory=HapticConfig)
    live: LiveConfig = field(default_factory=LiveConfig)

    def with_robot(self, **changes: Any) -> CellConfig:
        """A copy with some robot parameters changed (validated), e.g. ``with_robot(tcp_only=True)``."""
        return _validated(replace(self, robot=replace(self.robot, **changes)))

    @property
    def trackers(self) -> dict[int, str]:
        """The trackers that carry the body parts: mocap id -> tracker name."""
        return {b.mocap_id: b.tracker_name for b in self.bodies}

    def with_parts(self, names: Collection[str]) -> CellConfig:
        """A copy with only the named body parts (in :attr:`bodies` order) and the workers they
        belong to: replaying traces that hold some of the configured parts."""
        bodies = tuple(b for b in self.bodies if b.name in names)
        workers = tuple(w for w in self.workers if any(b.worker == w.name for b in bodies))
        return _validated(replace(self, bodies=bodies, workers=workers))

    def worker_parts(self, worker: str) -> tuple[BodyPart, ...]:
        """The body parts of one worker, in :attr:`bodies` order."""
        return tuple(b for b in self.bodies if b.worker == worker)

    def reaction_time_s(self, worker: str) -> float:
        """The reaction time ``t_r`` of a worker's HPF, s: the worker's own
        (:attr:`Worker.reaction_time_s`), else the cell's (``[safety] reaction_time_s``)."""
        own = next((w.reaction_time_s for w in self.workers if w.name == worker), None)
        return self.safety.reaction_time_s if own is None else own

    def reaction_times(self) -> dict[str, dict[str, float | str]]:
        """Each worker's ``t_r`` (s) and where it comes from, for ``session.json`` and the summaries."""
        return {
            w.name: {
                "reaction_time_s": self.reaction_time_s(w.name),
                "source": "the cell's [safety] reaction_time_s"
                if w.reaction_time_s is None
                else f"[[worker]] reaction_time_s: {w.reaction_time_source or 'set by hand'}",
            }
            for w in self.workers
        }

    def bracelet_tracker(self, worker: Worker) -> str:
        """The tracker a worker's bracelet is strapped on (its orientation orients the cue)."""
        return worker.bracelet_tracker or self.worker_parts(worker.name)[0].tracker_name

    def with_haptic(self, **changes: Any) -> CellConfig:
        """A copy with some bracelet parameters changed (validated)."""
        return _validated(replace(self, haptic=replace(self.haptic, **changes)))

    def with_safety(self, **changes: Any) -> CellConfig:
        """A copy with some safety parameters changed (validated)."""
        return _validated(replace(self, safety=replace(self.safety, **changes)))


def _validated(cfg: CellConfig) -> CellConfig:
    """``cfg`` once :func:`coboguider.config.validate.validate` passed it."""
    validate(cfg)
    return cfg
