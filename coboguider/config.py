"""Cell configuration: safety parameters, robot, tool, tracked body parts and hardware links.

The configuration is a TOML file (see ``models/ur10_cell.toml``, which spells out every
default with its source). :func:`load_config` validates it strictly: a missing safety key,
an unknown key, a wrong type, a negative distance, a NaN or an unknown link name is a
:class:`ConfigError` naming the key. All values are SI (m, s, m/s, rad).
"""

from __future__ import annotations

import math
import sys
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import numpy as np

from coboguider.errors import UsageError
from coboguider.field import IsoSeparation, iso_separation_distance
from coboguider.kinematics.ur_models import MODELS, ModelName, URModel, ur_model
from coboguider.processes import RT_PRIORITY_MAX

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

UR10_LINKS = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)
"""Links of the UR10 whose collision meshes are monitored, base to flange."""

TOOL_LINK = "tool"
"""Name of the optional tool/payload shape in link lists and outputs."""
TCP_LINK = "tcp"
"""Name of the TCP point, the only "link" of the paper's TCP-only method, in link lists and outputs."""


PsdMode = Literal["constant", "iso"]
"""How the protective separation distance is set: a constant ``psd_m``, or ISO/TS 15066's ``S_p``."""
ToolShapeKind = Literal["box", "cylinder", "capsule"]
"""The coal shape of a tool/payload."""
OnLost = Literal["slow", "stop"]
"""What the robot does while the bracelet is unreachable."""
Reaction = Literal["safeguard_output", "pause", "slider", "stop_j", "speed_stop", "protective_stop", "observe"]
"""What a STOP makes CoboGuider send to the robot (docs/cell-setup.md; ``coboguider.io.robot.link_config``)."""


class ConfigError(UsageError):
    """Invalid configuration; the message names the offending key."""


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
        reaction_time_s: the worker's reaction time ``t_r``, s (paper sec. IV: 0.3243 ± 0.0715).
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
    """

    psd_m: float = 0.25
    psd_mode: PsdMode = "constant"
    iso: IsoSeparation = field(default_factory=IsoSeparation)
    pdd_m: float = 0.4
    d_hmax_m: float = 1.3
    reaction_time_s: float = 0.3243
    k_r: float = 1.0
    k_h: float = 1.0
    hand_speed_threshold_m_s: float = 0.1
    hysteresis_m: float = 0.02
    release_hold_s: float = 0.2
    stale_limit_s: float = 0.05
    imu_only_limit_s: float = 0.2
    fixed_d_ha_m: float | None = None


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
class RobotConfig:
    """The robot and how CoboGuider talks to it.

    Attributes:
        model: the robot model, ``"ur10"`` (CB3) or ``"ur10e"`` (e-Series): kinematics,
            collision shapes, joint limits and default RTDE rate (:mod:`coboguider.kinematics.ur_models`).
        links: monitored links (subset of :data:`UR10_LINKS`).
        tool: optional tool/payload shape, monitored as link ``"tool"``.
        tcp_xyz_m: tool centre point in ``tool0``, m (the paper's TCP-only baseline watches it).
        tcp_only: monitor the TCP point only, the paper's method, instead of the whole arm.
        model_check_limit_m: the controller's ``actual_TCP_pose`` and the monitor's forward
            kinematics of the same ``q`` with ``tcp_xyz_m`` may disagree by this much, m; beyond
            it the model, the TCP or the base is wrong: STOP (a factory calibration accounts
            for a few mm).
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
            it was sent, s (from the UR10's stopping-time data for the cell's payload and speed).
        stop_retries: attempts of a reaction beyond the first before escalating.
        rest_speed_rad_s: the robot is at rest when every joint is slower than this, rad/s.
        slider_release_s: the speed slider goes back up only once CLEAR has held this long, s.
        speed_scaling: scale the speed slider with the level (``warn_speed_fraction`` while
            WARN and STOP).
        warn_speed_fraction: speed slider while WARN, in [0.01, 1].
        call_deadline_s: deadline of every blocking robot call, s.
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
    stopping_time_s: float = 0.5
    stop_retries: int = 1
    rest_speed_rad_s: float = 0.01
    slider_release_s: float = 0.5
    speed_scaling: bool = False
    warn_speed_fraction: float = 0.3
    call_deadline_s: float = 0.5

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
    """A tracked body part, modelled as a sphere around its tracker.

    Attributes:
        name: part name, e.g. ``"hand"``.
        radius_m: sphere radius, m.
        mocap_id: body id in mocap datagrams.
    """

    name: str
    radius_m: float
    mocap_id: int = 0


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
    """

    bind_host: str = "127.0.0.1"
    bind_port: int = 50555
    allowed_sources: tuple[str, ...] = ("127.0.0.1",)
    key_file: str = ""
    allow_unsigned: bool = False
    rotation: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class HapticConfig:
    """Serial link to the haptic bracelet (CoboGuider's haptic protocol, docs/haptic-protocol.md).

    Attributes:
        port: serial device path.
        baudrate: serial baud rate.
        on_lost: what the robot does while the bracelet is unreachable: ``"slow"`` or ``"stop"``.
        warn_floor: the weakest WARN cue, in [0, 1]: every WARN cue is at least this strong, so
            the bracelet says what the level says, also at the HPF boundary (where the graded
            intensity is 0) and while WARN is held by the hysteresis after the body left the
            field. 0: the paper's graded intensity alone (the worker feels nothing there).
    """

    port: str = "/dev/rfcomm0"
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
            STOP (:func:`coboguider.processes.realtime`). Needs ``CAP_SYS_NICE`` (root, or an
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
    bodies: tuple[BodyPart, ...] = (BodyPart("hand", 0.05),)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    haptic: HapticConfig = field(default_factory=HapticConfig)
    live: LiveConfig = field(default_factory=LiveConfig)

    def with_robot(self, **changes: Any) -> CellConfig:
        """A copy with some robot parameters changed (validated), e.g. ``with_robot(tcp_only=True)``."""
        cfg = replace(self, robot=replace(self.robot, **changes))
        validate(cfg)
        return cfg

    def with_haptic(self, **changes: Any) -> CellConfig:
        """A copy with some bracelet parameters changed (validated)."""
        cfg = replace(self, haptic=replace(self.haptic, **changes))
        validate(cfg)
        return cfg

    def with_safety(self, **changes: Any) -> CellConfig:
        """A copy with some safety parameters changed (validated)."""
        cfg = replace(self, safety=replace(self.safety, **changes))
        validate(cfg)
        return cfg


MODELS_DIR = Path(__file__).resolve().parent / "models"
"""The shipped cell configurations: ``models/`` of the checkout, installed as package data
(``coboguider/models`` links to it), so a non-editable install has them too."""
DEFAULT_CONFIG_PATH = MODELS_DIR / "ur10_cell.toml"

_REQUIRED_SAFETY = ("psd_m", "pdd_m", "d_hmax_m", "reaction_time_s", "k_r", "k_h", "stale_limit_s")


def load_config(path: str | Path | None = None) -> CellConfig:
    """Load and validate a cell configuration; ``None`` gives the embedded defaults."""
    if path is None:
        return CellConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (TOML must be): {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_config(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def parse_config(data: dict[str, Any]) -> CellConfig:
    """Build and validate a :class:`CellConfig` from a parsed TOML table."""
    _check_keys(data, {"safety", "robot", "body", "mocap", "haptic", "live"}, "")
    if "safety" not in data:
        raise ConfigError("missing table [safety]")
    for key in ("safety", "robot"):
        if not isinstance(data.get(key, {}), dict):
            raise ConfigError(f"{key}: expected a table")
    safety_table = dict(data["safety"])
    for key in _REQUIRED_SAFETY:
        if key not in safety_table:
            raise ConfigError(f"missing key safety.{key}")
    iso = _build(IsoSeparation, safety_table.pop("iso", {}), "safety.iso")
    safety = _build(SafetyConfig, safety_table, "safety", iso=iso)
    robot_table = dict(data.get("robot", {}))
    tool_table = robot_table.pop("tool", None)
    tool = None if tool_table is None else _build(ToolShape, tool_table, "robot.tool")
    robot = _build(RobotConfig, robot_table, "robot", tool=tool)
    bodies_list = data.get("body", [{"name": "hand", "radius_m": 0.05}])
    if not isinstance(bodies_list, list) or not bodies_list:
        raise ConfigError("body: expected at least one [[body]] table")
    bodies = tuple(_build(BodyPart, b, f"body[{i}]") for i, b in enumerate(bodies_list))
    cfg = CellConfig(
        safety=safety,
        robot=robot,
        bodies=bodies,
        mocap=_build(MocapConfig, data.get("mocap", {}), "mocap"),
        haptic=_build(HapticConfig, data.get("haptic", {}), "haptic"),
        live=_build(LiveConfig, data.get("live", {}), "live"),
    )
    validate(cfg)
    return cfg


def config_from_dict(data: dict[str, Any]) -> CellConfig:
    """The inverse of ``dataclasses.asdict(cfg)`` (as in a recording's ``session.json``), validated."""
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if v is not None}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    table = strip(data)
    table["body"] = table.pop("bodies", [])
    return parse_config(table)


def validate(cfg: CellConfig) -> None:
    """Check ranges and cross-field rules; raise :class:`ConfigError` naming the key."""
    s = cfg.safety
    for name in ("psd_m", "pdd_m", "d_hmax_m", "reaction_time_s", "stale_limit_s", "imu_only_limit_s"):
        _positive(getattr(s, name), f"safety.{name}")
    for name in ("k_r", "k_h", "hand_speed_threshold_m_s", "hysteresis_m", "release_hold_s"):
        _non_negative(getattr(s, name), f"safety.{name}")
    for f in fields(IsoSeparation):
        if f.name != "stopping_model":
            _non_negative(getattr(s.iso, f.name), f"safety.iso.{f.name}")
    _literal(s.iso.stopping_model, get_type_hints(IsoSeparation)["stopping_model"], "safety.iso.stopping_model")
    if s.psd_mode == "iso":
        with np.errstate(over="ignore"):  # absurd inputs (1e308) give inf: refused below
            fastest = float(iso_separation_distance(s.iso.robot_max_speed_m_s, 0.0, s.iso, s.stale_limit_s))
        if fastest >= s.d_hmax_m:
            raise ConfigError(f"safety.iso: S_p at the robot's maximum speed ({s.iso.robot_max_speed_m_s:g} m/s) is "
                              f"{fastest:.3f} m, not below safety.d_hmax_m = {s.d_hmax_m:g} m: no warning band "
                              f"would be left (lower the speed limit or the stopping time, or raise d_hmax_m)")
    if s.fixed_d_ha_m is not None:
        _positive(s.fixed_d_ha_m, "safety.fixed_d_ha_m")
        if s.fixed_d_ha_m < s.psd_m:
            raise ConfigError("safety.fixed_d_ha_m: must not be smaller than safety.psd_m")
    if s.d_hmax_m < s.psd_m:
        raise ConfigError("safety.d_hmax_m: must not be smaller than safety.psd_m")
    _literal(s.psd_mode, PsdMode, "safety.psd_mode")
    r = cfg.robot
    if r.model not in MODELS:
        raise ConfigError(f"robot.model: must be one of {', '.join(MODELS)}, got {r.model!r}")
    if not r.links and r.tool is None and not r.tcp_only:
        raise ConfigError("robot.links: no link to monitor")
    for link in r.links:
        if link not in UR10_LINKS:
            raise ConfigError(f"robot.links: unknown link {link!r} (known: {', '.join(UR10_LINKS)})")
    if len(set(r.links)) != len(r.links):
        raise ConfigError("robot.links: a link is listed twice")
    _vector(r.tcp_xyz_m, 3, "robot.tcp_xyz_m")
    if r.frequency_hz is not None:
        _positive(r.frequency_hz, "robot.frequency_hz")
        if r.frequency_hz > r.ur_model.rtde_frequency_hz:
            raise ConfigError(
                f"robot.frequency_hz: a {r.ur_model.label} controller streams RTDE at up to "
                f"{r.ur_model.rtde_frequency_hz:g} Hz, got {r.frequency_hz:g} (wrong robot.model?)"
            )
    for i, mode in enumerate((r.reaction, *r.escalation)):
        _literal(mode, Reaction, "robot.reaction" if i == 0 else "robot.escalation")
    if "observe" in r.escalation or len(set(r.escalation)) != len(r.escalation) or r.reaction in r.escalation:
        raise ConfigError("robot.escalation: reactions other than observe and robot.reaction, each listed once")
    if not 0 <= r.safeguard_output <= 7:
        raise ConfigError(f"robot.safeguard_output: a standard digital output 0-7, got {r.safeguard_output}")
    for name in ("stopping_time_s", "rest_speed_rad_s"):
        _positive(getattr(r, name), f"robot.{name}")
    _non_negative(r.slider_release_s, "robot.slider_release_s")
    if r.stop_retries < 0:
        raise ConfigError(f"robot.stop_retries: must be >= 0, got {r.stop_retries}")
    _positive(r.call_deadline_s, "robot.call_deadline_s")
    _positive(r.model_check_limit_m, "robot.model_check_limit_m")
    if not 0.01 <= r.warn_speed_fraction <= 1.0:
        raise ConfigError("robot.warn_speed_fraction: must be in [0.01, 1]")
    if r.tool is not None:
        _literal(r.tool.shape, ToolShapeKind, "robot.tool.shape")
        n = 3 if r.tool.shape == "box" else 2
        _vector(r.tool.size_m, n, "robot.tool.size_m")
        for v in r.tool.size_m:
            _positive(v, "robot.tool.size_m")
        _vector(r.tool.xyz_m, 3, "robot.tool.xyz_m")
        _vector(r.tool.rpy_rad, 3, "robot.tool.rpy_rad")
    names = [b.name for b in cfg.bodies]
    if len(set(names)) != len(names):
        raise ConfigError("body: a body part name is used twice")
    for i, b in enumerate(cfg.bodies):
        if not b.name:
            raise ConfigError(f"body[{i}].name: must not be empty")
        _positive(b.radius_m, f"body[{i}].radius_m")
        if not 0 <= b.mocap_id <= 255:
            raise ConfigError(f"body[{i}].mocap_id: must be in [0, 255] (one byte on the wire), got {b.mocap_id}")
    if not 0 <= cfg.mocap.bind_port <= 65535:
        raise ConfigError(f"mocap.bind_port: must be in [0, 65535], got {cfg.mocap.bind_port}")
    _positive(cfg.haptic.baudrate, "haptic.baudrate")
    _vector(cfg.mocap.rotation, 9, "mocap.rotation")
    _vector(cfg.mocap.translation_m, 3, "mocap.translation_m")
    _literal(cfg.haptic.on_lost, OnLost, "haptic.on_lost")
    if not 0.0 <= cfg.haptic.warn_floor <= 1.0:
        raise ConfigError(f"haptic.warn_floor: must be in [0, 1], got {cfg.haptic.warn_floor!r}")
    if len(set(cfg.live.cpus)) != len(cfg.live.cpus) or any(c < 0 for c in cfg.live.cpus):
        raise ConfigError(f"live.cpus: CPU numbers must be >= 0, each listed once, got {list(cfg.live.cpus)}")
    if cfg.live.busy_poll and not cfg.live.cpus:
        raise ConfigError("live.busy_poll: needs live.cpus (a busy loop must have a core of its own)")
    if not 0 <= cfg.live.rt_priority <= RT_PRIORITY_MAX:
        raise ConfigError(f"live.rt_priority: must be in [0, {RT_PRIORITY_MAX}], got {cfg.live.rt_priority}")
    if cfg.live.busy_poll and cfg.live.rt_priority:
        raise ConfigError("live.busy_poll: not with live.rt_priority (the kernel stalls a real-time thread "
                          "that never sleeps for 50 ms of every second); set rt_priority = 0")


def _build(cls: type, table: Any, where: str, **extra: Any) -> Any:
    """Instantiate dataclass ``cls`` from a TOML table, checking key names, presence and types."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls) if f.name not in extra}
    _check_keys(table, set(known), where)
    for name, f in known.items():
        if name not in table and f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"missing key {where}.{name}")
    values = {key: _coerce(value, hints[key], f"{where}.{key}") for key, value in table.items()}
    return cls(**values, **extra)


def _coerce(value: Any, kind: Any, key: str) -> Any:
    """Coerce a TOML value to the annotated field type ``kind``."""
    args = [a for a in get_args(kind) if a is not type(None)]
    if get_origin(kind) is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return tuple(_coerce(v, args[0], key) for v in value)
    if get_origin(kind) is Literal:
        _literal(value, kind, key)
        return value
    if args:  # Optional[X]
        return _coerce(value, args[0], key)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not (isinstance(value, int) and abs(value) < 2**63 or isinstance(value, float) and math.isfinite(value)):
            raise ConfigError(f"{key}: must be finite (integers within 64 bits), got {str(value)[:24]}")
        if kind is int and value != int(value):
            raise ConfigError(f"{key}: expected a whole number, got {value!r}")
        return kind(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported value {value!r}")


def _check_keys(table: dict[str, Any], known: set[str], where: str) -> None:
    for key in table:
        if key not in known:
            prefix = f"{where}." if where else ""
            raise ConfigError(f"unknown key {prefix}{key} (known: {', '.join(sorted(known))})")


def _positive(value: float, key: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{key}: must be a positive number, got {value!r}")


def _non_negative(value: float, key: str) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{key}: must be a non-negative number, got {value!r}")


def _literal(value: Any, kind: Any, key: str) -> None:
    if value not in get_args(kind):
        raise ConfigError(f"{key}: must be one of {', '.join(map(str, get_args(kind)))}, got {value!r}")


def _vector(value: tuple, n: int, key: str) -> None:
    if len(value) != n:
        raise ConfigError(f"{key}: expected {n} numbers, got {len(value)}")
