"""Fuzz every parser of outside input with hypothesis (see docs/fuzzing.md).

Parsers: mocap datagrams (binary, JSON; and forged, replayed, retired-key and altered signed
datagrams against the receiver: none may change what the monitor sees), trace CSVs (robot, body), the TOML cell configuration,
RecyGlide frames and replies (driver side, through a real pty) and the emulator's command parser.
Each case must end in an accepted value that satisfies the parser's promises, or in the parser's
documented rejection (``Rejection`` / ``TraceError`` / ``ConfigError`` / ``FrameError`` /
``CommandError``) carrying a known reason; anything else, or a case running longer than
``CASE_LIMIT_S``, fails the test. Every outcome is counted per parser and reason, and a table is
printed at the end of the module.

Profiles (``COBOGUIDER_FUZZ_PROFILE``): ``ci`` (default; derandomized, 10,000 cases per
parser), ``long`` (random seed, 100,000 cases per parser) and ``quick`` (300, while editing).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import random
import re
import select
import signal
import struct
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import raw_pty, wait_for

from coboguider.config import (
    DEFAULT_CONFIG_PATH,
    UR10_LINKS,
    BodyPart,
    CellConfig,
    ConfigError,
    HapticConfig,
    MocapConfig,
    OnLost,
    PsdMode,
    RobotConfig,
    SafetyConfig,
    ToolShape,
    ToolShapeKind,
    load_config,
    validate,
)
from coboguider.core.field import IsoSeparation
from coboguider.emulators.recyglide import CommandError, parse_command
from coboguider.io.haptic import RecyGlide
from coboguider.io.haptic.protocol import MAX_FRAME_BYTES, FrameError, checksum, decode_frame, encode_frame
from coboguider.io.mocap import (
    BINARY_SIZE,
    BINARY_SIZE_WITH_VELOCITY,
    DEFAULT_BODY_NAMES,
    DEFAULT_LIMITS,
    MAGIC,
    MAX_DATAGRAM_BYTES,
    UNSIGNED_SIZE,
    UNSIGNED_SIZE_WITH_VELOCITY,
    MocapReceiver,
    MocapSample,
    Reason,
    ReceivedSample,
    Rejection,
    encode_datagram,
    parse_datagram,
)
from coboguider.io.mocap.keys import KeyRing, SigningKey, datagram_tag
from coboguider.io.traces import (
    BODY_POSITION_LIMIT_M,
    JOINT_POSITION_LIMIT_RAD,
    JOINT_SPEED_LIMIT_RAD_S,
    TraceError,
    read_body_traces,
    read_robot_trace,
)

# ----------------------------------------------------------------------------- profiles

_COMMON = dict(
    deadline=None,
    database=None,
    print_blob=True,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.filter_too_much,
        HealthCheck.large_base_example,
    ],
)
settings.register_profile("ci", max_examples=10_000, derandomize=True, **_COMMON)
settings.register_profile("long", max_examples=100_000, derandomize=False, **_COMMON)
settings.register_profile("quick", max_examples=300, derandomize=True, **_COMMON)  # editing the fuzzers
PROFILE_NAME = os.environ.get("COBOGUIDER_FUZZ_PROFILE", "ci")
PROFILE = settings.get_profile(PROFILE_NAME)
"""Applied per test (never loaded globally: other test files keep their own settings)."""
MIN_CASES = PROFILE.max_examples
"""Cases each parser must have run."""
CASE_LIMIT_S = 10.0
"""Wall-clock bound of one case, s (a SIGALRM interrupts a case that runs longer). Cases take
well under 10 ms; the margin is for a loaded CI machine (single cases of ~1.7 s were seen)."""


# ----------------------------------------------------------------------------- bookkeeping


class CaseTimeout(BaseException):
    """One case ran longer than CASE_LIMIT_S (BaseException: no parser may swallow it)."""


def _on_alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout(f"case exceeded {CASE_LIMIT_S} s")


@dataclass
class Tally:
    """Outcomes of one parser's cases."""

    cases: int = 0
    accepted: int = 0
    seconds: float = 0.0
    slowest_s: float = 0.0
    reasons: Counter = field(default_factory=Counter)


TALLIES: dict[str, Tally] = {}


class Case:
    """Context manager around one fuzz case: bounds its time and counts it for ``parser``."""

    def __init__(self, parser: str) -> None:
        self.tally = TALLIES.setdefault(parser, Tally())

    def __enter__(self) -> Case:
        self._t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, CASE_LIMIT_S)
        return self

    def __exit__(self, *exc: object) -> None:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        dt = time.perf_counter() - self._t0
        self.tally.cases += 1
        self.tally.seconds += dt
        self.tally.slowest_s = max(self.tally.slowest_s, dt)

    def accept(self) -> None:
        self.tally.accepted += 1

    def reject(self, reason: str, known: set[str] | frozenset[str]) -> None:
        assert isinstance(reason, str) and reason, f"rejection without a reason: {reason!r}"
        assert reason in known, f"rejection reason {reason!r} is not a documented one"
        self.tally.reasons[reason] += 1


def run_fuzz(parser: str, fuzz: Callable[[], None], reached: tuple[str, ...] = ()) -> Tally:
    """Run a @given function; check that it ran enough cases for ``parser`` and, at full
    size (>= 10,000 cases), that its strategy reached each rejection reason in ``reached``."""
    before = TALLIES.setdefault(parser, Tally()).cases
    fuzz()
    tally = TALLIES[parser]
    assert tally.cases - before >= MIN_CASES, f"{parser}: only {tally.cases - before} cases ran"
    assert tally.accepted > 0 and tally.reasons, f"{parser}: strategy never accepts or never rejects"
    if MIN_CASES >= 10_000:
        missed = [r for r in reached if tally.reasons[r] == 0]
        assert not missed, f"{parser}: strategy never reached {missed}"
    return tally


@pytest.fixture(scope="module", autouse=True)
def report(request: pytest.FixtureRequest):
    """Install the per-case alarm; print the table of outcomes at the end of the module."""
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    yield
    signal.signal(signal.SIGALRM, previous)
    lines = [
        f"fuzz profile {PROFILE_NAME!r}: cases, time and outcomes per parser",
        f"{'parser':<16}{'cases':>8}{'time s':>8}{'max ms':>8}{'accepted':>10}  rejections by reason",
    ]
    for name, t in TALLIES.items():
        reasons = ", ".join(f"{r}={n}" for r, n in t.reasons.most_common())
        lines.append(f"{name:<16}{t.cases:>8}{t.seconds:>8.1f}{t.slowest_s * 1e3:>8.1f}{t.accepted:>10}  {reasons}")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    with capture.global_and_fixture_disabled():  # the table is the point of the run: always shown
        print("\n" + "\n".join(lines), flush=True)


FUZZ = settings(PROFILE)
SPECIAL_FLOATS = [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0, 1e19, 3.4e38]


# ----------------------------------------------------------------------------- (1) mocap datagrams

STREAM_REASONS = {
    Reason.SOURCE_NOT_ALLOWED,
    Reason.DUPLICATE,
    Reason.OUT_OF_ORDER,
    Reason.TIME_NOT_INCREASING,
    Reason.REPLAYED,
    Reason.UNCHALLENGED,
    Reason.UNKNOWN_ECHO,
}
DATAGRAM_REASONS = frozenset(r.value for r in Reason if r not in STREAM_REASONS)
_HEADS = {True: struct.Struct("<4sBBBBIQIQ7d"), False: struct.Struct("<4sBBBBIQ7d")}
"""The fields before the velocity: signed (version 3: ... seq, t_ns, cell, echo, p, q) and unsigned."""
FUZZ_KEY = SigningKey(1, bytes(range(32)))
"""The key the fuzzed signed datagrams are signed with (fixed: the ci profile is derandomized)."""
FUZZ_KEYS = KeyRing({FUZZ_KEY.key_id: FUZZ_KEY.secret})
_SIZES = {3: (BINARY_SIZE, BINARY_SIZE_WITH_VELOCITY), 1: (UNSIGNED_SIZE, UNSIGNED_SIZE_WITH_VELOCITY)}


@dataclass(frozen=True)
class Raw:
    """TOML text inserted as it is (dates and times, which have no Python literal here)."""

    text: str


@functools.cache
def pick(*choices: Any) -> st.SearchStrategy:
    """``st.sampled_from(choices)``, built once (strategies built per draw cost more than the draw)."""
    return st.sampled_from(choices)


@functools.cache
def picks(*choices: Any, min_size: int = 0, max_size: int = 3, unique: bool = False) -> st.SearchStrategy:
    """A list drawn from ``choices``, built once."""
    return st.lists(st.sampled_from(choices), min_size=min_size, max_size=max_size, unique=unique)


@functools.cache
def ints(low: int, high: int) -> st.SearchStrategy:
    """``st.integers(low, high)``, built once."""
    return st.integers(low, high)


def rng_of(draw) -> random.Random:
    """A seeded Random for the bulk content of a case (one draw); hypothesis draws the structure
    (which faults, how many), so examples stay cheap and the structure still shrinks."""
    return random.Random(draw(ints(0, 2**64 - 1)))


def rand_text(rng: random.Random, n: int, alphabet: str | None = None) -> str:
    """n characters: from ``alphabet``, or mostly printable ASCII with control and non-ASCII ones."""
    if alphabet is not None:
        return "".join(rng.choice(alphabet) for _ in range(n))
    pools = ((0x20, 0x7E), (0x20, 0x7E), (0x20, 0x7E), (0x00, 0x1F), (0xA0, 0x2FFF), (0x10000, 0x1F9FF))
    return "".join(chr(rng.randint(*rng.choice(pools))) for _ in range(n))


def rand_float(rng: random.Random) -> float:
    """A special float, a random bit pattern (NaN payloads, subnormals, huge) or a plain one."""
    r = rng.random()
    if r < 0.2:
        return rng.choice(SPECIAL_FLOATS)
    if r < 0.4:
        return struct.unpack("<d", rng.randbytes(8))[0]
    return rng.uniform(-10.0, 10.0)


def rand_value(rng: random.Random, toml: bool = False, depth: int = 0) -> Any:
    """A random JSON (or, with ``toml``, TOML) value: scalars of every type, huge integers,
    NaN/inf, unicode text, nested lists and tables."""
    kind = rng.randrange(7 if depth < 3 else 5)
    if kind == 0:
        return rng.choice([Raw("1979-05-27T07:32:00Z"), Raw("1979-05-27"), Raw("07:32:00")]) if toml else None
    if kind == 1:
        return rng.random() < 0.5
    if kind == 2:
        return rng.choice([0, 1, -1, 255, 256, 65536, 2**32, 2**63, 2**64, 10**30, 10**400, rng.randint(-9, 70000)])
    if kind == 3:
        return rand_float(rng)
    if kind == 4:
        return rand_text(rng, rng.randrange(10))
    if kind == 5:
        return [rand_value(rng, toml, depth + 1) for _ in range(rng.randrange(5))]
    return {rand_text(rng, rng.randint(1, 5)): rand_value(rng, toml, depth + 1) for _ in range(rng.randrange(4))}


def random_sample(rng: random.Random) -> MocapSample:
    """A valid sample (known body, inside the workspace, unit quaternion, plausible speed)."""
    q = np.array([rng.gauss(0.0, 1.0) for _ in range(4)])
    q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
    return MocapSample(
        body_id=rng.choice(sorted(DEFAULT_BODY_NAMES)),
        body_name="",
        sequence=rng.getrandbits(32),
        sender_time_ns=rng.getrandbits(64),
        position_m=np.array([rng.uniform(-2.8, 2.8) for _ in range(3)]),
        orientation_xyzw=q,
        optical=rng.random() < 0.5,
        velocity_m_s=None if rng.random() < 0.5 else np.array([rng.uniform(-5.0, 5.0) for _ in range(3)]),
    )


def _pack(values: list, signed: bool) -> bytes:
    """Binary datagram from raw field values (no range checks), with a matching tag (signed,
    FUZZ_KEY: an authentic sender of bad values) or CRC."""
    head = _HEADS[signed]
    n = 16 if signed else 14  # the fields before the velocity
    body = head.pack(*values[:n]) + struct.pack(f"<{len(values) - n}d", *values[n:])
    return body + (datagram_tag(FUZZ_KEY.secret, body) if signed else struct.pack("<I", zlib.crc32(body)))


_BINARY_OPS = ["flip", "truncate", "extend", "field", "field", "version", "crc"]


@st.composite
def binary_datagrams(draw) -> bytes:
    """Random bytes, or a valid binary datagram (signed or unsigned) mutated one or a few ways:
    bit flips, truncation, extension, a field replaced (NaN/inf/huge/random bits, bytes and
    integers; tag or CRC recomputed so validation is reached), a wrong version, a bad tag or CRC."""
    rng = rng_of(draw)
    kind = draw(pick("random", "magic+random", "mutated", "mutated", "mutated", "valid"))
    if kind == "random":
        return rng.randbytes(rng.randrange(MAX_DATAGRAM_BYTES + 8))
    if kind == "magic+random":
        return MAGIC + rng.randbytes(rng.randrange(BINARY_SIZE_WITH_VELOCITY + 8))
    signed = rng.random() < 0.5
    data = encode_datagram(random_sample(rng), key=FUZZ_KEY if signed else None)
    if kind == "valid":
        return data
    trailer = 16 if signed else 4
    for op in draw(picks(*_BINARY_OPS, min_size=1, max_size=3)):
        if op == "flip":
            for bit in rng.sample(range(8 * len(data)), min(len(data), rng.randint(1, 4))):
                data = data[: bit // 8] + bytes([data[bit // 8] ^ (1 << bit % 8)]) + data[bit // 8 + 1 :]
        elif op == "truncate":
            data = data[: rng.randrange(max(1, len(data)))]
        elif op == "extend":
            data = data + rng.randbytes(rng.randint(1, 40))
        elif op == "crc" and len(data) >= trailer:
            data = data[:-trailer] + rng.randbytes(trailer)
        elif len(data) in _SIZES[3 if signed else 1]:
            head = _HEADS[signed]
            n_vel = (len(data) - _SIZES[3 if signed else 1][0]) // 8
            values = list(head.unpack_from(data)) + list(struct.unpack_from(f"<{n_vel}d", data, head.size))
            integers = 9 if signed else 7  # magic .. t_ns (.. cell, echo): the rest are doubles
            i = 1 if op == "version" else rng.randrange(len(values))
            if i == 0:
                values[i] = rng.randbytes(4)
            elif i == 1 and op == "version":
                values[i] = rng.choice([0, 1, 2, 3, 4, 255, rng.randint(4, 255)])
            elif i <= 4:
                values[i] = rng.randrange(256)
            elif i < integers:
                values[i] = rng.getrandbits(32 if i in (5, 7) else 64)
            else:
                values[i] = rand_float(rng)
            data = _pack(values, signed)
    return data


_JSON_OPS = ["type", "drop", "extra", "nest", "number", "unicode"]
_JSON_EDITS = ["none", "none", "truncate", "insert", "deep", "huge", "bytes"]


@st.composite
def json_datagrams(draw) -> bytes:
    """A valid JSON datagram with keys changed (wrong types, huge numbers, NaN), dropped or added
    (unicode keys), values deeply nested, or its text truncated, edited or made of invalid UTF-8."""
    rng = rng_of(draw)
    obj = json.loads(encode_datagram(random_sample(rng), "json", FUZZ_KEY if rng.random() < 0.5 else None))
    for op in draw(picks(*_JSON_OPS, max_size=3)):
        key = rng.choice(sorted(obj)) if obj else "pos"
        if op == "type":
            obj[key] = rand_value(rng)
        elif op == "drop":
            obj.pop(key, None)
        elif op == "extra":
            obj[rand_text(rng, rng.randrange(8))] = rand_value(rng)
        elif op == "nest":
            depth = rng.randint(1, 480)
            obj[key] = json.loads("[" * depth + "]" * depth)
        elif op == "number":  # into a vector (to reach validation) or any key
            value = rng.choice(
                [10**400, -(10**30), 2**64, 2**32, -1, 1e308, 5e-324, math.nan, math.inf, rand_float(rng)]
            )
            vector = rng.choice(["pos", "quat", "vel"])
            if rng.random() < 0.7 and isinstance(obj.get(vector), list) and obj[vector]:
                obj[vector][rng.randrange(len(obj[vector]))] = value
            else:
                obj[key] = value
        else:
            obj[rand_text(rng, rng.randint(1, 4), "é中😀‮﻿a")] = rand_text(rng, 6)
    text = json.dumps(obj, ensure_ascii=rng.random() < 0.5, allow_nan=True)
    edit = draw(pick(*_JSON_EDITS))
    if edit == "truncate":
        text = text[: rng.randrange(len(text) + 1)]
    elif edit == "insert":
        i = rng.randrange(len(text) + 1)
        text = text[:i] + rand_text(rng, rng.randint(1, 6)) + text[i:]
    elif edit == "deep":  # nesting near the recursion limit, inside or beyond the size limit
        depth = rng.randint(400, 1000)
        text = '{"magic":"CGMC","version":1,"pos":' + "[" * depth + "]" * rng.randint(0, depth) + "}"
    elif edit == "huge":
        text = re.sub(
            r"-?\d+(\.\d+)?(e-?\d+)?",
            rng.choice(["1e999", "-1e999", "9" * 500, "1e-999"]),
            text,
            count=rng.randint(1, 3),
        )
    data = text.encode("utf-8", "surrogatepass")
    if edit == "bytes":
        i = rng.randrange(len(data) + 1)
        data = data[:i] + rng.randbytes(rng.randint(1, 4)) + data[i:]
    return data


def check_datagram(parser: str, data: bytes) -> None:
    """One case: parse_datagram returns a valid sample or a rejection with a datagram reason."""
    with Case(parser) as case:
        result = parse_datagram(data, keys=FUZZ_KEYS, allow_unsigned=True)
        if isinstance(result, Rejection):
            assert isinstance(result.reason, Reason) and result.detail, result
            case.reject(result.reason.value, DATAGRAM_REASONS)
            return
        assert isinstance(result, MocapSample), result
        case.accept()
        assert result.body_name == DEFAULT_BODY_NAMES[result.body_id]
        assert 0 <= result.sequence < 2**32 and 0 <= result.sender_time_ns < 2**64
        p, q, v = result.position_m, result.orientation_xyzw, result.velocity_m_s
        assert p.shape == (3,) and np.all(np.isfinite(p)) and np.linalg.norm(p) <= DEFAULT_LIMITS.max_position_m
        assert q.shape == (4,) and abs(np.linalg.norm(q) - 1.0) < 1e-9
        assert v is None or (np.all(np.isfinite(v)) and np.linalg.norm(v) <= DEFAULT_LIMITS.max_speed_m_s)
        if data[:1] != b"{":
            assert len(data) == _SIZES[data[4]][v is not None] and result.key_id == (1 if data[4] == 3 else None)


def test_fuzz_mocap_binary():
    """Random bytes and mutated binary datagrams: bit flips, truncation, extension, NaN/inf/huge
    fields, wrong versions, bad CRCs."""

    @FUZZ
    @given(binary_datagrams())
    def fuzz(data: bytes) -> None:
        check_datagram("mocap binary", data)

    run_fuzz(
        "mocap binary",
        fuzz,
        ("truncated", "oversized", "bad_magic", "bad_version", "bad_checksum", "bad_mac", "unknown_key", "not_finite"),
    )


def test_fuzz_mocap_json():
    """JSON datagrams: wrong types, missing and extra keys, deep nesting, huge numbers, unicode."""

    @FUZZ
    @given(json_datagrams())
    def fuzz(data: bytes) -> None:
        check_datagram("mocap json", data)

    run_fuzz("mocap json", fuzz, ("bad_json", "bad_field", "not_finite", "oversized", "bad_version", "bad_mac"))


def test_mocap_regressions():
    """Inputs that once mattered, kept as plain cases (one exact expectation each)."""
    deep = b'{"magic":"CGMC","version":1,"pos":' + b"[" * 490 + b"]" * 490 + b"}"
    assert parse_datagram(deep, allow_unsigned=True).reason is Reason.BAD_FIELD
    assert parse_datagram(deep[:-100], allow_unsigned=True).reason is Reason.BAD_JSON
    huge = encode_datagram(MocapSample(0, "", 1, 1, np.zeros(3), np.array([0, 0, 0, 1.0])), "json")
    assert (
        parse_datagram(huge.replace(b'"pos":[0.0', b'"pos":[' + b"9" * 400), allow_unsigned=True).reason
        is Reason.NOT_FINITE
    )
    signed_nan = encode_datagram(
        MocapSample(0, "", 1, 1, np.array([math.nan, 0, 0]), np.array([0, 0, 0, 1.0])), "json", FUZZ_KEY
    )  # authentic, and still validated
    assert parse_datagram(signed_nan, keys=FUZZ_KEYS).reason is Reason.NOT_FINITE


RETIRED_KEY = SigningKey(0, bytes(range(100, 132)))
"""A key the cell used before (its line is gone from the key file)."""
_ATTACKS = {
    "forged": {"bad_mac"},  # an allowed address, a key guessed (same id, other secret)
    "no code": {"unsigned", "truncated", "bad_mac"},  # unsigned, tag cut off, JSON without "mac"
    "replayed": {"replayed", "duplicate"},  # a captured datagram, from any port of the allowed host
    "retired key": {"unknown_key"},
    "byte flipped": {
        "bad_mac",
        "bad_magic",
        "bad_version",
        "unsigned",
        "bad_flags",
        "truncated",
        "oversized",
        "unknown_key",
        "bad_json",
        "bad_field",
    },
}


class AttackedReceiver:
    """A receiver of the cell's key (FUZZ_KEY) fed by the genuine hand stream of the cell's
    bridge (port 40000); every genuine datagram is also captured by the attacker."""

    BRIDGE = ("127.0.0.1", 40000)

    def __init__(self, captured: int = 64) -> None:
        self.delivered: list[ReceivedSample] = []
        self.receiver = MocapReceiver(
            bind=("127.0.0.1", 0),
            allowed_sources=["127.0.0.1"],
            keys=FUZZ_KEYS,
            queue_size=None,
            on_sample=self.delivered.append,
        )
        self.rng = random.Random(5)
        self.captured: list[bytes] = []
        self.now_s = 0.0
        self.echo = self.receiver.challenger.issue(0.0)  # the challenge the bridge echoes
        self.next_t_ns = 10**12  # sender time of the next genuine datagram, ns
        for _ in range(captured):
            self.genuine()

    def genuine(self) -> ReceivedSample | Rejection:
        """The bridge's next datagram (binary or JSON), t_ns = ``next_t_ns``."""
        sample = dataclasses.replace(random_sample(self.rng), body_id=0, sender_time_ns=self.next_t_ns, echo=self.echo)
        self.captured.append(encode_datagram(sample, self.rng.choice(["binary", "json"]), FUZZ_KEY))
        self.next_t_ns += 500_000
        self.now_s += 0.1  # past the conflict silence of any other feed
        return self.receiver.handle(self.captured[-1], self.BRIDGE, self.now_s)

    def close(self) -> None:
        self.receiver.stop()


@st.composite
def attacks(draw, rx: AttackedReceiver) -> tuple[str, bytes, bytes]:
    """One attack: (kind, datagram, the genuine datagram it was made from or b"")."""
    rng = rng_of(draw)
    kind = draw(pick(*_ATTACKS))
    fmt = draw(pick("binary", "json"))
    fresh = dataclasses.replace(
        random_sample(rng), body_id=0, sender_time_ns=rx.next_t_ns + rng.randrange(10**9), echo=rx.echo
    )
    if kind == "forged":
        return kind, encode_datagram(fresh, fmt, SigningKey(FUZZ_KEY.key_id, rng.randbytes(32))), b""
    if kind == "no code":
        how = rng.randrange(3)
        if how == 0:
            return kind, encode_datagram(fresh, fmt), b""  # a valid unsigned datagram
        if how == 1:
            return kind, encode_datagram(fresh, "binary", FUZZ_KEY)[:-16], b""
        obj = json.loads(encode_datagram(fresh, "json", FUZZ_KEY))
        del obj["mac"]
        return kind, json.dumps(obj).encode(), b""
    if kind == "replayed":
        return kind, rx.captured[-1] if rng.random() < 0.2 else rng.choice(rx.captured), b""
    if kind == "retired key":
        return kind, encode_datagram(fresh, fmt, RETIRED_KEY), b""
    original = encode_datagram(fresh, fmt, FUZZ_KEY)
    data = bytearray(original)
    data[rng.randrange(len(data))] ^= rng.randint(1, 255)
    return kind, bytes(data), original


def test_fuzz_attacks_on_signed_mocap_never_reach_the_monitor():
    """A forged datagram from an allowed address (wrong or missing code), a replayed capture,
    one signed with a retired key, a fresh valid one with one byte changed: each is rejected
    with its reason and changes nothing the monitor sees (``latest()``, the samples delivered);
    nor does it move the stream on: the bridge's next datagram, only just newer than the last
    accepted one, is still accepted. (A changed JSON text that still means the very same
    numbers, e.g. ``1e-05`` -> ``1E-05``, is the same datagram and may pass.)"""
    rx = AttackedReceiver()
    receiver = rx.receiver
    try:

        @FUZZ
        @given(st.data())
        def fuzz(data) -> None:
            kind, payload, original = data.draw(attacks(rx))
            port = data.draw(ints(1, 65535))
            with Case("mocap attacks") as case:
                latest, delivered = receiver.latest(), len(rx.delivered)
                result = receiver.handle(payload, ("127.0.0.1", port), rx.now_s + 0.05)
                if isinstance(result, ReceivedSample):
                    case.accept()
                    assert kind == "byte flipped" and payload[:1] == b"{", (kind, payload)
                    same = parse_datagram(original, keys=FUZZ_KEYS)
                    got = result.sample
                    assert (got.sequence, got.sender_time_ns, got.optical) == (
                        same.sequence,
                        same.sender_time_ns,
                        same.optical,
                    )
                    assert np.array_equal(got.position_m, same.position_m) and np.array_equal(
                        got.orientation_xyzw, same.orientation_xyzw
                    )
                    rx.next_t_ns = got.sender_time_ns + 1
                else:
                    assert isinstance(result, Rejection) and result.detail
                    case.reject(result.reason.value, _ATTACKS[kind])
                    now = receiver.latest()
                    assert now.keys() == latest.keys() and all(now[k] is v for k, v in latest.items())
                    assert len(rx.delivered) == delivered
                assert isinstance(rx.genuine(), ReceivedSample)

        fuzz()
    finally:
        rx.close()
    tally = TALLIES["mocap attacks"]
    assert tally.cases >= MIN_CASES
    if MIN_CASES >= 10_000:
        for reason in (
            "bad_mac",
            "unsigned",
            "truncated",
            "replayed",
            "duplicate",
            "unknown_key",
            "bad_magic",
            "bad_version",
            "bad_flags",
            "bad_json",
        ):
            assert tally.reasons[reason] > 0, (reason, tally.reasons)


# ----------------------------------------------------------------------------- (2) trace CSVs

TRACE_REASONS = frozenset(
    {
        "wrong_field_count",
        "non_numeric",
        "non_finite",
        "out_of_range",
        "non_increasing_timestamp",
        "duplicate_timestamp",
        "unterminated_row",
        "missing_part",
        "empty",
        "missing_column",
        "bad_header",
        "unreadable",
        "too_short",
        "wrong_unit",
    }
)
SKIP_REASONS = TRACE_REASONS | {"repeated_sample"}
ROBOT_LAYOUTS = {
    "ur_rtde": ([f"actual_q_{i}" for i in range(6)], [f"actual_qd_{i}" for i in range(6)]),
    "plain": ([f"q{i}" for i in range(6)], [f"qd{i}" for i in range(6)]),
    "joint_states": ([f"q{i + 1}" for i in range(6)], [f"qd{i + 1}" for i in range(6)]),
}
BAD_CELLS = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "Infinity",
    "",
    " ",
    "abc",
    '"1.0"',
    "'0.5'",
    "1_0",
    "0x1p3",
    "1e400",
    "-1e400",
    "1e300",
    "\u0661\u0662",
    "1,0",
    "90.0",
    "1800.0",
    "5e-324",
    "1.0\r",
    "\x00",
    "--1",
    "1e",
    "\ufeff1.0",
    "None",
]
EXTRA_COLUMNS = ["tau1", "target_q_0", "robot_mode", "part", "vx", "timestamp", "q0", "", " x ", "\u00e9t\u00e9"]
STEPS = [0.002] * 8 + [0.0, -0.001, -5.0, 1e-9, 5e-324, 1e300, 1e-300, 1e308]


_HEADER_OPS = ["drop", "rename", "dup", "space", "upper"]
_ROW_EDITS = ["none"] * 12 + ["cell", "cell", "text", "fields", "blank", "repeat"]


@st.composite
def trace_csvs(draw, columns: list[str], optional: list[str], text_column: str | None) -> bytes:
    """A small trace CSV around ``columns``: random header changes, cells (NaN/inf, text,
    quotes, huge), times (repeated, backwards, subnormal and huge steps), blank lines, line ends
    (LF, CRLF, CR), a missing last line end, a BOM, invalid UTF-8."""
    rng = rng_of(draw)
    header = ["timestamp"] + columns + (optional if draw(pick(False, True)) else [])
    if text_column is not None and draw(pick(False, True)):
        header.insert(1, text_column)
    if draw(ints(0, 5)) == 0:
        header.append(rng.choice(EXTRA_COLUMNS + [rand_text(rng, 4)]))
    for op in draw(picks(*_HEADER_OPS, max_size=2)) if draw(ints(0, 3)) == 0 else []:
        i = rng.randrange(len(header))
        if op == "drop" and len(header) > 1:
            header.pop(i)
        elif op == "rename":
            header[i] = rand_text(rng, rng.randrange(6))
        elif op == "dup":
            header.append(header[i])
        elif op == "space":
            header[i] = f" {header[i]}\t"
        else:
            header[i] = header[i].upper()
    if draw(pick(False, True)):
        rng.shuffle(header)
    t = draw(pick(0.0, 1234.5, -3.0, 1.7e9, 1e308, -1e308))
    parts = rng.sample(["hand", "elbow", "", " hand", "h\u00e4nd"], rng.randint(1, 2))
    steps = STEPS if draw(ints(0, 2)) == 0 else [0.002]
    rows = []
    for edit in draw(picks(*_ROW_EDITS, max_size=8)):
        t += rng.choice(steps)
        base = rng.uniform(-2.0, 2.0)
        cells = [
            repr(t)
            if name.strip() == "timestamp"
            else rng.choice(parts)
            if name.strip() == "part"
            else f"{base + 0.01 * j:.6f}"
            for j, name in enumerate(header)
        ]
        if edit in ("cell", "text"):
            cells[rng.randrange(len(cells))] = rng.choice(BAD_CELLS) if edit == "cell" else rand_text(rng, 4)
        elif edit == "fields":
            cells = cells[:-1] if rng.random() < 0.5 else cells + ["0.0"]
        rows.append(",".join(cells))
        if edit == "blank":
            rows.append(rng.choice(["", " ", "\t"]))
        elif edit == "repeat":
            rows.append(rows[-1])
    eol = draw(pick("\n", "\n", "\n", "\r\n", "\r"))
    text = eol.join([",".join(header)] + rows) + (eol if draw(ints(0, 5)) else "")
    data = text.encode("utf-8", "surrogatepass")
    if draw(ints(0, 9)) == 0:
        data = b"\xef\xbb\xbf" + data
    if draw(ints(0, 19)) == 0:
        i = rng.randrange(len(data) + 1)
        data = data[:i] + rng.randbytes(rng.randint(1, 3)) + data[i:]
    return data


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _check_times(t: np.ndarray) -> None:
    assert t.ndim == 1 and len(t) >= 1 and np.all(np.isfinite(t)), t
    assert np.all(np.diff(t) > 0), "accepted trace times are not strictly increasing"


def _read_trace(parser: str, read: Callable[[], Any], check: Callable[[Any], None]) -> None:
    with Case(parser) as case:
        try:
            result = read()
        except TraceError as exc:
            assert str(exc) and exc.path is not None
            case.reject(exc.reason, TRACE_REASONS)
            return
        case.accept()
        check(result)


def _check_robot(trace) -> None:
    _check_times(trace.t)
    n = len(trace.t)
    assert trace.q.shape == (n, 6) and trace.qd.shape == (n, 6)
    assert np.all(np.isfinite(trace.q)) and np.all(np.abs(trace.q) <= JOINT_POSITION_LIMIT_RAD)
    assert np.all(np.isfinite(trace.qd))
    assert trace.derived_velocity or np.all(np.abs(trace.qd) <= JOINT_SPEED_LIMIT_RAD_S)
    assert set(trace.skipped) <= SKIP_REASONS, trace.skipped


def _check_bodies(traces) -> None:
    assert traces
    for name, trace in traces.items():
        assert name and name == trace.name and name == name.strip()
        _check_times(trace.t)
        n = len(trace.t)
        assert trace.position.shape == (n, 3) and trace.velocity.shape == (n, 3)
        assert np.all(np.isfinite(trace.position)) and np.all(np.abs(trace.position) <= BODY_POSITION_LIMIT_M)
        assert np.all(np.isfinite(trace.velocity))
        assert set(trace.skipped) <= SKIP_REASONS, trace.skipped


def test_fuzz_robot_traces(fuzz_dir: Path):
    """Robot trace CSVs in the three layouts (ur_rtde, plain, joint_states), both modes and time bases."""
    path = fuzz_dir / "robot.csv"

    @FUZZ
    @given(
        st.sampled_from(sorted(ROBOT_LAYOUTS)).flatmap(lambda f: trace_csvs(*ROBOT_LAYOUTS[f], None)),
        st.booleans(),
        st.sampled_from(["recorded", "uniform"]),
    )
    def fuzz(data: bytes, skip: bool, retime: str) -> None:
        path.write_bytes(data)
        _read_trace("robot trace", lambda: read_robot_trace(path, retime=retime, skip_bad_rows=skip), _check_robot)

    run_fuzz(
        "robot trace",
        fuzz,
        ("non_numeric", "non_finite", "missing_column", "wrong_field_count", "non_increasing_timestamp"),
    )


def test_fuzz_body_traces(fuzz_dir: Path):
    """Body trace CSVs, one part per file or a ``part`` column, both modes and time bases."""
    path = fuzz_dir / "forearm.csv"

    @FUZZ
    @given(
        trace_csvs(["x", "y", "z"], ["vx", "vy", "vz"], "part"), st.booleans(), st.sampled_from(["recorded", "uniform"])
    )
    def fuzz(data: bytes, skip: bool, retime: str) -> None:
        path.write_bytes(data)
        _read_trace("body trace", lambda: read_body_traces(path, retime=retime, skip_bad_rows=skip), _check_bodies)

    run_fuzz("body trace", fuzz, ("non_numeric", "missing_column", "wrong_field_count", "missing_part"))


def test_trace_regressions(fuzz_dir: Path):
    """Timestamps that once crashed or poisoned velocity derivation."""
    path = fuzz_dir / "regression.csv"
    path.write_text("timestamp,q0,q1,q2,q3,q4,q5\n0,0,0,0,0,0,0\n5e-324,0,0,0,0,0,0\n")
    trace = read_robot_trace(path)  # subnormal time step: used to raise OverflowError
    assert np.array_equal(trace.qd, np.zeros((2, 6))) and trace.derived_velocity
    path.write_text("timestamp,q0,q1,q2,q3,q4,q5\n0,0,0,0,0,0,0\n5e-324,0,0,0,0,0,0.1\n")
    with pytest.raises(TraceError) as info:  # 0.1 rad in 5e-324 s: used to give qd = inf
        read_robot_trace(path)
    assert info.value.reason == "non_finite"
    path.write_text("timestamp,q0,q1,q2,q3,q4,q5\n-1e308,0,0,0,0,0,0\n0,0,0,0,0,0,0\n1e308,0,0,0,0,0,0\n")
    with pytest.raises(TraceError) as info:  # span overflows: used to give t = [nan, inf, inf]
        read_robot_trace(path, retime="uniform")
    assert info.value.reason == "non_finite"


# ----------------------------------------------------------------------------- (3) TOML configuration

CONFIG_REASONS = {  # reason code -> pattern of the ConfigError message
    "not_toml": r"not valid TOML",
    "not_utf8": r"not UTF-8",
    "unknown_key": r"unknown key ",
    "missing_key": r"missing (key|table) ",
    "not_a_table": r"expected a table",
    "not_a_list": r"expected a list",
    "not_a_number": r"expected a number",
    "not_finite": r"must be finite",
    "not_whole": r"expected a whole number",
    "not_bool": r"expected true or false",
    "not_a_string": r"expected a string",
    "not_positive": r"must be a positive number",
    "negative": r"must be a non-negative number|must be >= 0",
    "bad_choice": r"must be one of ",
    "bad_length": r"expected \d+ numbers",
    "no_link": r"no link to monitor",
    "unknown_link": r"unknown link ",
    "duplicate": r"listed twice|used twice|each listed once",
    "order": r"must not be smaller than",
    "out_of_range": (  # an interval, an output number, a timeout in periods, a register, a rate, a payload
        r"must be in [\[(]|a standard digital output 0-7|must be at least \d+ periods|one of ur_rtde's registers"
        r"|streams RTDE at up to|beyond UR's stopping data"
    ),
    "no_body": r"expected at least one \[\[(body|worker)\]\]",
    "empty_name": r"must not be empty",
    "no_warning_band": r"no warning band would be left",
    "tracker_mismatch": r"mocap id \d+ is tracker|one tracker name has two mocap ids",
    "unknown_worker": r"no \[\[worker\]\] named|no body part names it|needs a name of its own|carries none of its parts",
    "shared_bracelet": r"share one bracelet_port|each worker names its bracelet_port",
    "sphere_length": r"only a capsule has a length",
    "needs_another": r"needs (safety\.psd_mode|live\.cpus)|not with live\.rt_priority",  # settings that go together
}
SECTIONS: dict[str, type] = {
    "safety": SafetyConfig,
    "safety.iso": IsoSeparation,
    "robot": RobotConfig,
    "robot.tool": ToolShape,
    "body": BodyPart,
    "mocap": MocapConfig,
    "haptic": HapticConfig,
}
NESTED = {"safety": "iso", "robot": "tool"}


_GOOD: dict[str, Callable[[random.Random], Any]] = {
    "psd_m": lambda r: r.uniform(0.05, 0.5),
    "d_hmax_m": lambda r: r.uniform(0.5, 2.0),
    "fixed_d_ha_m": lambda r: r.uniform(0.5, 1.5),
    "warn_speed_fraction": lambda r: r.uniform(0.01, 1.0),
    "bind_port": lambda r: r.randint(0, 65535),
    "baudrate": lambda r: r.choice([9600, 115200, 1]),
    "mocap_id": lambda r: r.randint(0, 255),
    "name": lambda r: rand_text(r, r.randint(1, 8)),
    "links": lambda r: r.sample(UR10_LINKS, r.randint(1, 7)),
    "allowed_sources": lambda r: [rand_text(r, 9) for _ in range(r.randrange(3))],
    "rotation": lambda r: [r.uniform(-1, 1) for _ in range(9)],
    "size_m": lambda r: [r.uniform(0.001, 0.5) for _ in range(r.randint(2, 3))],
    "worker": lambda r: "worker",
    "tracker": lambda r: "",
    "shape": lambda r: "sphere",
    "length_m": lambda r: 0.0,
}
"""Plausible values of keys whose generic plausible value would often be invalid."""
_BAD_NUMBERS = [-1.0, 0, -0.0, math.nan, math.inf, -math.inf, 1e308, 10**30, -5, 2**63, 10**400]


_CHOICES = {
    "safety.psd_mode": get_args(PsdMode),
    "robot.tool.shape": get_args(ToolShapeKind),
    "haptic.on_lost": get_args(OnLost),
    "safety.iso.stopping_model": ("linear", "constant"),
}
"""Keys whose plausible values are their choices (the other choices get random text, so that
the fuzzer reaches the bad-choice rejection)."""


def good_value(rng: random.Random, section: str, name: str, kind: Any) -> Any:
    """A plausible value for key ``section.name`` of annotated type ``kind``."""
    if f"{section}.{name}" in _CHOICES:
        return rng.choice(_CHOICES[f"{section}.{name}"])
    if name in _GOOD:
        return _GOOD[name](rng)
    args = [a for a in get_args(kind) if a is not type(None)]
    if get_origin(kind) is tuple:
        return [rng.uniform(-1.0, 1.0) for _ in range(3)]
    kind = args[0] if args else kind
    if kind is bool:
        return rng.random() < 0.5
    if kind is int:
        return rng.randint(0, 70000)
    if kind is float:
        return rng.uniform(0.001, 2.0) if rng.random() < 0.8 else rng.randint(1, 3)
    return rand_text(rng, rng.randrange(10))


def config_table(rng: random.Random, section: str, fault: int) -> dict[str, Any]:
    """One table of ``section`` with every key plausible; with ``fault`` > 0 about one key in
    ``fault`` is missing, of a random type or a bad number, and an unknown key may appear."""
    cls = SECTIONS[section]
    hints = get_type_hints(cls)
    table = {}
    for f in fields(cls):
        if f.name in NESTED.values():
            continue
        kind = rng.randrange(3) if fault and rng.randrange(fault) == 0 else 3
        if kind == 1:
            table[f.name] = rand_value(rng, toml=True)
        elif kind == 2:
            table[f.name] = rng.choice(_BAD_NUMBERS)
        elif kind == 3:
            table[f.name] = good_value(rng, section, f.name, hints[f.name])
    if fault and rng.randrange(fault) == 0:
        table[rand_text(rng, rng.randint(1, 6))] = rand_value(rng, toml=True)
    return table


@st.composite
def config_tables(draw) -> dict[str, Any]:
    """A TOML document (as data) on the real key set (the config dataclasses' fields): at the
    drawn fault rate, keys are missing, of random types or bad numbers, unknown keys and
    sections appear, and sections are replaced by values that are not tables."""
    rng = rng_of(draw)
    fault = draw(pick(0, 0, 60, 20, 6))
    doc: dict[str, Any] = {}
    for section in draw(picks("robot", "body", "mocap", "haptic", max_size=4, unique=True)) + ["safety"]:
        if section == "body":
            value: Any = [config_table(rng, section, fault) for _ in range(rng.randint(1, 3))]
            for i, body in enumerate(value):
                if isinstance(body.get("name"), str):
                    body["name"] += str(i)
        else:
            value = config_table(rng, section, fault)
            if section in NESTED and rng.random() < 0.5:
                value[NESTED[section]] = config_table(rng, f"{section}.{NESTED[section]}", fault)
        if fault and rng.randrange(fault) == 0:
            value = rand_value(rng, toml=True)
        doc[section] = value
    if fault and rng.randrange(fault) == 0:
        doc[rand_text(rng, rng.randint(1, 6))] = rand_value(rng, toml=True)
    return doc


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


def _toml_value(value: Any) -> str:
    """A TOML inline value (the minimal writer the fuzzer needs; tomllib has none)."""
    if isinstance(value, Raw):
        return value.text
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return (
            '"'
            + "".join(
                f"\\u{ord(c):04X}" if ord(c) < 0x20 or ord(c) == 0x7F else "\\" + c if c in '"\\' else c for c in value
            )
            + '"'
        )
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"


def to_toml(doc: dict[str, Any], prefix: str = "") -> str:
    """TOML text of ``doc``: scalars and arrays as ``key = value``, tables as ``[a.b]``,
    arrays of tables as ``[[a]]``."""
    out = [
        f"{_toml_key(k)} = {_toml_value(v)}"
        for k, v in doc.items()
        if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))
    ]
    for k, v in doc.items():
        name = prefix + _toml_key(k)
        if isinstance(v, dict):
            out += [f"[{name}]", to_toml(v, name + ".")]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                out += [f"[[{name}]]", to_toml(item, name + ".")]
    return "\n".join(out) + "\n"


def _config_reason(message: str) -> str:
    matches = [code for code, pattern in CONFIG_REASONS.items() if re.search(pattern, message)]
    assert matches, f"ConfigError without a known reason: {message!r}"
    return matches[0]


def check_config(parser: str, path: Path, data: bytes) -> None:
    """One case: load_config gives a valid CellConfig or a ConfigError with a known reason."""
    path.write_bytes(data)
    with Case(parser) as case:
        try:
            cfg = load_config(path)
        except ConfigError as exc:
            message = str(exc)
            assert message.startswith(f"{path}: ") and len(message) > len(str(path)) + 2, message
            case.reject(_config_reason(message), set(CONFIG_REASONS))
            return
        case.accept()
        assert isinstance(cfg, CellConfig)
        validate(cfg)
        assert all(isinstance(v, float) and math.isfinite(v) for v in (cfg.safety.psd_m, cfg.safety.d_hmax_m))
        assert 0 <= cfg.mocap.bind_port <= 65535 and cfg.haptic.baudrate > 0
        assert all(0 <= b.mocap_id <= 255 for b in cfg.bodies)


def test_fuzz_config_documents(fuzz_dir: Path):
    """Random TOML documents built on the real key set (random values and types)."""
    path = fuzz_dir / "cell.toml"

    @FUZZ
    @given(config_tables())
    def fuzz(doc: dict[str, Any]) -> None:
        check_config("toml documents", path, to_toml(doc).encode("utf-8"))

    run_fuzz(
        "toml documents",
        fuzz,
        (
            "unknown_key",
            "missing_key",
            "not_a_number",
            "not_positive",
            "bad_choice",
            "not_a_table",
            "not_finite",
            "out_of_range",
        ),
    )


DEFAULT_TOML = DEFAULT_CONFIG_PATH.read_bytes()


_TOML_EDITS = [
    b"",
    b"-",
    b"nan",
    b"1e999",
    b"9" * 30,
    b'"x"',
    b"[",
    b"]",
    b"\n[safety]\n",
    b"\xff",
    b"true",
    b"=",
    b"0x7f",
    b"\x00",
    b"\r",
    b"'",
]


@st.composite
def config_texts(draw) -> bytes:
    """Random text or bytes, or the shipped configuration with random edits."""
    rng = rng_of(draw)
    kind = draw(pick("text", "bytes", "edit", "edit", "edit", "edit"))
    if kind == "text":
        return rand_text(rng, rng.randrange(60)).encode("utf-8")
    if kind == "bytes":
        return rng.randbytes(rng.randrange(60))
    data = DEFAULT_TOML
    for _ in range(draw(ints(1, 3))):
        i = rng.randrange(len(data) + 1)
        j = min(len(data), i + rng.randrange(12))
        new = rng.choice(_TOML_EDITS) if rng.random() < 0.7 else rand_text(rng, 3).encode("utf-8")
        data = data[:i] + new + data[j:]
    return data


def test_fuzz_config_text(fuzz_dir: Path):
    """Random text and bytes, and the shipped configuration with random edits."""
    path = fuzz_dir / "text.toml"

    @FUZZ
    @given(config_texts())
    def fuzz(data: bytes) -> None:
        check_config("toml text", path, data)

    run_fuzz("toml text", fuzz, ("not_toml", "not_utf8", "missing_key"))


SAFETY = (
    "[safety]\npsd_m = 0.25\npdd_m = 0.4\nd_hmax_m = 1.3\nreaction_time_s = 0.3\n"
    "k_r = 1.0\nk_h = 1.0\nstale_limit_s = 0.05\n"
)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("safety = 5\n", "not_a_table"),  # was TypeError
        (SAFETY + 'robot = "x"\n', "unknown_key"),  # after [safety]: safety.robot
        ('robot = "x"\n' + SAFETY, "not_a_table"),  # was ValueError (dict("x"))
        ("robot = [[1, 2]]\n" + SAFETY, "not_a_table"),  # was silently dict([[1, 2]])
        (SAFETY + "[mocap]\nbind_port = " + "9" * 400 + "\n", "not_finite"),  # was OverflowError
        (SAFETY + "[mocap]\nbind_port = 99999999999\n", "out_of_range"),  # was accepted
        (SAFETY + "[haptic]\nbaudrate = 0\n", "not_positive"),  # was accepted
        (SAFETY + '[[body]]\nname = "hand"\nradius_m = 0.05\nmocap_id = 256\n', "out_of_range"),
    ],
)
def test_config_regressions(fuzz_dir: Path, text: str, reason: str):
    path = fuzz_dir / "regression.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert _config_reason(str(info.value)) == reason, info.value


def test_config_rejects_non_utf8(fuzz_dir: Path):
    path = fuzz_dir / "latin1.toml"
    path.write_bytes(SAFETY.encode() + b"# caf\xe9\n")  # was UnicodeDecodeError
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(path)


# ----------------------------------------------------------------------------- (4) serial frames and replies

FRAME_REASONS = frozenset({"length", "framing", "checksum"})
COMMAND_REASONS = frozenset({"syntax", "unknown-command", "seq", "arity", "number", "range"})
_BODY_ALPHABET = "".join(chr(c) for c in range(0x20, 0x7F) if chr(c) not in "$*")
_LINE_OPS = ["flip", "crc", "lower", "cut", "add", "cr", "long"]


def mutate_line(rng: random.Random, line: bytes, ops: list[str]) -> bytes:
    """A frame line (without ``\\n``) with byte-level faults ``ops``."""
    for op in ops:
        i = rng.randrange(max(1, len(line)))
        if op == "flip" and line:
            line = line[:i] + bytes([line[i] ^ (1 << rng.randrange(8))]) + line[i + 1 :]
        elif op == "crc" and len(line) >= 2:
            line = line[:-2] + rng.choice([b"00", b"ZZ", b"G1", b"", b"*", line[-2:].lower()])
        elif op == "lower":
            line = line.lower()
        elif op == "cut":
            line = line[:i]
        elif op == "add":
            line = line[:i] + rng.randbytes(rng.randint(1, 3)) + line[i:]
        elif op == "cr":
            line = line + b"\r"
        elif op == "long":
            line = b"$" + b"A" * MAX_FRAME_BYTES + line[1:]
    return line


@st.composite
def frame_lines(draw) -> bytes:
    """Random bytes, or a valid frame around a random printable body, mutated."""
    rng = rng_of(draw)
    if draw(ints(0, 3)) == 0:
        return rng.randbytes(rng.randrange(80))
    line = encode_frame(rand_text(rng, rng.randint(1, 70), _BODY_ALPHABET))[:-1]
    return mutate_line(rng, line, draw(picks(*_LINE_OPS, max_size=2)))


def test_fuzz_decode_frame():
    """decode_frame on random and mutated lines: a body that re-encodes to the line, or FrameError."""

    @FUZZ
    @given(frame_lines())
    def fuzz(line: bytes) -> None:
        with Case("frames") as case:
            try:
                body = decode_frame(line)
            except FrameError as exc:
                case.reject(exc.reason, FRAME_REASONS)
                return
            case.accept()
            assert encode_frame(body) == line + b"\n"

    run_fuzz("frames", fuzz, tuple(sorted(FRAME_REASONS)))


_NUMBERS = [
    "0.000",
    "1.000",
    "-1.000",
    "-0.000",
    "0.5",
    "1e-1",
    "+0.500",
    "1.001",
    "-1.001",
    "2.000",
    "00.100",
    "0.1000",
    ".500",
    "nan",
    "inf",
    "0.12a",
    "-0.250",
    "1.00",
    "\u0661.000",
]
_ARITY = {"C": 2, "V": 2, "S": 0, "O": 0, "H": 0}
_SEQ_FAULTS = ["65536", "007", "-1", "", "1.0", "99999999", "0x1", " 1"]


@st.composite
def command_bodies(draw) -> str:
    """A command body: valid (name, sequence number, arguments) with token-level faults drawn
    (unknown name, bad sequence number, wrong arity, malformed or out-of-range numbers,
    separators), or random printable text."""
    rng = rng_of(draw)
    faults = draw(picks("name", "seq", "arity", "number", "sep", "text", max_size=2, unique=True))
    if "text" in faults:
        return rand_text(rng, rng.randrange(30), _BODY_ALPHABET)
    name = rng.choice("CVSOH") if "name" not in faults else rng.choice(["c", "X", "CC", "", "OK", "ERR", "SS"])
    seq = str(rng.randrange(65536)) if "seq" not in faults else rng.choice(_SEQ_FAULTS)
    arity = _ARITY.get(name, 2) if "arity" not in faults else rng.choice([0, 1, 2, 3])
    numbers = [
        f"{rng.uniform(-1.0, 1.0) if name == 'C' and i == 0 else rng.uniform(0.0, 1.0):.3f}" for i in range(arity)
    ]
    if "number" in faults and numbers:
        numbers[rng.randrange(len(numbers))] = rng.choice(_NUMBERS)
    sep = " " if "sep" not in faults else rng.choice(["  ", "\t", ","])
    body = sep.join([name, seq] + numbers)
    return body if "sep" not in faults or rng.random() < 0.5 else rng.choice([" ", ""]) + body + " "


def test_fuzz_parse_command():
    """The emulator's command parser: a Command that re-formats to the body, or CommandError."""

    @FUZZ
    @given(command_bodies())
    def fuzz(body: str) -> None:
        with Case("commands") as case:
            try:
                command = parse_command(body)
            except CommandError as exc:
                assert exc.seq is None or 0 <= exc.seq < 65536
                case.reject(exc.reason, COMMAND_REASONS)
                return
            case.accept()
            assert command.name in "CVSOH" and 0 <= command.seq < 65536
            assert " ".join([command.name, str(command.seq)] + [f"{v:.3f}" for v in command.values]) == body

    run_fuzz("commands", fuzz, tuple(sorted(COMMAND_REASONS)))


def expected_reply_outcome(line: bytes) -> str:
    """What the driver must make of one reply line (docs/haptic-protocol.md, "Replies")."""
    try:
        fields = decode_frame(line).split(" ")
    except FrameError as exc:
        return f"bad_{exc.reason}"
    if fields == ["EVT", "WATCHDOG"]:
        return "evt_watchdog"
    if len(fields) < 3 or fields[0] not in ("OK", "ERR"):
        return "bad_unexpected"
    return "ok" if fields[0] == "OK" else "err"


REPLY_REASONS = frozenset({"bad_length", "bad_framing", "bad_checksum", "bad_unexpected", "err", "evt_watchdog"})
_COUNTER_OF = {"ok": "ok_replies", "err": "err_replies", "evt_watchdog": "device_watchdog_events"}
_STATES = [
    "OFF 0.000 0.000 0.000 0.000",
    "STOP 0.000 1.000 1.000 1.000",
    "CUE 0.250 0.800 0.100 0.000",
    "CUE",
    "",
    "OFF 0.000",
    "BOGUS 1 2 3 4",
]


@st.composite
def reply_lines(draw) -> bytes:
    """One device line (without ``\\n``, shorter than a frame's limit): OK/ERR/EVT replies with
    random sequence numbers, states and faults, or random printable text or bytes."""
    rng = rng_of(draw)
    kind = draw(pick("OK", "OK", "ERR", "EVT", "text", "bytes"))
    if kind == "bytes":
        line = rng.randbytes(rng.randrange(40))
    else:
        seq = rng.choice([str(rng.randrange(70000)), "-", "", "x", "00"])
        body = {
            "OK": f"OK {seq} {rng.choice(_STATES)}",
            "ERR": f"ERR {seq} {rng.choice(['checksum', 'busy', 'range', ''])}",
            "EVT": rng.choice(["EVT WATCHDOG", "EVT", "EVT WATCHDOG X", "EVT  WATCHDOG"]),
            "text": rand_text(rng, rng.randint(1, 40), _BODY_ALPHABET),
        }[kind]
        line = mutate_line(rng, encode_frame(body)[:-1], draw(picks(*_LINE_OPS, max_size=2)))
    return line.replace(b"\n", b"")[: MAX_FRAME_BYTES - 2]


@pytest.fixture
def bracelet_pty():
    """A pty whose master plays the bracelet (protocol level) and a RecyGlide driver on its slave."""
    with raw_pty() as (master, port):
        driver = RecyGlide(port)
        assert wait_for(lambda: driver.connected, 5.0)
        yield master, driver
        driver.close()


def _drain(fd: int) -> None:
    while select.select([fd], [], [], 0)[0]:
        try:
            if not os.read(fd, 65536):
                return
        except BlockingIOError:
            return


def test_fuzz_driver_replies(bracelet_pty):
    """Device lines read by the RecyGlide driver through a real pty: every line is counted as
    OK, ERR, watchdog event or bad reply exactly as the protocol says, and the driver's writer
    thread survives them all (one connect, no port loss)."""
    master, driver = bracelet_pty
    counters = ("ok_replies", "err_replies", "device_watchdog_events", "bad_replies")

    @FUZZ
    @given(st.lists(reply_lines(), min_size=1, max_size=4))
    def fuzz(lines: list[bytes]) -> None:
        with Case("driver replies") as case:
            before = driver.stats()
            want = Counter()
            for line in lines:
                outcome = expected_reply_outcome(line)
                want[_COUNTER_OF.get(outcome, "bad_replies")] += 1
                if outcome == "ok":
                    case.accept()
                else:
                    case.reject(outcome, REPLY_REASONS)
            os.write(master, b"".join(line + b"\n" for line in lines))
            while True:  # bounded by the case alarm
                _drain(master)
                after = driver.stats()
                got = Counter({c: getattr(after, c) - getattr(before, c) for c in counters})
                if all(got[c] >= want[c] for c in counters):
                    break
                time.sleep(0.0001)
            assert +got == +want, (lines, got, want)

    run_fuzz("driver replies", fuzz, tuple(sorted(REPLY_REASONS - {"bad_length"})))  # lines < 64 B here
    stats = driver.stats()
    assert driver.connected and stats.connects == 1 and stats.port_losses == 0, stats


@pytest.mark.parametrize("line", [b"$OK*" + checksum("OK").encode(), b"", b"$EVT WATCHDOG*00", b"\xff\xfe"])
def test_decode_frame_rejects_plainly(line: bytes):
    """A few lines with one exact reason each (also pins the oracle above)."""
    expected = {b"": "bad_framing", b"\xff\xfe": "bad_framing", b"$EVT WATCHDOG*00": "bad_checksum"}
    assert expected_reply_outcome(line) == expected.get(line, "bad_unexpected")
