"""Mocap link: tracked body parts over UDP (AntiLatency tracker relayed by a Unity/C# bridge).

The wire format is specified in ``docs/mocap-protocol.md``; this module is its reference
implementation. Three layers, each usable alone:

- :func:`parse_datagram` / :func:`encode_datagram`: pure functions, one datagram <-> one
  :class:`MocapSample` (sender frame, sender clock). ``parse_datagram`` never raises: bad
  input gives a :class:`Rejection` with a :class:`Reason`. Version 2 datagrams are signed
  (HMAC-SHA256 tag, :mod:`coboguider.io.mocap_keys`); version 1 (CRC-32 only) is accepted only
  when asked for (``allow_unsigned``).
- :class:`Transform` and :class:`VelocityEstimator`: the rigid mocap -> robot base transform
  and the least-squares velocity filter used when the sender sends no velocity.
- :class:`MocapReceiver`: a UDP socket thread that validates, enforces the source allow-list,
  per-stream freshness (no replays) and one stream per body part, and hands out :class:`~coboguider.state.BodyState` (robot base
  frame, local ``time.monotonic`` receive time: the kernel's timestamp of the datagram's
  arrival where available, see :meth:`MocapReceiver.receive_pending`) both newest-wins (:meth:`MocapReceiver.latest`)
  and every accepted sample in order (:attr:`MocapReceiver.samples`, ``on_sample``).

Units: metres, seconds, m/s; quaternions are unit, Hamilton, ordered (x, y, z, w).
"""

from __future__ import annotations

import enum
import functools
import json
import logging
import math
import queue
import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from coboguider.config import ConfigError
from coboguider.errors import UsageError
from coboguider.io.mocap_keys import TAG_BYTES, KeyRing, SigningKey, datagram_tag, load_key_file, tag_matches
from coboguider.limits import MAX_BODY_POSITION_M, MAX_BODY_SPEED_M_S
from coboguider.state import BodyState

if TYPE_CHECKING:
    from coboguider.config import CellConfig

logger = logging.getLogger(__name__)

MAGIC = b"CGMC"
"""First four bytes of a binary datagram (ASCII ``CGMC``)."""
VERSION = 2
"""Protocol version of a signed datagram (the tag of :mod:`coboguider.io.mocap_keys` instead of a CRC)."""
VERSION_UNSIGNED = 1
"""Protocol version of an unsigned datagram (CRC-32 only): accepted only with ``allow_unsigned``."""
FLAG_VELOCITY = 0x01
"""Flags bit 0: the datagram carries a velocity (vx, vy, vz)."""
FLAG_OPTICAL = 0x02
"""Flags bit 1: the pose comes from an optical fix (clear: IMU-only dead reckoning)."""
MAX_DATAGRAM_BYTES = 1024
"""Longest datagram accepted in either format, bytes."""
MAX_PENDING = 8192
"""Datagrams one :meth:`MocapReceiver.receive_pending` call handles at most by default (the rest
wait in the socket for the next call): a flood faster than the receiver cannot keep the caller's
loop from stepping the monitor. More than the socket's receive buffer holds (~4000 datagrams), so
a loop catching up after a stall still takes the whole backlog in one call."""

_HEAD = struct.Struct("<4sBBBBIQ7d")  # magic, version, flags, body, key id (v1: reserved), seq, t_ns, p, q
_VEL = struct.Struct("<3d")
_CRC = struct.Struct("<I")
BINARY_SIZE = _HEAD.size + TAG_BYTES
"""Signed binary datagram length without velocity, bytes (92)."""
BINARY_SIZE_WITH_VELOCITY = BINARY_SIZE + _VEL.size
"""Signed binary datagram length with velocity, bytes (116)."""
UNSIGNED_SIZE = _HEAD.size + _CRC.size
"""Unsigned (version 1) binary datagram length without velocity, bytes (80)."""
UNSIGNED_SIZE_WITH_VELOCITY = UNSIGNED_SIZE + _VEL.size
"""Unsigned (version 1) binary datagram length with velocity, bytes (104)."""

DEFAULT_BODY_NAMES: Mapping[int, str] = {0: "hand", 1: "forearm", 2: "elbow", 3: "head"}
"""Body-part id -> name table used when none is configured."""

_MAX_STREAMS = 256  # (source, body) streams kept before silent ones are forgotten
_JSON_REQUIRED = {"magic", "version", "seq", "t_ns", "body", "pos", "quat", "optical"}
_JSON_OPTIONAL = {"vel"}
_JSON_SIGNED = {"key_id", "mac"}


class Reason(str, enum.Enum):
    """Why a datagram was not accepted; the value is the counter key."""

    TRUNCATED = "truncated"
    OVERSIZED = "oversized"
    BAD_MAGIC = "bad_magic"
    BAD_VERSION = "bad_version"
    BAD_FLAGS = "bad_flags"
    BAD_CHECKSUM = "bad_checksum"
    UNSIGNED = "unsigned"
    UNKNOWN_KEY = "unknown_key"
    BAD_MAC = "bad_mac"
    BAD_JSON = "bad_json"
    BAD_FIELD = "bad_field"
    UNKNOWN_BODY = "unknown_body"
    NOT_FINITE = "not_finite"
    OUT_OF_WORKSPACE = "out_of_workspace"
    NON_UNIT_QUATERNION = "non_unit_quaternion"
    ABSURD_VELOCITY = "absurd_velocity"
    # Stream-level reasons, decided by MocapReceiver, never by parse_datagram:
    SOURCE_NOT_ALLOWED = "source_not_allowed"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    TIME_NOT_INCREASING = "time_not_increasing"
    REPLAYED = "replayed"


@dataclass(frozen=True)
class Rejection:
    """A datagram that was not accepted.

    Attributes:
        reason: machine-readable reason (also the counter key).
        detail: short human-readable explanation for the log.
    """

    reason: Reason
    detail: str


@dataclass(frozen=True)
class ParseLimits:
    """Plausibility limits applied by :func:`parse_datagram` (sender frame).

    Attributes:
        max_position_m: largest accepted distance of the position from the mocap origin, m.
        max_speed_m_s: largest accepted norm of a sent velocity, m/s.
        quaternion_tolerance: largest accepted ``| |q| - 1 |``.
    """

    max_position_m: float = MAX_BODY_POSITION_M
    max_speed_m_s: float = MAX_BODY_SPEED_M_S
    quaternion_tolerance: float = 1e-3


DEFAULT_LIMITS = ParseLimits()


@dataclass(frozen=True)
class MocapSample:
    """One decoded datagram, in the sender's (mocap) frame and on the sender's clock.

    Attributes:
        body_id: body-part id on the wire (0..255).
        body_name: name of that id in the body table.
        sequence: per-sender, per-body sequence number (uint32, wraps).
        sender_time_ns: sender timestamp, ns, sender's monotonic clock (uint64).
        position_m: tracker position, mocap frame, m, shape (3,).
        orientation_xyzw: unit quaternion (x, y, z, w) of the tracker, mocap frame, shape (4,).
        velocity_m_s: linear velocity, mocap frame, m/s, shape (3,), or None when not sent.
        optical: True for an optical fix, False while the tracker runs on its IMU alone.
        key_id: id of the key whose tag verified (None: an unsigned, version 1 datagram).
    """

    body_id: int
    body_name: str
    sequence: int
    sender_time_ns: int
    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    velocity_m_s: np.ndarray | None = None
    optical: bool = True
    key_id: int | None = None

    @property
    def sender_time_s(self) -> float:
        """Sender timestamp, s."""
        return self.sender_time_ns * 1e-9


def encode_datagram(sample: MocapSample, fmt: str = "binary", key: SigningKey | None = None) -> bytes:
    """Encode one sample as a datagram.

    Args:
        sample: the sample, sender frame and clock (its ``key_id`` is not used: ``key`` is).
        fmt: ``"binary"`` (little-endian) or ``"json"``.
        key: the key to sign with: a version 2 datagram ending with its tag. None: an unsigned
            version 1 datagram (CRC-32 in binary), which receivers take only with ``allow_unsigned``.

    Raises:
        ValueError: unknown ``fmt`` or a field out of its wire range.
    """
    if fmt not in ("binary", "json"):
        raise ValueError(f"unknown mocap datagram format {fmt!r}")
    p = [float(v) for v in sample.position_m]
    q = [float(v) for v in sample.orientation_xyzw]
    v = None if sample.velocity_m_s is None else [float(x) for x in sample.velocity_m_s]
    version = VERSION_UNSIGNED if key is None else VERSION
    flags = (FLAG_VELOCITY if v is not None else 0) | (FLAG_OPTICAL if sample.optical else 0)
    try:
        signed = _HEAD.pack(MAGIC, version, flags, sample.body_id, 0 if key is None else key.key_id,
                            sample.sequence, sample.sender_time_ns, *p, *q)
        if v is not None:
            signed += _VEL.pack(*v)
    except struct.error as exc:
        raise ValueError(f"mocap sample field out of range: {exc}") from exc
    if fmt == "json":
        obj: dict[str, Any] = {"magic": MAGIC.decode(), "version": version}
        if key is not None:
            obj["key_id"] = key.key_id
        obj.update({"seq": int(sample.sequence), "t_ns": int(sample.sender_time_ns), "body": int(sample.body_id),
                    "pos": p, "quat": q, "optical": bool(sample.optical)})
        if v is not None:
            obj["vel"] = v
        if key is not None:
            obj["mac"] = datagram_tag(key.secret, signed).hex()
        return json.dumps(obj, separators=(",", ":")).encode()
    return signed + (_CRC.pack(zlib.crc32(signed)) if key is None else datagram_tag(key.secret, signed))


def parse_datagram(
    data: bytes,
    body_names: Mapping[int, str] = DEFAULT_BODY_NAMES,
    limits: ParseLimits = DEFAULT_LIMITS,
    keys: KeyRing | None = None,
    allow_unsigned: bool = False,
) -> MocapSample | Rejection:
    """Decode, authenticate and validate one datagram; never raises.

    The format is told by the first byte: ``C`` (magic ``CGMC``) binary, ``{`` JSON. A signed
    (version 2) datagram's tag is checked before any of its values is looked at.

    Args:
        data: the datagram payload.
        body_names: body-part id -> name; other ids are rejected.
        limits: plausibility limits (sender frame).
        keys: the keys signed datagrams are checked with (None: none; every signed one is
            ``unknown_key``).
        allow_unsigned: accept unsigned (version 1) datagrams; otherwise they are ``unsigned``.

    Returns:
        The sample (sender frame and clock), or the reason it was rejected.
    """
    if len(data) > MAX_DATAGRAM_BYTES:
        return Rejection(Reason.OVERSIZED, f"{len(data)} bytes > {MAX_DATAGRAM_BYTES}")
    if data[:1] == b"{":
        fields = _json_fields(bytes(data), keys, allow_unsigned)
    elif data[:4] == MAGIC:
        fields = _binary_fields(bytes(data), keys, allow_unsigned)
    elif MAGIC.startswith(bytes(data)):
        return Rejection(Reason.TRUNCATED, f"{len(data)} bytes, no header")
    else:
        return Rejection(Reason.BAD_MAGIC, f"starts with {bytes(data[:4])!r}")
    if isinstance(fields, Rejection):
        return fields
    return validate_fields(*fields[:7], body_names, limits, key_id=fields[7])


class MocapFormat(Protocol):
    """A tracker's stream format: one datagram -> one sample (sender frame, SI units, sender clock)
    or the reason it is rejected; never raises. CoboGuider's own is :func:`parse_datagram`; another
    tracker's format is one new module with such a function, ending in :func:`validate_fields`
    (docs/adding-a-device.md), given to ``MocapReceiver(stream_format=...)``."""

    def __call__(self, data: bytes, body_names: Mapping[int, str], limits: ParseLimits) -> MocapSample | Rejection:
        """Decode and validate ``data``."""


_Fields = tuple[int, int, int, tuple[float, ...], tuple[float, ...], tuple[float, ...] | None, bool, "int | None"]
"""Raw fields of a datagram: body id, seq, t_ns, position, quaternion, velocity or None, optical,
id of the key that verified it (None: unsigned)."""


def _unsigned_refused(version: int) -> Rejection:
    return Rejection(Reason.UNSIGNED, f"unsigned version {version} datagram and [mocap] allow_unsigned is off")


def _verify(keys: KeyRing | None, key_id: int, signed: bytes, tag: bytes) -> Rejection | None:
    """None when ``tag`` is the tag of ``signed`` under key ``key_id`` of ``keys``."""
    secret = None if keys is None else keys.keys.get(key_id)
    if secret is None:
        return Rejection(Reason.UNKNOWN_KEY, f"key id {key_id} is not in the key file")
    if not tag_matches(secret, signed, tag):
        return Rejection(Reason.BAD_MAC, f"tag does not verify with key {key_id}")
    return None


def _binary_fields(data: bytes, keys: KeyRing | None, allow_unsigned: bool) -> _Fields | Rejection:
    """Check and unpack a binary datagram (magic already checked) into raw fields."""
    if len(data) < 8:
        return Rejection(Reason.TRUNCATED, f"{len(data)} bytes, no header")
    version = data[4]
    if version == VERSION_UNSIGNED and not allow_unsigned:
        return _unsigned_refused(version)
    if version not in (VERSION, VERSION_UNSIGNED):
        return Rejection(Reason.BAD_VERSION, f"version {version} is neither {VERSION} nor {VERSION_UNSIGNED}")
    flags = data[5]
    if flags & ~(FLAG_VELOCITY | FLAG_OPTICAL):
        return Rejection(Reason.BAD_FLAGS, f"reserved flag bits set: 0x{flags:02x}")
    trailer = TAG_BYTES if version == VERSION else _CRC.size
    size = _HEAD.size + (_VEL.size if flags & FLAG_VELOCITY else 0) + trailer
    if len(data) < size:
        return Rejection(Reason.TRUNCATED, f"{len(data)} bytes < {size}")
    if len(data) > size:
        return Rejection(Reason.OVERSIZED, f"{len(data)} bytes > {size}")
    signed, key_id = data[: size - trailer], data[7]
    if version == VERSION:
        rejection = _verify(keys, key_id, signed, data[size - trailer:])
        if rejection is not None:
            return rejection
    elif zlib.crc32(signed) != _CRC.unpack_from(data, size - trailer)[0]:
        return Rejection(Reason.BAD_CHECKSUM, "CRC-32 mismatch")
    elif key_id != 0:
        return Rejection(Reason.BAD_FLAGS, f"reserved byte is {key_id}")
    _, _, _, body, _, seq, t_ns, *pq = _HEAD.unpack_from(data)
    vel = _VEL.unpack_from(data, _HEAD.size) if flags & FLAG_VELOCITY else None
    return (body, seq, t_ns, tuple(pq[:3]), tuple(pq[3:]), vel, bool(flags & FLAG_OPTICAL),
            key_id if version == VERSION else None)


def _json_fields(data: bytes, keys: KeyRing | None, allow_unsigned: bool) -> _Fields | Rejection:
    """Decode a JSON datagram into raw fields, checking keys, types and (version 2) its mac."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return Rejection(Reason.BAD_JSON, f"not JSON: {exc}")
    if not isinstance(obj, dict):
        return Rejection(Reason.BAD_JSON, "not a JSON object")
    if obj.get("magic") != MAGIC.decode():
        return Rejection(Reason.BAD_MAGIC, f"magic {str(obj.get('magic'))[:16]!r}")
    version = obj.get("version")
    if version == VERSION_UNSIGNED and _is_int(version) and not allow_unsigned:
        return _unsigned_refused(version)
    if not _is_int(version) or version not in (VERSION, VERSION_UNSIGNED):
        return Rejection(Reason.BAD_VERSION, f"version {str(version)[:16]} is neither {VERSION} nor {VERSION_UNSIGNED}")
    signed = version == VERSION
    if signed and "mac" not in obj:
        return Rejection(Reason.BAD_MAC, "no mac")
    required = _JSON_REQUIRED | (_JSON_SIGNED if signed else set())
    keys_given = set(obj)
    if not required <= keys_given or not keys_given <= required | _JSON_OPTIONAL:
        missing, extra = sorted(required - keys_given), sorted(keys_given - required - _JSON_OPTIONAL)
        return Rejection(Reason.BAD_FIELD, f"missing {missing[:4]}, unknown {[k[:16] for k in extra[:4]]}")
    for key, hi in (("seq", 2**32), ("t_ns", 2**64), ("body", 256)) + ((("key_id", 256),) if signed else ()):
        if not _is_int(obj[key]) or not 0 <= obj[key] < hi:
            return Rejection(Reason.BAD_FIELD, f"{key} must be an integer in [0, {hi})")
    if not isinstance(obj["optical"], bool):
        return Rejection(Reason.BAD_FIELD, "optical must be true or false")
    vel = obj.get("vel")
    vectors = [("pos", obj["pos"], 3), ("quat", obj["quat"], 4)] + ([("vel", vel, 3)] if vel is not None else [])
    for key, value, n in vectors:
        if not isinstance(value, list) or len(value) != n or not all(_is_number(x) for x in value):
            return Rejection(Reason.BAD_FIELD, f"{key} must be a list of {n} numbers")
    try:
        floats = [tuple(float(x) for x in value) for _, value, _ in vectors]
    except OverflowError:  # an integer literal too large for a float
        return Rejection(Reason.NOT_FINITE, "number too large for a float")
    velocity = floats[2] if vel is not None else None
    if signed:
        mac = obj["mac"]
        if not isinstance(mac, str) or len(mac) != 2 * TAG_BYTES or mac.strip("0123456789abcdef"):
            return Rejection(Reason.BAD_MAC, f"mac must be {2 * TAG_BYTES} lowercase hex digits")
        flags = (FLAG_VELOCITY if velocity is not None else 0) | (FLAG_OPTICAL if obj["optical"] else 0)
        binary = _HEAD.pack(MAGIC, VERSION, flags, obj["body"], obj["key_id"], obj["seq"], obj["t_ns"],
                            *floats[0], *floats[1]) + (_VEL.pack(*velocity) if velocity is not None else b"")
        rejection = _verify(keys, obj["key_id"], binary, bytes.fromhex(mac))
        if rejection is not None:
            return rejection
    return (obj["body"], obj["seq"], obj["t_ns"], floats[0], floats[1], velocity, obj["optical"],
            obj["key_id"] if signed else None)


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate_fields(
    body: int,
    seq: int,
    t_ns: int,
    pos: tuple[float, ...],
    quat: tuple[float, ...],
    vel: tuple[float, ...] | None,
    optical: bool,
    body_names: Mapping[int, str],
    limits: ParseLimits,
    key_id: int | None = None,
) -> MocapSample | Rejection:
    """The plausibility checks every format passes through: body id in the table, finite numbers,
    position within ``limits.max_position_m`` of the mocap origin (m), unit quaternion (x, y, z, w;
    renormalised), velocity (m/s) below ``limits.max_speed_m_s``. Public for other stream formats
    (:class:`MocapFormat`); ``key_id``: the id of the key whose tag the format verified (None:
    unsigned, accepted by a receiver only with ``allow_unsigned``)."""
    name = body_names.get(body)
    if name is None:
        return Rejection(Reason.UNKNOWN_BODY, f"body id {body} not configured")
    values = pos + quat + (vel or ())
    if not all(math.isfinite(x) for x in values):
        return Rejection(Reason.NOT_FINITE, "NaN or infinite value")
    r = math.sqrt(sum(x * x for x in pos))
    if r > limits.max_position_m:
        return Rejection(Reason.OUT_OF_WORKSPACE, f"|p| = {r:.3g} m > {limits.max_position_m} m")
    qn = math.sqrt(sum(x * x for x in quat))
    if abs(qn - 1.0) > limits.quaternion_tolerance:
        return Rejection(Reason.NON_UNIT_QUATERNION, f"|q| = {qn:.6g}")
    if vel is not None:
        s = math.sqrt(sum(x * x for x in vel))
        if s > limits.max_speed_m_s:
            return Rejection(Reason.ABSURD_VELOCITY, f"|v| = {s:.3g} m/s > {limits.max_speed_m_s} m/s")
    return MocapSample(body, name, seq, t_ns, np.array(pos), np.array(quat) / qn,
                       None if vel is None else np.array(vel), optical, key_id)


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ordered (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


@dataclass(frozen=True)
class Transform:
    """Rigid transform mocap frame -> robot base frame: ``p_base = R @ p_mocap + t``.

    Attributes:
        rotation: proper rotation matrix R, shape (3, 3).
        translation_m: translation t (mocap origin in the base frame), m, shape (3,).
    """

    rotation: np.ndarray
    translation_m: np.ndarray

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=float)
        t = np.asarray(self.translation_m, dtype=float)
        if r.shape != (3, 3) or t.shape != (3,) or not np.all(np.isfinite(r)) or not np.all(np.isfinite(t)):
            raise ValueError("Transform needs a finite 3x3 rotation and a finite 3-vector translation")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ValueError("Transform rotation must be orthonormal with det +1 (a mirror is not rigid)")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation_m", t)
        object.__setattr__(self, "_quaternion", Rotation.from_matrix(r).as_quat())

    @classmethod
    def identity(cls) -> Transform:
        """Mocap frame == base frame."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_row_major(cls, rotation: Sequence[float], translation_m: Sequence[float]) -> Transform:
        """From the configuration's 9 row-major rotation entries and a translation, m."""
        return cls(np.asarray(rotation, dtype=float).reshape(3, 3), np.asarray(translation_m, dtype=float))

    def point(self, p_m: np.ndarray) -> np.ndarray:
        """Positions, mocap frame -> base frame, m; shape (..., 3) (one, or a block of them)."""
        return p_m @ self.rotation.T + self.translation_m

    def vector(self, v: np.ndarray) -> np.ndarray:
        """Free vectors (velocities), mocap frame -> base frame; shape (..., 3)."""
        return v @ self.rotation.T

    def orientation(self, q_xyzw: np.ndarray) -> np.ndarray:
        """A tracker orientation quaternion (x, y, z, w), mocap frame -> base frame."""
        return quaternion_multiply(self._quaternion, q_xyzw)  # type: ignore[attr-defined]


class VelocityEstimator:
    """Velocity of one stream from its positions and sender timestamps.

    The estimate is the least-squares slope of position against sender time over the samples
    of the last ``window_s`` (at most ``max_samples``). For a constant velocity it is exact; it
    is a low-pass differentiator with a -3 dB point at ~0.58 / ``window_s`` (29 Hz for the
    default 20 ms) and a delay of ``window_s / 2`` (10 ms). With 0.1 mm position noise at
    2 kHz its noise is ~3 mm/s per axis (a raw finite difference: ~0.3 m/s).
    """

    def __init__(self, window_s: float = 0.02, max_samples: int = 64) -> None:
        if window_s <= 0 or max_samples < 2:
            raise ValueError("window_s must be > 0 and max_samples >= 2")
        self.window_s = window_s
        self._t = np.full(max_samples, -np.inf)
        self._p = np.zeros((max_samples, 3))
        self._next = 0

    def reset(self) -> None:
        """Forget all samples (after a sender restart or a gap)."""
        self._t[:] = -np.inf

    def update(self, t_s: float, p: np.ndarray) -> np.ndarray | None:
        """Add a sample (sender time, s; position, m) and return the velocity, or None
        while fewer than two samples lie in the window."""
        self._t[self._next] = t_s
        self._p[self._next] = p
        self._next = (self._next + 1) % len(self._t)
        mask = self._t >= t_s - self.window_s
        if np.count_nonzero(mask) < 2:
            return None
        tau = self._t[mask] - t_s
        tau -= tau.mean()
        pm = self._p[mask]
        return tau @ (pm - pm.mean(axis=0)) / (tau @ tau)


@dataclass(frozen=True)
class ReceivedSample:
    """One accepted datagram as handed to the consumer queue / callback.

    Attributes:
        state: the body state, robot base frame, ``t`` = local ``time.monotonic()`` at receipt, s.
        sample: the decoded datagram as sent (mocap frame, sender clock).
        source: sender (host, port).
        velocity_source: ``"sent"``, ``"estimated"``, or ``"none"`` (first sample of a stream
            without sent velocity: ``state.velocity`` is zero and :meth:`MocapReceiver.latest`
            is not updated with it).
    """

    state: BodyState
    sample: MocapSample
    source: tuple[str, int]
    velocity_source: str


class _Stream:
    """Sequence and velocity state of one (source, body id) stream."""

    def __init__(self, velocity_window_s: float) -> None:
        self.sequence = 0
        self.sender_time_ns = 0
        self.last_accept_s = -math.inf
        self.estimator = VelocityEstimator(velocity_window_s)


def _feed_name(feed: tuple[int | None, str, int]) -> str:
    key_id, host, port = feed
    return f"{'unsigned' if key_id is None else f'key {key_id}'} from {host}:{port}"


class _RateLimitedLog:
    """Logs the first occurrence of each key, then at most once per ``period_s`` with a count."""

    def __init__(self, period_s: float = 1.0) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, key: str, now_s: float, msg: str, *args: object) -> None:
        if now_s - self._last.get(key, -math.inf) >= self.period_s:
            n = self._suppressed.pop(key, 0)
            logger.warning(msg + (" (%d more since last report)" if n else ""), *args, *((n,) if n else ()))
            self._last[key] = now_s
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


SO_TIMESTAMPNS = 35
"""Linux socket option: a receive timestamp (``struct timespec``, wall clock) per datagram;
Python's socket module does not name it. Ancillary messages carry it as ``SCM_TIMESTAMPNS``
(the same number)."""
_TIMESPEC = struct.Struct("@qq")
_STAMP_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)


SO_MEMINFO = 55
"""Linux socket option: the socket's memory counters (``SK_MEMINFO_*``, one u32 each); Python's
socket module does not name it. ``SK_MEMINFO_RMEM_ALLOC`` (index 0) is the bytes waiting in the
receive queue, ``SK_MEMINFO_DROPS`` (index 8) the datagrams the kernel dropped at this socket
(receive buffer full): the counter ``SO_RXQ_OVFL`` reports, readable at any time."""
_MEMINFO = struct.Struct("@9I")


def _socket_meminfo(sock: socket.socket) -> tuple[int, int] | None:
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


def _enable_kernel_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to timestamp every datagram's arrival; False (logged) where it cannot."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        return True
    except OSError as exc:
        logger.warning("mocap receiver: no kernel receive timestamps (%s): arrival = time read", exc)
        return False


def _kernel_arrival_s(ancillary: list, offset_ns: int, read_s: float) -> float:
    """Arrival on the monotonic clock, s: the kernel's wall-clock stamp plus ``offset_ns``
    (monotonic - wall, ns); ``read_s`` (the time the datagram was read) if there is no stamp.
    Never later than ``read_s``."""
    for level, kind, payload in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            return min((sec * 1_000_000_000 + nsec + offset_ns) * 1e-9, read_s)
    return read_s


class MocapReceiver:
    """UDP receiver thread for mocap datagrams (see ``docs/mocap-protocol.md``).

    Every datagram goes through: source allow-list -> :func:`parse_datagram` (tag checked with
    ``keys``) -> freshness of its stream -> transform to the base frame -> velocity (sent, else
    :class:`VelocityEstimator`) -> conflict check -> consumers. Each drop is counted by reason.

    Signed datagrams: a stream is what the key vouches for, (key id, body id), wherever the
    datagrams come from. A datagram is fresh only if its signed sender time ``t_ns`` is later
    than that of every datagram accepted on its stream since the receiver started: an identical
    one is ``duplicate``, any other not newer one ``replayed`` (a capture played back from any
    address or port, or a datagram the network delayed past a newer one). There is no
    silence after which older times are taken again. A sequence number that goes back while
    ``t_ns`` goes on is a bridge restart (counted in ``restarts``, the velocity estimate starts
    afresh), accepted at once.

    Unsigned datagrams (``allow_unsigned``), one stream per (source address and port, body): a
    sequence number that is not newer than the last accepted one of its stream (serial-number
    arithmetic, so 2**32 - 1 -> 0 is newer) is dropped as ``duplicate`` / ``out_of_order``,
    unless the stream has accepted nothing for ``restart_silence_s``: then it is taken as a
    sender restart, the stream state is reset and ``restarts`` is counted. The same holds for a
    newer sequence number whose sender time is not newer (``time_not_increasing``): after
    ``restart_silence_s`` without an accepted sample, the sender's clock is taken as reset.

    Conflicting streams: every accepted sample comes from a feed, (key id or unsigned, source
    address, source port). When another feed of the same body part had a sample accepted
    less than ``conflict_silence_s`` before, the sample's :attr:`BodyState.conflict` names both
    (the monitor then says STOP) and ``conflicting`` is counted: a second bridge, or an old
    stream still arriving after a bridge restarted from a new port. It clears once one of them
    has been silent (nothing accepted) for ``conflict_silence_s``.

    Args:
        bind: local (host, port) to bind; port 0 picks a free port (see :attr:`address`).
        allowed_sources: accepted senders: a host string (any port) or a (host, port) pair.
        body_names: body-part id -> name; datagrams with other ids are rejected.
        transform: mocap frame -> robot base frame.
        limits: plausibility limits passed to :func:`parse_datagram`.
        velocity_window_s: window of the velocity estimator, s.
        restart_silence_s: silence after which an older sequence number of an unsigned stream
            means a restart, s.
        keys: the keys signed datagrams are checked with (see :mod:`coboguider.io.mocap_keys`).
        allow_unsigned: also accept unsigned (version 1) datagrams; on purpose only: anybody
            who can send to the port can then move the tracked body parts.
        conflict_silence_s: how long a feed must have been silent before another feed of the
            same body part is no conflict, s (the monitor's stale limit).
        queue_size: capacity of :attr:`samples` (None: no queue); when full, new samples are
            dropped and counted as ``queue_overflow``.
        on_sample: called in the receiver thread with every accepted :class:`ReceivedSample`
            in order; must be quick; exceptions are logged and counted (``callback_error``).
        clock: local monotonic clock, s.
        stream_format: decodes and validates one datagram (default: CoboGuider's datagrams,
            :func:`parse_datagram` with ``keys`` and ``allow_unsigned``). A sample it gives
            without a ``key_id`` is unsigned: accepted only with ``allow_unsigned``.

    Raises:
        ValueError: neither ``keys`` nor ``allow_unsigned`` (the receiver would accept nothing).
    """

    def __init__(
        self,
        bind: tuple[str, int] = ("127.0.0.1", 50555),
        allowed_sources: Iterable[str | tuple[str, int]] = ("127.0.0.1",),
        body_names: Mapping[int, str] = DEFAULT_BODY_NAMES,
        transform: Transform | None = None,
        limits: ParseLimits = DEFAULT_LIMITS,
        velocity_window_s: float = 0.02,
        restart_silence_s: float = 0.5,
        queue_size: int | None = 20000,
        on_sample: Callable[[ReceivedSample], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        keys: KeyRing | None = None,
        allow_unsigned: bool = False,
        conflict_silence_s: float = 0.05,
        stream_format: MocapFormat | None = None,
    ) -> None:
        if keys is None and not allow_unsigned:
            raise UsageError("MocapReceiver needs keys (a key file) or allow_unsigned=True")
        self.keys = keys
        self.allow_unsigned = allow_unsigned
        self.conflict_silence_s = conflict_silence_s
        sources = list(allowed_sources)
        self._allowed_hosts = {s for s in sources if isinstance(s, str)}
        self._allowed_pairs = {(s[0], int(s[1])) for s in sources if not isinstance(s, str)}
        if not sources:
            logger.warning("mocap receiver: empty allow-list, every datagram will be dropped")
        self.body_names = dict(body_names)
        self.transform = transform or Transform.identity()
        self.limits = limits
        self.velocity_window_s = velocity_window_s
        self.restart_silence_s = restart_silence_s
        self.samples: queue.Queue[ReceivedSample] | None = queue.Queue(queue_size) if queue_size else None
        self.on_sample = on_sample
        self._clock = clock
        self.stream_format = stream_format or functools.partial(parse_datagram, keys=keys,
                                                                allow_unsigned=allow_unsigned)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._sock.bind(bind)
        self._sock.settimeout(0.05)
        self._kernel_stamps = clock is time.monotonic and _enable_kernel_timestamps(self._sock)
        self._last_arrival_s = -math.inf  # arrival of the newest datagram read, s (monotonic clock)
        self._lock = threading.Lock()
        self._latest: dict[str, BodyState] = {}
        self._streams: dict[tuple[tuple[str, int], int], _Stream] = {}  # unsigned: (source, body id)
        self._signed_streams: dict[tuple[int, int], _Stream] = {}  # (key id, body id)
        self._feeds: dict[int, dict[tuple[int | None, str, int], float]] = {}  # body id -> feed -> last accept, s
        self._counters: dict[str, int] = dict.fromkeys(
            ["accepted", "restarts", "lost", "conflicting", "queue_overflow", "callback_error", "internal_error",
             "kernel_dropped"]
            + [r.value for r in Reason], 0)
        self._log = _RateLimitedLog()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mocap-receiver", daemon=True)

    @classmethod
    def from_config(cls, cfg: CellConfig, **kwargs: Any) -> MocapReceiver:
        """A receiver set up from the cell configuration (``[mocap]`` and ``[[body]]`` tables;
        the key file is read here); ``kwargs`` are passed on (limits, queue_size, on_sample...).

        Raises:
            ConfigError: no key file and no ``allow_unsigned``, or a key file that cannot be used.
        """
        m = cfg.mocap
        if not m.key_file and not m.allow_unsigned:
            raise ConfigError("mocap.key_file: not set; make a key with 'coboguider keygen PATH' and name it here "
                              "(or set mocap.allow_unsigned = true to accept unsigned datagrams on purpose)")
        keys = load_key_file(m.key_file) if m.key_file else None
        if m.allow_unsigned:
            logger.warning("mocap receiver accepts UNSIGNED datagrams (mocap.allow_unsigned): any host that can "
                           "send to %s:%d can move the tracked body parts", m.bind_host, m.bind_port)
        return cls(bind=(m.bind_host, m.bind_port), allowed_sources=m.allowed_sources,
                   body_names={b.mocap_id: b.name for b in cfg.bodies},
                   transform=Transform.from_row_major(m.rotation, m.translation_m), keys=keys,
                   allow_unsigned=m.allow_unsigned, conflict_silence_s=cfg.safety.stale_limit_s, **kwargs)

    @property
    def authentication(self) -> str:
        """What the receiver accepts, for summaries and recordings: ``"signed (key ids 1, 2)"``,
        or a text starting with ``UNSIGNED`` when ``allow_unsigned`` is on."""
        ids = "none" if self.keys is None else ", ".join(map(str, self.keys.key_ids))
        if self.allow_unsigned:
            return f"UNSIGNED datagrams accepted (mocap.allow_unsigned; signed too, key ids {ids})"
        return f"signed datagrams only (key ids {ids})"

    @property
    def address(self) -> tuple[str, int]:
        """The bound local (host, port)."""
        return self._sock.getsockname()

    def start(self) -> MocapReceiver:
        """Start the receiver thread."""
        self._thread.start()
        logger.info("mocap receiver listening on %s:%d", *self.address)
        return self

    def fileno(self) -> int:
        """The UDP socket's descriptor, for ``select`` by a caller that receives on its own
        thread with :meth:`receive_pending` instead of :meth:`start`."""
        return self._sock.fileno()

    def receive_pending(self, max_datagrams: int = MAX_PENDING) -> list[ReceivedSample]:
        """Receive and handle the datagrams already waiting (at most ``max_datagrams``, so a
        caller that steps the monitor between calls steps it however fast datagrams come),
        without blocking; the accepted samples in order. For a caller that services the socket
        itself: a receiver that was not
        :meth:`start`-ed (its socket is then switched to non-blocking).

        Arrival times (``BodyState.t``) are the kernel's receive timestamps (``SO_TIMESTAMPNS``,
        wall clock, moved onto ``time.monotonic`` with the offset read at this call), so the
        time a datagram waited in the socket for this caller counts as latency; with another
        ``clock`` or without kernel timestamps, the clock when the datagram is read."""
        if self._thread.is_alive():
            raise RuntimeError("receive_pending() on a receiver that runs its own thread")
        if self._sock.gettimeout() != 0.0:
            self._sock.setblocking(False)
        accepted: list[ReceivedSample] = []
        offset_ns = time.monotonic_ns() - time.time_ns() if self._kernel_stamps else 0
        for _ in range(max_datagrams):
            try:
                data, ancillary, _, source = self._sock.recvmsg(65535, _STAMP_SPACE)
            except (BlockingIOError, InterruptedError):
                return accepted
            except OSError as exc:
                logger.error("mocap receiver socket error: %s", exc)
                return accepted
            now_s = self._clock()
            if self._kernel_stamps:
                # The stamps come in socket order; moving them off the wall clock must keep
                # them so even when that clock is stepped (NTP) between two calls.
                now_s = max(_kernel_arrival_s(ancillary, offset_ns, now_s), math.nextafter(self._last_arrival_s, math.inf))
                self._last_arrival_s = now_s
            try:
                result = self.handle(data, source, now_s)
            except Exception:  # the caller must survive anything; count and log the bug
                self._count("internal_error")
                logger.exception("mocap receiver: unexpected error on a datagram from %s", source)
                continue
            if isinstance(result, ReceivedSample):
                accepted.append(result)
        return accepted

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> MocapReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def latest(self) -> dict[str, BodyState]:
        """Newest accepted state per body-part name (base frame, ``t`` = local receive time, s)."""
        with self._lock:
            return dict(self._latest)

    def counters(self) -> dict[str, int]:
        """Snapshot of the counters: ``accepted``, one per :class:`Reason` value, ``restarts``,
        ``lost`` (sequence numbers skipped), ``conflicting`` (accepted samples that conflict with
        another stream), ``queue_overflow``, ``callback_error``,
        ``internal_error``, ``kernel_dropped`` (datagrams the kernel dropped before this receiver
        could read them: the socket's receive buffer was full). Every datagram that reached the
        socket is ``accepted``, counted under one :class:`Reason`, ``internal_error`` or
        ``kernel_dropped``."""
        meminfo = _socket_meminfo(self._sock)
        with self._lock:
            if meminfo is not None:
                self._counters["kernel_dropped"] = meminfo[1]
            return dict(self._counters)

    @property
    def queued_bytes(self) -> int:
        """Bytes of datagrams waiting in the socket's receive queue (0 where unknown)."""
        meminfo = _socket_meminfo(self._sock)
        return 0 if meminfo is None else meminfo[0]

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, source = self._sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    logger.error("mocap receiver socket error, receiver stops: %s", exc)
                return
            now = self._clock()
            try:
                self.handle(data, source, now)
            except Exception:  # the thread must survive anything; count and log the bug
                self._count("internal_error")
                logger.exception("mocap receiver: unexpected error on a datagram from %s", source)

    def handle(self, data: bytes, source: tuple[str, int], now_s: float) -> ReceivedSample | Rejection:
        """Process one datagram received at local time ``now_s`` from ``source`` (the thread's
        per-datagram step; also usable without a socket, e.g. to replay a capture)."""
        if source[0] not in self._allowed_hosts and (source[0], source[1]) not in self._allowed_pairs:
            return self._reject(Rejection(Reason.SOURCE_NOT_ALLOWED, "not in allow-list"), source, now_s)
        parsed = self.stream_format(data, self.body_names, self.limits)
        if not isinstance(parsed, Rejection) and parsed.key_id is None and not self.allow_unsigned:
            parsed = Rejection(Reason.UNSIGNED, "an unsigned sample and allow_unsigned is off")
        if isinstance(parsed, Rejection):
            return self._reject(parsed, source, now_s)
        if parsed.key_id is not None:  # bounded: key ids x configured bodies, never forgotten
            stream = self._signed_streams.get((parsed.key_id, parsed.body_id))
            if stream is None:
                stream = self._signed_streams[(parsed.key_id, parsed.body_id)] = _Stream(self.velocity_window_s)
            elif (stale := self._freshness(stream, parsed, source, now_s)) is not None:
                return self._reject(stale, source, now_s)
        else:
            key = ((source[0], source[1]), parsed.body_id)
            stream = self._streams.get(key)
            if stream is None:
                if len(self._streams) >= _MAX_STREAMS:  # e.g. an allowed host sending from ever new ports
                    self._streams = {k: v for k, v in self._streams.items()
                                     if now_s - v.last_accept_s < self.restart_silence_s}
                stream = self._streams[key] = _Stream(self.velocity_window_s)
            elif (order := self._order(stream, parsed, source, now_s)) is not None:
                return self._reject(order, source, now_s)
        stream.sequence, stream.sender_time_ns, stream.last_accept_s = parsed.sequence, parsed.sender_time_ns, now_s
        position = self.transform.point(parsed.position_m)
        if parsed.velocity_m_s is not None:
            velocity, how = self.transform.vector(parsed.velocity_m_s), "sent"
        else:
            v = stream.estimator.update(parsed.sender_time_s, position)
            velocity, how = (np.zeros(3), "none") if v is None else (v, "estimated")
        conflict = self._conflict(parsed, source, now_s)
        state = BodyState(parsed.body_name, now_s, position, velocity,
                          self.transform.orientation(parsed.orientation_xyzw), parsed.optical, conflict)
        received = ReceivedSample(state, parsed, (source[0], source[1]), how)
        with self._lock:
            self._counters["accepted"] += 1
            if conflict:
                self._counters["conflicting"] += 1
            if how != "none":
                self._latest[parsed.body_name] = state
        self._deliver(received, now_s)
        return received

    def _freshness(self, stream: _Stream, s: MocapSample, source: tuple[str, int], now_s: float) -> Rejection | None:
        """Check a signed sample's sender time against its (key, body) stream; restarts and gaps."""
        if s.sender_time_ns <= stream.sender_time_ns:
            reason = (Reason.DUPLICATE if (s.sender_time_ns, s.sequence) == (stream.sender_time_ns, stream.sequence)
                      else Reason.REPLAYED)
            return Rejection(reason, f"key {s.key_id} body {s.body_name} seq {s.sequence}: t_ns {s.sender_time_ns} "
                                     f"not after {stream.sender_time_ns} (seq {stream.sequence}) accepted")
        diff = (s.sequence - stream.sequence) % 2**32
        if diff == 0 or diff >= 2**31:
            # rate-limited: two bridges interleaving on one stream look like a restart per datagram
            self._log.warning("restarts", now_s, "mocap bridge restarted (key %d body %s, from %s:%d): seq %d after "
                              "%d, its clock went on by %.3f s", s.key_id, s.body_name, source[0], source[1],
                              s.sequence, stream.sequence, (s.sender_time_ns - stream.sender_time_ns) * 1e-9)
            stream.estimator.reset()
            self._count("restarts")
        elif diff > 1:
            self._count("lost", diff - 1)
        if (s.sender_time_ns - stream.sender_time_ns) * 1e-9 > self.velocity_window_s:
            stream.estimator.reset()
        return None

    def _conflict(self, s: MocapSample, source: tuple[str, int], now_s: float) -> str:
        """Record the sample's feed; "" or a text naming it and the other feeds of its body part
        that had a sample accepted less than ``conflict_silence_s`` ago."""
        feeds = self._feeds.setdefault(s.body_id, {})
        feed = (s.key_id, source[0], source[1])
        for other, last_s in list(feeds.items()):
            if now_s - last_s >= self.conflict_silence_s:
                del feeds[other]
        feeds.pop(feed, None)
        others = [f"{_feed_name(other)} {(now_s - last_s) * 1e3:.0f} ms ago" for other, last_s in feeds.items()]
        feeds[feed] = now_s
        if not others:
            return ""
        conflict = f"{_feed_name(feed)} and {', '.join(others)}"
        self._log.warning("conflicting", now_s, "mocap: two streams for body %s: %s", s.body_name, conflict)
        return conflict

    def _order(self, stream: _Stream, s: MocapSample, source: tuple[str, int], now_s: float) -> Rejection | None:
        """Check sequence and sender-time order against the stream; handle restarts and gaps."""
        diff = (s.sequence - stream.sequence) % 2**32
        if diff == 0 or diff >= 2**31:
            if now_s - stream.last_accept_s < self.restart_silence_s:
                reason = Reason.DUPLICATE if diff == 0 else Reason.OUT_OF_ORDER
                return Rejection(reason, f"body {s.body_name} seq {s.sequence} after {stream.sequence}")
            logger.warning("mocap sender %s:%d body %s restarted: seq %d after %d, %.3f s silent",
                           source[0], source[1], s.body_name, s.sequence, stream.sequence,
                           now_s - stream.last_accept_s)
            stream.estimator.reset()
            self._count("restarts")
            return None
        if s.sender_time_ns <= stream.sender_time_ns:
            if now_s - stream.last_accept_s < self.restart_silence_s:
                return Rejection(Reason.TIME_NOT_INCREASING,
                                 f"body {s.body_name} seq {s.sequence}: t_ns {s.sender_time_ns} <= {stream.sender_time_ns}")
            # The sender's clock went back (reset, jump) and stayed so: without this the stream
            # would be dropped for good, a STOP that never clears.
            logger.warning("mocap sender %s:%d body %s: clock went back %.3f s and nothing accepted for %.3f s: "
                           "taken as a restart", source[0], source[1], s.body_name,
                           (stream.sender_time_ns - s.sender_time_ns) * 1e-9, now_s - stream.last_accept_s)
            stream.estimator.reset()
            self._count("restarts")
            return None
        if diff > 1:
            self._count("lost", diff - 1)
        if (s.sender_time_ns - stream.sender_time_ns) * 1e-9 > self.velocity_window_s:
            stream.estimator.reset()
        return None

    def _deliver(self, received: ReceivedSample, now_s: float) -> None:
        if self.samples is not None:
            try:
                self.samples.put_nowait(received)
            except queue.Full:
                self._count("queue_overflow")
                self._log.warning("queue_overflow", now_s, "mocap sample queue full, sample dropped")
        if self.on_sample is not None:
            try:
                self.on_sample(received)
            except Exception:
                self._count("callback_error")
                logger.exception("mocap on_sample callback failed")

    def _reject(self, rejection: Rejection, source: tuple[str, int], now_s: float) -> Rejection:
        self._count(rejection.reason.value)
        self._log.warning(rejection.reason.value, now_s, "mocap datagram from %s:%d dropped: %s (%s)",
                          source[0], source[1], rejection.reason.value, rejection.detail)
        return rejection

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counters[key] += n
