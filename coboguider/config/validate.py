"""Validating a cell configuration: ranges and cross-field rules, each error naming its key.

A negative distance, a NaN, an unknown link name or an impossible combination is a
:class:`~coboguider.config.kinds.ConfigError` naming the offending key.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import TYPE_CHECKING, Any, get_args, get_type_hints

import numpy as np

from coboguider.config.kinds import (
    HEARTBEAT_REGISTERS,
    UR10_LINKS,
    BodyShape,
    ConfigError,
    GuardStop,
    OnLost,
    PsdMode,
    Reaction,
    ToolShapeKind,
)
from coboguider.core.field import IsoSeparation, iso_separation_distance
from coboguider.core.processes import RT_PRIORITY_MAX
from coboguider.core.stopping import UR10_CB3_STOPPING
from coboguider.core.ur_models import MODELS

if TYPE_CHECKING:  # annotations only: the dataclasses import this module to validate their copies
    from coboguider.config.schema import CellConfig


def validate(cfg: CellConfig) -> None:
    """Check ranges and cross-field rules; raise :class:`ConfigError` naming the key."""
    s = cfg.safety
    for name in ("psd_m", "pdd_m", "d_hmax_m", "reaction_time_s", "stale_limit_s", "imu_only_limit_s"):
        _positive(getattr(s, name), f"safety.{name}")
    for name in (
        "k_r",
        "k_h",
        "hand_speed_threshold_m_s",
        "hysteresis_m",
        "release_hold_s",
        "hand_accel_m_s2",
        "hand_start_accel_m_s2",
        "robot_accel_m_s2",
    ):
        _non_negative(getattr(s, name), f"safety.{name}")
    for f in fields(IsoSeparation):
        if f.name not in ("stopping_model", "robot_stopping_time_s"):
            _non_negative(getattr(s.iso, f.name), f"safety.iso.{f.name}")
    if s.iso.robot_stopping_time_s is not None:
        _positive(s.iso.robot_stopping_time_s, "safety.iso.robot_stopping_time_s")
    elif s.iso.payload_kg > UR10_CB3_STOPPING.payload_kg[-1]:
        raise ConfigError(
            f"safety.iso.payload_kg: {s.iso.payload_kg:g} kg is beyond UR's stopping data "
            f"({UR10_CB3_STOPPING.payload_kg[-1]:g} kg): set safety.iso.robot_stopping_time_s "
            f"(the robot's Stopping Time Limit, or a measured stopping time)"
        )
    check_choice(s.iso.stopping_model, get_type_hints(IsoSeparation)["stopping_model"], "safety.iso.stopping_model")
    if s.psd_mode == "iso":
        with np.errstate(over="ignore"):  # absurd inputs (1e308) give inf: refused below
            fastest = float(iso_separation_distance(s.iso.robot_max_speed_m_s, 0.0, s.iso, s.stale_limit_s))
        if fastest >= s.d_hmax_m:
            raise ConfigError(
                f"safety.iso: S_p at the robot's maximum speed ({s.iso.robot_max_speed_m_s:g} m/s) is "
                f"{fastest:.3f} m, not below safety.d_hmax_m = {s.d_hmax_m:g} m: no warning band "
                f"would be left (lower the speed limit or the stopping time, or raise d_hmax_m)"
            )
    if s.fixed_d_ha_m is not None:
        _positive(s.fixed_d_ha_m, "safety.fixed_d_ha_m")
        if s.fixed_d_ha_m < s.psd_m:
            raise ConfigError("safety.fixed_d_ha_m: must not be smaller than safety.psd_m")
    if s.hand_start_accel_m_s2 > s.hand_accel_m_s2:  # (the screen's bound relies on it, too)
        raise ConfigError(
            "safety.hand_accel_m_s2: must not be smaller than safety.hand_start_accel_m_s2 "
            "(a reach under way speeds up at least as fast as one that starts)"
        )
    if s.d_hmax_m < s.psd_m:
        raise ConfigError("safety.d_hmax_m: must not be smaller than safety.psd_m")
    check_choice(s.psd_mode, PsdMode, "safety.psd_mode")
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
        check_choice(mode, Reaction, "robot.reaction" if i == 0 else "robot.escalation")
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
    _positive(r.pause_deadline_s, "robot.pause_deadline_s")
    _positive(r.model_check_limit_m, "robot.model_check_limit_m")
    if not 0.01 <= r.warn_speed_fraction <= 1.0:
        raise ConfigError("robot.warn_speed_fraction: must be in [0.01, 1]")
    if not 0.01 <= r.slider_stop_below <= 1.0:
        raise ConfigError("robot.slider_stop_below: must be in [0.01, 1]")
    _positive(r.slider_raise_per_s, "robot.slider_raise_per_s")
    if r.separation_scaling and s.psd_mode != "iso":
        raise ConfigError(
            'robot.separation_scaling: needs safety.psd_mode = "iso" (a constant PSD does not '
            "depend on the robot's speed: there is no speed for the slider to follow)"
        )
    _check_heartbeat(cfg)
    if r.tool is not None:
        check_choice(r.tool.shape, ToolShapeKind, "robot.tool.shape")
        n = 3 if r.tool.shape == "box" else 2
        _vector(r.tool.size_m, n, "robot.tool.size_m")
        for v in r.tool.size_m:
            _positive(v, "robot.tool.size_m")
        _vector(r.tool.xyz_m, 3, "robot.tool.xyz_m")
        _vector(r.tool.rpy_rad, 3, "robot.tool.rpy_rad")
    _check_bodies(cfg)
    if not 0 <= cfg.mocap.bind_port <= 65535:
        raise ConfigError(f"mocap.bind_port: must be in [0, 65535], got {cfg.mocap.bind_port}")
    _positive(cfg.haptic.baudrate, "haptic.baudrate")
    if not 0 <= cfg.mocap.cell_id < 2**32:
        raise ConfigError(f"mocap.cell_id: must be in [0, 2**32) (four bytes on the wire), got {cfg.mocap.cell_id}")
    if not 0 < cfg.mocap.challenge_period_s < cfg.safety.stale_limit_s:
        raise ConfigError(
            f"mocap.challenge_period_s: must be in (0, safety.stale_limit_s = {cfg.safety.stale_limit_s}) s "
            f"(a datagram's age is bounded by the round trip of its challenge), got {cfg.mocap.challenge_period_s}"
        )
    _vector(cfg.mocap.rotation, 9, "mocap.rotation")
    _vector(cfg.mocap.translation_m, 3, "mocap.translation_m")
    check_choice(cfg.haptic.on_lost, OnLost, "haptic.on_lost")
    if not 0.0 <= cfg.haptic.warn_floor <= 1.0:
        raise ConfigError(f"haptic.warn_floor: must be in [0, 1], got {cfg.haptic.warn_floor!r}")
    if len(set(cfg.live.cpus)) != len(cfg.live.cpus) or any(c < 0 for c in cfg.live.cpus):
        raise ConfigError(f"live.cpus: CPU numbers must be >= 0, each listed once, got {list(cfg.live.cpus)}")
    if cfg.live.busy_poll and not cfg.live.cpus:
        raise ConfigError("live.busy_poll: needs live.cpus (a busy loop must have a core of its own)")
    if not 0 <= cfg.live.rt_priority <= RT_PRIORITY_MAX:
        raise ConfigError(f"live.rt_priority: must be in [0, {RT_PRIORITY_MAX}], got {cfg.live.rt_priority}")
    if cfg.live.busy_poll and cfg.live.rt_priority:
        raise ConfigError(
            "live.busy_poll: not with live.rt_priority (the kernel stalls a real-time thread "
            "that never sleeps for 50 ms of every second); set rt_priority = 0"
        )


def _check_heartbeat(cfg: CellConfig) -> None:
    h = cfg.robot.heartbeat
    _positive(h.period_s, "robot.heartbeat.period_s")
    if not h.timeout_s >= 2 * h.period_s:
        raise ConfigError(
            f"robot.heartbeat.timeout_s: must be at least 2 periods ({2 * h.period_s:g} s), got {h.timeout_s:g}"
        )
    upper = cfg.robot.upper_range_registers  # ur_rtde's IO interface then writes input registers 42-46
    inputs = range(HEARTBEAT_REGISTERS.start + 24, HEARTBEAT_REGISTERS.stop + 24) if upper else HEARTBEAT_REGISTERS
    for name, allowed in (("input_register", inputs), ("guard_register", HEARTBEAT_REGISTERS)):
        if getattr(h, name) not in allowed:
            raise ConfigError(
                f"robot.heartbeat.{name}: one of ur_rtde's registers {allowed.start}-{allowed.stop - 1}"
                f"{' (robot.upper_range_registers)' if allowed is not HEARTBEAT_REGISTERS else ''}, "
                f"got {getattr(h, name)}"
            )
    check_choice(h.guard_stop, GuardStop, "robot.heartbeat.guard_stop")
    if not -1 <= h.output <= 7 or h.output == cfg.robot.safeguard_output:
        raise ConfigError(
            f"robot.heartbeat.output: a standard digital output 0-7 other than robot.safeguard_output, "
            f"or -1 for none, got {h.output}"
        )


def _check_bodies(cfg: CellConfig) -> None:
    """The body parts, their trackers and their workers."""
    names = [b.name for b in cfg.bodies]
    if len(set(names)) != len(names):
        raise ConfigError("body: a body part name is used twice")
    tracker_of_id: dict[int, str] = {}
    for i, b in enumerate(cfg.bodies):
        if not b.name:
            raise ConfigError(f"body[{i}].name: must not be empty")
        _positive(b.radius_m, f"body[{i}].radius_m")
        if not 0 <= b.mocap_id <= 255:
            raise ConfigError(f"body[{i}].mocap_id: must be in [0, 255] (one byte on the wire), got {b.mocap_id}")
        check_choice(b.shape, BodyShape, f"body[{i}].shape")
        if b.shape == "capsule":
            _positive(b.length_m, f"body[{i}].length_m")
        elif b.length_m:
            raise ConfigError(f"body[{i}].length_m: only a capsule has a length")
        _vector(b.xyz_m, 3, f"body[{i}].xyz_m")
        _vector(b.rpy_rad, 3, f"body[{i}].rpy_rad")
        if tracker_of_id.setdefault(b.mocap_id, b.tracker_name) != b.tracker_name:
            raise ConfigError(
                f"body[{i}].tracker: mocap id {b.mocap_id} is tracker "
                f"{tracker_of_id[b.mocap_id]!r}, not {b.tracker_name!r}"
            )
    if len(set(tracker_of_id.values())) != len(tracker_of_id):
        raise ConfigError("body: one tracker name has two mocap ids")
    workers = [w.name for w in cfg.workers]
    if not workers or len(set(workers)) != len(workers) or not all(workers):
        raise ConfigError(f"worker: each worker needs a name of its own, got {workers}")
    for i, b in enumerate(cfg.bodies):
        if b.worker not in workers:
            raise ConfigError(f"body[{i}].worker: no [[worker]] named {b.worker!r} (workers: {', '.join(workers)})")
    ports = [w.bracelet_port for w in cfg.workers if w.bracelet_port]
    if len(set(ports)) != len(ports):
        raise ConfigError(f"worker: two workers share one bracelet_port ({ports})")
    for i, w in enumerate(cfg.workers):
        if w.reaction_time_s is not None:
            _positive(w.reaction_time_s, f"worker[{i}].reaction_time_s")
        parts = cfg.worker_parts(w.name)
        if not parts:
            raise ConfigError(f"worker {w.name!r}: no body part names it")
        if w.bracelet_tracker and w.bracelet_tracker not in {b.tracker_name for b in parts}:
            raise ConfigError(f"worker {w.name!r}: bracelet_tracker {w.bracelet_tracker!r} carries none of its parts")


def _positive(value: float, key: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{key}: must be a positive number, got {value!r}")


def _non_negative(value: float, key: str) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{key}: must be a non-negative number, got {value!r}")


def check_choice(value: Any, kind: Any, key: str) -> None:
    """Raise :class:`ConfigError` naming ``key`` unless ``value`` is one of the ``Literal`` ``kind``'s values."""
    if value not in get_args(kind):
        raise ConfigError(f"{key}: must be one of {', '.join(map(str, get_args(kind)))}, got {value!r}")


def _vector(value: tuple, n: int, key: str) -> None:
    if len(value) != n:
        raise ConfigError(f"{key}: expected {n} numbers, got {len(value)}")
