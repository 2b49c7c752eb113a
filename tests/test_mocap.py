"""Mocap link: datagram format, validation, and the UDP receiver against the sender emulator."""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from coboguider.config import ConfigError
from coboguider.emulators.mocap_sender import CsvTrace, Faults, MocapSender, line
from coboguider.io.mocap import (
    BINARY_SIZE,
    BINARY_SIZE_WITH_VELOCITY,
    MAX_DATAGRAM_BYTES,
    MAX_PENDING,
    UNSIGNED_SIZE,
    UNSIGNED_SIZE_WITH_VELOCITY,
    MocapReceiver,
    MocapSample,
    Reason,
    ReceivedSample,
    Rejection,
    Transform,
    VelocityEstimator,
    encode_datagram,
    parse_datagram,
)
from coboguider.io.mocap_keys import KeyFileError, KeyRing, load_key_file, new_key_ring, write_key_file
from support import datagrams_accounted, wait_for

REPO = Path(__file__).resolve().parent.parent
Q_ID = np.array([0.0, 0.0, 0.0, 1.0])
KEYS = new_key_ring(1)
KEY = KEYS.signing_key()


def sample(seq: int = 7, t_ns: int = 1_000_000, p=(0.1, -0.2, 0.3), q=Q_ID, v=(0.5, 0.0, -0.25),
           body: int = 0, optical: bool = True) -> MocapSample:
    return MocapSample(body, "hand", seq, t_ns, np.array(p, float), np.array(q, float),
                       None if v is None else np.array(v, float), optical)


def raw_binary(version=1, flags=0x03, body=0, reserved=0, seq=7, t_ns=1000, p=(0.1, 0.2, 0.3),
               q=(0.0, 0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), magic=b"CGMC") -> bytes:
    """A binary datagram laid out by hand from the offsets in docs/mocap-protocol.md."""
    body_bytes = magic + bytes([version, flags, body, reserved]) + struct.pack("<I", seq) + struct.pack("<Q", t_ns)
    body_bytes += struct.pack("<3d", *p) + struct.pack("<4d", *q)
    if flags & 0x01:
        body_bytes += struct.pack("<3d", *v)
    return body_bytes + struct.pack("<I", zlib.crc32(body_bytes))


def raw_signed(key: bytes = KEY.secret, key_id=1, version=2, flags=0x03, body=0, seq=7, t_ns=1000,
               p=(0.1, 0.2, 0.3), q=(0.0, 0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0)) -> bytes:
    """A signed binary datagram laid out by hand from docs/mocap-protocol.md, tagged with hmac."""
    signed = b"CGMC" + bytes([version, flags, body, key_id]) + struct.pack("<IQ", seq, t_ns)
    signed += struct.pack("<7d", *p, *q) + (struct.pack("<3d", *v) if flags & 0x01 else b"")
    return signed + hmac.new(key, signed, hashlib.sha256).digest()[:16]


def raw_json(**changes) -> bytes:
    obj = {"magic": "CGMC", "version": 1, "seq": 7, "t_ns": 1000, "body": 0, "pos": [0.1, 0.2, 0.3],
           "quat": [0.0, 0.0, 0.0, 1.0], "optical": True, "vel": [0.0, 0.1, 0.0]}
    obj.update(changes)
    return json.dumps({k: v for k, v in obj.items() if v is not ...}).encode()


def assert_same(a: MocapSample, b: MocapSample) -> None:
    assert (a.body_id, a.sequence, a.sender_time_ns, a.optical) == (b.body_id, b.sequence, b.sender_time_ns, b.optical)
    np.testing.assert_array_equal(a.position_m, b.position_m)
    np.testing.assert_allclose(a.orientation_xyzw, b.orientation_xyzw, rtol=0, atol=1e-15)
    assert (a.velocity_m_s is None) == (b.velocity_m_s is None)
    if a.velocity_m_s is not None:
        np.testing.assert_array_equal(a.velocity_m_s, b.velocity_m_s)


# --- format ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", ["binary", "json"])
@pytest.mark.parametrize("v", [(0.5, 0.0, -0.25), None])
@pytest.mark.parametrize("optical", [True, False])
@pytest.mark.parametrize("signed", [True, False])
def test_round_trip(fmt, v, optical, signed):
    q = Rotation.from_euler("xyz", [0.3, -1.2, 2.5]).as_quat()
    s = sample(seq=2**32 - 1, t_ns=2**63 + 12345, q=q, v=v, body=2, optical=optical)
    if signed:
        got = parse_datagram(encode_datagram(s, fmt, KEY), keys=KEYS)
    else:
        got = parse_datagram(encode_datagram(s, fmt), allow_unsigned=True)
    assert isinstance(got, MocapSample), got
    assert got.body_name == "elbow" and got.key_id == (1 if signed else None)
    assert_same(got, s)
    assert got.sender_time_s == pytest.approx((2**63 + 12345) * 1e-9)


def test_binary_layout_matches_doc():
    data = raw_binary(flags=0x01, seq=0xDEADBEEF, t_ns=5_000_000_001, p=(1.0, -2.0, 0.5), v=(0.1, 0.2, 0.3))
    assert len(data) == UNSIGNED_SIZE_WITH_VELOCITY == 104
    assert len(raw_binary(flags=0x02)) == UNSIGNED_SIZE == 80
    got = parse_datagram(data, allow_unsigned=True)
    assert isinstance(got, MocapSample) and not got.optical
    assert (got.sequence, got.sender_time_ns) == (0xDEADBEEF, 5_000_000_001)
    np.testing.assert_array_equal(got.position_m, [1.0, -2.0, 0.5])
    np.testing.assert_array_equal(got.velocity_m_s, [0.1, 0.2, 0.3])
    assert encode_datagram(got) == data


def test_signed_layout_matches_doc():
    data = raw_signed(flags=0x01, seq=0xDEADBEEF, t_ns=5_000_000_001, p=(1.0, -2.0, 0.5), v=(0.1, 0.2, 0.3))
    assert len(data) == BINARY_SIZE_WITH_VELOCITY == 116
    assert len(raw_signed(flags=0x02)) == BINARY_SIZE == 92
    got = parse_datagram(data, keys=KEYS)
    assert isinstance(got, MocapSample) and not got.optical and got.key_id == 1
    assert (got.sequence, got.sender_time_ns) == (0xDEADBEEF, 5_000_000_001)
    np.testing.assert_array_equal(got.velocity_m_s, [0.1, 0.2, 0.3])
    assert encode_datagram(got, key=KEY) == data
    # the JSON mac is the binary tag of the same values
    obj = json.loads(encode_datagram(got, "json", KEY))
    assert obj["mac"] == data[-16:].hex() and obj["key_id"] == 1 and obj["version"] == 2


DOC_KEY = bytes(range(32))
"""The example key of docs/mocap-protocol.md: bytes 00 01 .. 1f."""


def test_documented_example_datagram():
    """The signed example in docs/mocap-protocol.md, byte for byte (a bridge's test vector)."""
    doc = (REPO / "docs" / "mocap-protocol.md").read_text()
    example = doc.split("### Example (signed)", 1)[1].split("```", 2)[1]
    doc_bytes = bytes.fromhex("".join(line[6:] for line in example.strip().splitlines()))
    ring = KeyRing({1: DOC_KEY})
    s = sample(seq=42, t_ns=1234567890123, p=(0.5, -0.25, 1.0), q=Q_ID, v=(0.1, 0.0, 0.0))
    assert encode_datagram(s, key=ring.signing_key()) == doc_bytes
    assert isinstance(parse_datagram(doc_bytes, keys=ring), MocapSample)
    json_line = doc.split("### Example (signed)", 1)[1].split("```json", 1)[1].split("```", 1)[0].strip()
    assert isinstance(parse_datagram(json_line.encode(), keys=ring), MocapSample)
    assert json.loads(json_line)["mac"] == doc_bytes[-16:].hex()


def test_encode_rejects_out_of_range():
    with pytest.raises(ValueError):
        encode_datagram(sample(seq=2**32))
    with pytest.raises(ValueError):
        encode_datagram(sample(), "xml")


def _bin_reasons():
    good = raw_binary()
    return [
        (b"", Reason.TRUNCATED),
        (b"CG", Reason.TRUNCATED),
        (good[:5], Reason.TRUNCATED),
        (good[:-1], Reason.TRUNCATED),
        (raw_binary(flags=0x00)[:79], Reason.TRUNCATED),
        (good + b"\x00", Reason.OVERSIZED),
        (b"{" + b" " * MAX_DATAGRAM_BYTES, Reason.OVERSIZED),
        (b"XGMC" + good[4:], Reason.BAD_MAGIC),
        (raw_binary(version=3), Reason.BAD_VERSION),
        (raw_binary(flags=0x07), Reason.BAD_FLAGS),
        (raw_binary(reserved=1), Reason.BAD_FLAGS),
        (good[:30] + bytes([good[30] ^ 0x10]) + good[31:], Reason.BAD_CHECKSUM),
        (raw_binary(body=9), Reason.UNKNOWN_BODY),
        (raw_binary(p=(math.nan, 0.0, 0.0)), Reason.NOT_FINITE),
        (raw_binary(q=(0.0, 0.0, math.inf, 1.0)), Reason.NOT_FINITE),
        (raw_binary(v=(0.0, -math.inf, 0.0)), Reason.NOT_FINITE),
        (raw_binary(p=(3.0, 3.0, 3.0)), Reason.OUT_OF_WORKSPACE),
        (raw_binary(q=(0.0, 0.0, 0.0, 1.01)), Reason.NON_UNIT_QUATERNION),
        (raw_binary(q=(0.0, 0.0, 0.0, 0.0)), Reason.NON_UNIT_QUATERNION),
        (raw_binary(v=(11.0, 0.0, 0.0)), Reason.ABSURD_VELOCITY),
    ]


def _json_reasons():
    return [
        (b"{not json", Reason.BAD_JSON),
        (b'{"a": \xff}', Reason.BAD_JSON),
        (b"[" * 1000, Reason.BAD_MAGIC),  # not a '{' datagram at all
        (b"{" + b'"a":{' * 150 + b"}" * 151, Reason.BAD_MAGIC),
        (b'{"a":' + b"[" * 1015, Reason.BAD_JSON),  # deep nesting, unterminated
        (raw_json(magic="CGMX"), Reason.BAD_MAGIC),
        (raw_json(version=3), Reason.BAD_VERSION),
        (raw_json(version=True), Reason.BAD_VERSION),
        (raw_json(seq=...), Reason.BAD_FIELD),
        (raw_json(extra=1), Reason.BAD_FIELD),
        (raw_json(seq=-1), Reason.BAD_FIELD),
        (raw_json(seq=2**32), Reason.BAD_FIELD),
        (raw_json(seq=1.5), Reason.BAD_FIELD),
        (raw_json(body=True), Reason.BAD_FIELD),
        (raw_json(optical=1), Reason.BAD_FIELD),
        (raw_json(pos=[0.1, 0.2]), Reason.BAD_FIELD),
        (raw_json(quat=[0, 0, "0", 1]), Reason.BAD_FIELD),
        (raw_json(vel=[0, 0, False]), Reason.BAD_FIELD),
        (raw_json(body=4), Reason.UNKNOWN_BODY),
        (raw_json(pos=[math.nan, 0, 0]), Reason.NOT_FINITE),
        (b'{"magic":"CGMC","version":1,"seq":1,"t_ns":1,"body":0,"pos":[1e999,0,0],"quat":[0,0,0,1],"optical":true}',
         Reason.NOT_FINITE),
        (raw_json(pos=[10**400, 0, 0]), Reason.NOT_FINITE),
        (raw_json(pos=[0, -5.01, 0]), Reason.OUT_OF_WORKSPACE),
        (raw_json(quat=[0.5, 0.5, 0.5, 0.6]), Reason.NON_UNIT_QUATERNION),
        (raw_json(vel=[0, 0, -20]), Reason.ABSURD_VELOCITY),
    ]


@pytest.mark.parametrize("data,reason", _bin_reasons() + _json_reasons())
def test_rejection_reasons(data, reason):
    got = parse_datagram(data, allow_unsigned=True)
    assert isinstance(got, Rejection), got
    assert got.reason is reason, got
    assert got.detail


def _signed_json(**changes) -> bytes:
    obj = json.loads(encode_datagram(sample(), "json", KEY))
    obj.update(changes)
    return json.dumps({k: v for k, v in obj.items() if v is not ...}).encode()


def _signed_reasons():
    good = raw_signed()
    other = new_key_ring(1).signing_key()  # same id, another secret: a forger's guess
    flip = lambda data, i: data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]  # noqa: E731
    mac = json.loads(_signed_json())["mac"]
    return [
        (raw_binary(), Reason.UNSIGNED),  # a valid unsigned datagram: no code at all
        (raw_json(), Reason.UNSIGNED),
        (good[:-16], Reason.TRUNCATED),  # tag cut off
        (good[:-1], Reason.TRUNCATED),
        (good + b"\x00", Reason.OVERSIZED),
        (raw_signed(key_id=9), Reason.UNKNOWN_KEY),  # a retired key's id
        (raw_signed(key=other.secret), Reason.BAD_MAC),
        (good[:-16] + bytes(16), Reason.BAD_MAC),
        (flip(good, 8), Reason.BAD_MAC),  # seq
        (flip(good, 12), Reason.BAD_MAC),  # t_ns
        (flip(good, 6), Reason.BAD_MAC),  # body id
        (flip(good, 30), Reason.BAD_MAC),  # position
        (flip(good, len(good) - 1), Reason.BAD_MAC),  # tag
        (raw_signed(body=9), Reason.UNKNOWN_BODY),  # authentic, then validated like any other
        (raw_signed(p=(9.0, 0.0, 0.0)), Reason.OUT_OF_WORKSPACE),
        (_signed_json(mac=...), Reason.BAD_MAC),
        (_signed_json(mac=mac.upper()), Reason.BAD_MAC),
        (_signed_json(mac=mac[:-2]), Reason.BAD_MAC),
        (_signed_json(mac=7), Reason.BAD_MAC),
        (_signed_json(mac=("0" if mac[0] != "0" else "1") + mac[1:]), Reason.BAD_MAC),
        (_signed_json(seq=8), Reason.BAD_MAC),
        (_signed_json(pos=[0.1, -0.2, 0.30000000000000004]), Reason.BAD_MAC),  # one ulp
        (_signed_json(optical=False), Reason.BAD_MAC),
        (_signed_json(vel=None), Reason.BAD_MAC),
        (_signed_json(key_id=9), Reason.UNKNOWN_KEY),
        (_signed_json(key_id=...), Reason.BAD_FIELD),
        (_signed_json(key_id=256), Reason.BAD_FIELD),
    ]


@pytest.mark.parametrize("data,reason", _signed_reasons())
def test_signed_rejection_reasons(data, reason):
    got = parse_datagram(data, keys=KEYS)
    assert isinstance(got, Rejection), got
    assert got.reason is reason, got
    assert got.detail


def test_key_rotation_accepts_both_keys_and_not_a_retired_one():
    old, new = KEYS.signing_key(), new_key_ring(2).signing_key()
    both, only_new = KeyRing({1: old.secret, 2: new.secret}), KeyRing({2: new.secret})
    for fmt in ("binary", "json"):
        assert parse_datagram(encode_datagram(sample(), fmt, old), keys=both).key_id == 1
        assert parse_datagram(encode_datagram(sample(), fmt, new), keys=both).key_id == 2
        assert parse_datagram(encode_datagram(sample(), fmt, old), keys=only_new).reason is Reason.UNKNOWN_KEY
        assert parse_datagram(encode_datagram(sample(), fmt, new), keys=None).reason is Reason.UNKNOWN_KEY


def test_json_vel_may_be_absent_or_null():
    for data in (raw_json(vel=...), raw_json(vel=None)):
        got = parse_datagram(data, allow_unsigned=True)
        assert isinstance(got, MocapSample) and got.velocity_m_s is None
    signed = encode_datagram(sample(v=None), "json", KEY)
    assert b'"vel"' not in signed
    got = parse_datagram(signed.replace(b',"mac"', b',"vel":null,"mac"'), keys=KEYS)
    assert isinstance(got, MocapSample) and got.velocity_m_s is None


def test_quaternion_within_tolerance_is_renormalised():
    got = parse_datagram(raw_binary(q=(0.0, 0.0, 0.0, 1.0005)), allow_unsigned=True)
    assert isinstance(got, MocapSample)
    assert np.linalg.norm(got.orientation_xyzw) == pytest.approx(1.0, abs=1e-12)


def _check_result(got):
    assert isinstance(got, (MocapSample, Rejection))
    if isinstance(got, MocapSample):
        assert np.all(np.isfinite(got.position_m)) and np.linalg.norm(got.position_m) <= 5.0
        assert abs(np.linalg.norm(got.orientation_xyzw) - 1.0) < 1e-9
        assert 0 <= got.sequence < 2**32 and 0 <= got.sender_time_ns < 2**64
    else:
        assert isinstance(got.reason, Reason)


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=1100),
                 st.binary(max_size=120).map(lambda b: b"CGMC" + b),
                 st.binary(max_size=120).map(lambda b: b"CGMC\x01" + b)))
def test_fuzz_random_bytes_never_raise(data):
    _check_result(parse_datagram(data, keys=KEYS, allow_unsigned=True))


_VALID = [encode_datagram(sample(v=v), fmt, key) for fmt in ("binary", "json") for v in ((0.1, 0, 0), None)
          for key in (KEY, None)]


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_VALID), st.lists(st.tuples(st.integers(0, 200), st.integers(0, 255), st.sampled_from(
    ["set", "insert", "delete", "truncate"])), min_size=1, max_size=4))
def test_fuzz_mutated_valid_datagrams_never_raise(data, edits):
    buf = bytearray(data)
    for pos, value, op in edits:
        i = pos % (len(buf) + 1)
        if op == "set" and i < len(buf):
            buf[i] = value
        elif op == "insert":
            buf.insert(i, value)
        elif op == "delete" and i < len(buf):
            del buf[i]
        elif op == "truncate":
            del buf[i:]
    got = parse_datagram(bytes(buf), keys=KEYS, allow_unsigned=True)
    _check_result(got)
    if data.startswith(b"CGMC") and bytes(buf) != data and isinstance(got, MocapSample):
        # a changed binary datagram can only pass if unsigned and its CRC still matches (valid by construction)
        assert got.key_id is None and zlib.crc32(bytes(buf[:-4])) == struct.unpack("<I", bytes(buf[-4:]))[0]
    if data.startswith(b"CGMC\x02") and isinstance(got, MocapSample):
        assert bytes(buf) == data  # a signed datagram passes only unchanged


# --- transform and velocity filter ----------------------------------------------------------------

def test_transform():
    rot = Rotation.from_euler("zyx", [0.7, -0.2, 1.1])
    t = Transform.from_row_major(rot.as_matrix().ravel(), (0.5, -0.1, 0.8))
    np.testing.assert_allclose(t.point(np.array([1.0, 0.0, 0.0])), rot.apply([1.0, 0, 0]) + [0.5, -0.1, 0.8])
    np.testing.assert_allclose(t.vector(np.array([0.0, 2.0, 0.0])), rot.apply([0.0, 2.0, 0]))
    q = Rotation.from_euler("x", 0.4)
    got = Rotation.from_quat(t.orientation(q.as_quat()))
    assert (got.inv() * (rot * q)).magnitude() < 1e-12
    with pytest.raises(ValueError):
        Transform(np.diag([1.0, 1.0, -1.0]), np.zeros(3))  # a mirror
    with pytest.raises(ValueError):
        Transform(np.eye(3) * 1.1, np.zeros(3))


def test_velocity_estimator_noise_and_constant_velocity():
    rng = np.random.default_rng(1)
    v = np.array([0.8, -0.3, 0.1])
    est = VelocityEstimator(window_s=0.02)
    assert est.update(0.0, np.zeros(3)) is None
    errors = []
    for k in range(1, 2000):
        t = k / 2000 + rng.uniform(-50e-6, 50e-6)
        got = est.update(t, v * t + rng.normal(0, 1e-4, 3))
        if k > 40:
            errors.append(np.linalg.norm(got - v))
    print(f"velocity estimate, 0.1 mm noise at 2 kHz: rms error {np.sqrt(np.mean(np.square(errors))) * 1e3:.1f} mm/s")
    assert np.sqrt(np.mean(np.square(errors))) < 0.01
    est.reset()
    assert est.update(2.0, np.zeros(3)) is None


# --- receiver logic on its per-datagram step ------------------------------------------------------

SRC = ("127.0.0.1", 40000)


@pytest.fixture
def rx():
    """An unsigned receiver (allow_unsigned): one stream per (source, body)."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], restart_silence_s=0.5,
                      allow_unsigned=True)
    yield r
    r.stop()


@pytest.fixture
def srx():
    """A receiver of signed datagrams (keys 1 and 2), conflict silence 50 ms."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], keys=ROTATION, conflict_silence_s=0.05)
    yield r
    r.stop()


KEY2 = new_key_ring(2).signing_key()
ROTATION = KeyRing({1: KEY.secret, 2: KEY2.secret})


def sfeed(r: MocapReceiver, seq: int, now_s: float, t_ns: int | None = None, source=SRC, p=(0.1, 0.2, 0.3),
          key=KEY, body=0):
    """A signed datagram (t_ns from seq unless given) handled at ``now_s``."""
    data = encode_datagram(sample(seq=seq, t_ns=seq * 500_000 + 1 if t_ns is None else t_ns, p=p, body=body), key=key)
    return r.handle(data, source, now_s)


def feed(r: MocapReceiver, seq: int, now_s: float, t_ns: int | None = None, source=SRC, p=(0.1, 0.2, 0.3)):
    return r.handle(encode_datagram(sample(seq=seq, t_ns=seq * 500_000 + 1 if t_ns is None else t_ns, p=p)),
                    source, now_s)


def test_sequence_order_duplicates_and_restart(rx):
    assert isinstance(feed(rx, 10, 0.0), ReceivedSample)
    assert feed(rx, 10, 0.001).reason is Reason.DUPLICATE
    assert feed(rx, 9, 0.002).reason is Reason.OUT_OF_ORDER
    assert isinstance(feed(rx, 13, 0.003), ReceivedSample)
    assert feed(rx, 14, 0.004, t_ns=13 * 500_000 + 1).reason is Reason.TIME_NOT_INCREASING
    assert feed(rx, 0, 0.4).reason is Reason.OUT_OF_ORDER  # restart too soon: still dropped
    got = feed(rx, 0, 0.6, t_ns=5)  # 0.597 s after the last accepted sample: a restart
    assert isinstance(got, ReceivedSample)
    assert isinstance(feed(rx, 1, 0.601, t_ns=6), ReceivedSample)
    c = rx.counters()
    assert (c["accepted"], c["duplicate"], c["out_of_order"], c["time_not_increasing"], c["restarts"], c["lost"]) == \
        (4, 1, 2, 1, 1, 2)


def test_sequence_wraps(rx):
    seqs = [2**32 - 2, 2**32 - 1, 0, 1]
    for i, s in enumerate(seqs):
        assert isinstance(feed(rx, s, i * 1e-3, t_ns=1000 + i), ReceivedSample)
    assert feed(rx, 2**32 - 1, 0.01, t_ns=2000).reason is Reason.OUT_OF_ORDER


def test_streams_are_per_source_and_body(rx):
    assert isinstance(feed(rx, 100, 0.0), ReceivedSample)
    assert isinstance(feed(rx, 5, 0.001, source=("127.0.0.1", 40001)), ReceivedSample)
    other_body = encode_datagram(sample(seq=5, body=1))
    assert isinstance(rx.handle(other_body, SRC, 0.002), ReceivedSample)
    assert set(rx.latest()) == {"hand", "forearm"}
    assert rx.counters()["accepted"] == 3


def test_signed_stream_is_key_and_body_wherever_it_comes_from(srx):
    """A capture played back from another port (or the same one) is not newer than what was
    accepted: dropped, whatever the silence in between; the real stream goes on."""
    other = ("127.0.0.1", 40001)
    for i in range(10):
        assert isinstance(sfeed(srx, i, i * 5e-4), ReceivedSample)
    assert sfeed(srx, 9, 0.006).reason is Reason.DUPLICATE
    assert sfeed(srx, 9, 0.007, source=other).reason is Reason.DUPLICATE
    assert sfeed(srx, 3, 0.008, source=other).reason is Reason.REPLAYED
    assert sfeed(srx, 3, 0.009).reason is Reason.REPLAYED
    assert sfeed(srx, 11, 0.010, t_ns=9 * 500_000 + 1).reason is Reason.REPLAYED  # newer seq, same time
    assert sfeed(srx, 5, 100.0, source=other).reason is Reason.REPLAYED  # 100 s of silence change nothing
    assert isinstance(sfeed(srx, 10, 100.0), ReceivedSample)
    assert sfeed(srx, 10, 100.1, key=KEY2).sample.key_id == 2  # another key: a stream of its own
    assert isinstance(sfeed(srx, 0, 100.2, body=1), ReceivedSample)  # another body too
    c = srx.counters()
    assert (c["accepted"], c["duplicate"], c["replayed"], c["restarts"], c["lost"]) == (13, 2, 4, 0, 0)


def test_signed_bridge_restart_is_accepted_at_once(srx):
    """A restarted bridge process starts its sequence anew but its monotonic clock goes on."""
    for i in range(5):
        sfeed(srx, 100 + i, i * 5e-4, t_ns=10**9 + i * 500_000)
    got = sfeed(srx, 0, 0.01, t_ns=10**9 + 10**7)  # same port, sequence from 0
    assert isinstance(got, ReceivedSample) and got.state.conflict == ""
    got = sfeed(srx, 7, 0.2, t_ns=10**9 + 2 * 10**8, source=("127.0.0.1", 40001))  # again, from a new port
    assert isinstance(got, ReceivedSample) and got.state.conflict == ""  # the old port is silent for > 50 ms
    c = srx.counters()
    assert c["restarts"] == 1 and c["lost"] == 6 and c["accepted"] == 7


def test_second_stream_of_a_body_part_is_a_conflict_until_one_is_silent(srx):
    a, b = ("127.0.0.1", 40000), ("127.0.0.1", 40001)
    assert sfeed(srx, 0, 0.000, source=a).state.conflict == ""
    got = sfeed(srx, 1, 0.001, source=b)  # a second bridge with the same key
    assert "127.0.0.1:40000" in got.state.conflict and "127.0.0.1:40001" in got.state.conflict
    assert srx.latest()["hand"].conflict == got.state.conflict
    assert sfeed(srx, 2, 0.002, source=a).state.conflict  # both keep sending: conflict on both
    assert sfeed(srx, 3, 0.030, source=a).state.conflict  # b silent 29 ms < 50 ms
    assert sfeed(srx, 4, 0.052, source=a).state.conflict == ""  # b silent 51 ms: over
    assert sfeed(srx, 5, 0.053, source=b, key=KEY2).state.conflict  # a key of its own does not help
    assert sfeed(srx, 6, 0.054, source=a, body=1).state.conflict == ""  # another body part is no conflict
    assert srx.counters()["conflicting"] == 4


def test_unsigned_streams_conflict_too(rx):
    assert feed(rx, 0, 0.0).state.conflict == ""
    assert feed(rx, 100, 0.001, source=("127.0.0.1", 40001)).state.conflict
    assert rx.counters()["conflicting"] == 1


def test_a_receiver_needs_keys_or_allow_unsigned():
    with pytest.raises(ValueError, match="allow_unsigned"):
        MocapReceiver(bind=("127.0.0.1", 0))
    r = MocapReceiver(bind=("127.0.0.1", 0), keys=KEYS)
    try:
        assert feed(r, 1, 0.0).reason is Reason.UNSIGNED
        assert r.authentication == "signed datagrams only (key ids 1)"
    finally:
        r.stop()


def test_silent_streams_are_forgotten(rx):
    for port in range(1000):
        assert isinstance(feed(rx, 5, port * 1e-2, source=("127.0.0.1", port)), ReceivedSample)
    assert len(rx._streams) <= 256
    assert feed(rx, 5, 10.0, source=("127.0.0.1", 999)).reason is Reason.DUPLICATE  # live stream kept


def test_allow_list_host_and_pair():
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=[("127.0.0.3", 7000)], allow_unsigned=True)
    try:
        assert isinstance(feed(r, 1, 0.0, source=("127.0.0.3", 7000)), ReceivedSample)
        assert feed(r, 2, 0.0, source=("127.0.0.3", 7001)).reason is Reason.SOURCE_NOT_ALLOWED
        assert feed(r, 2, 0.0, source=("127.0.0.1", 7000)).reason is Reason.SOURCE_NOT_ALLOWED
    finally:
        r.stop()


def test_from_config(tmp_path):
    from dataclasses import replace

    from coboguider.config import BodyPart, CellConfig, MocapConfig

    write_key_file(tmp_path / "cell.key", KEYS)
    rot = Rotation.from_euler("z", 0.5).as_matrix()
    cfg = CellConfig(bodies=(BodyPart("hand", 0.05, 3), BodyPart("elbow", 0.07, 1)),
                     mocap=replace(MocapConfig(), bind_port=0, allowed_sources=("127.0.0.4",),
                                   rotation=tuple(rot.ravel()), translation_m=(0.1, 0.2, 0.3),
                                   key_file=str(tmp_path / "cell.key")))
    r = MocapReceiver.from_config(cfg)
    try:
        assert r.address[0] == "127.0.0.1" and r.body_names == {3: "hand", 1: "elbow"}
        assert r.conflict_silence_s == cfg.safety.stale_limit_s and not r.allow_unsigned
        got = r.handle(encode_datagram(sample(seq=1, body=3, p=(1.0, 0.0, 0.0)), key=KEY), ("127.0.0.4", 9), 0.0)
        assert got.state.name == "hand"
        np.testing.assert_allclose(got.state.position, rot @ [1.0, 0, 0] + [0.1, 0.2, 0.3])
        assert sfeed(r, 2, 0.0).reason is Reason.SOURCE_NOT_ALLOWED
        assert r.handle(encode_datagram(sample(seq=3, body=3)), ("127.0.0.4", 9), 0.0).reason is Reason.UNSIGNED
    finally:
        r.stop()
    with pytest.raises(ConfigError, match="mocap.key_file: not set"):
        MocapReceiver.from_config(replace(cfg, mocap=replace(cfg.mocap, key_file="")))
    unsigned = MocapReceiver.from_config(replace(cfg, mocap=replace(cfg.mocap, key_file="", allow_unsigned=True)))
    try:
        assert unsigned.authentication.startswith("UNSIGNED")
        assert isinstance(unsigned.handle(encode_datagram(sample(body=3)), ("127.0.0.4", 9), 0.0), ReceivedSample)
    finally:
        unsigned.stop()


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o620, 0o602, 0o644])
def test_key_file_readable_or_writable_by_others_is_refused(tmp_path, mode):
    path = tmp_path / "cell.key"
    write_key_file(path, KEYS)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert load_key_file(path).keys == KEYS.keys
    os.chmod(path, mode)
    with pytest.raises(KeyFileError) as err:
        load_key_file(path)
    assert f"{mode:04o}" in str(err.value) and "chmod 600" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(FileExistsError):
        write_key_file(path, KEYS)  # never overwritten


@pytest.mark.parametrize("text,message", [
    ("", "no key"),
    ("# only a comment\n\n", "no key"),
    ("1 abcd\n", "hex digits"),
    ("256 " + "00" * 32, "hex digits"),
    ("x " + "00" * 32, "hex digits"),
    ("1 " + "zz" * 32, "hex digits"),
    ("1 " + "00" * 32 + "\n1 " + "11" * 32, "listed twice"),
    ("1 " + "00" * 32 + "\n2 " + "11" * 32 + "\n3 " + "22" * 32, "at most 2"),
])
def test_malformed_key_files(tmp_path, text, message):
    path = tmp_path / "cell.key"
    path.write_text(text)
    os.chmod(path, 0o600)
    with pytest.raises(KeyFileError, match=message):
        load_key_file(path)


def test_keygen_command_and_change_over(tmp_path):
    from coboguider.cli import main

    path = tmp_path / "cell.key"
    assert main(["keygen", str(path)]) == 0
    assert os.stat(path).st_mode & 0o777 == 0o600
    first = load_key_file(path)
    assert first.key_ids == (1,) and len(first.keys[1]) == 32
    assert main(["keygen", str(path)]) == 2  # exists: refused
    assert main(["keygen", str(path), "--add", "--key-id", "2"]) == 0
    both = load_key_file(path)
    assert both.key_ids == (1, 2) and both.keys[1] == first.keys[1] and both.keys[2] != first.keys[1]
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert main(["keygen", str(path), "--add", "--key-id", "3"]) == 2  # two keys already


def test_estimated_velocity_first_sample_not_published(rx):
    data = [encode_datagram(sample(seq=i, t_ns=i * 500_000, p=(0.1 + 0.5 * i * 5e-4, 0, 0), v=None)) for i in range(3)]
    first = rx.handle(data[0], SRC, 0.0)
    assert first.velocity_source == "none" and rx.latest() == {}
    second = rx.handle(data[1], SRC, 0.0005)
    assert second.velocity_source == "estimated"
    np.testing.assert_allclose(rx.latest()["hand"].velocity, [0.5, 0, 0], atol=1e-9)


def test_queue_overflow_and_callback_see_everything():
    seen = []

    def callback(r: ReceivedSample) -> None:
        seen.append(r.sample.sequence)
        if r.sample.sequence == 3:
            raise RuntimeError("consumer bug")

    r = MocapReceiver(bind=("127.0.0.1", 0), queue_size=10, on_sample=callback, allow_unsigned=True)
    try:
        for i in range(100):
            feed(r, i, i * 5e-4)
        c = r.counters()
        assert c["accepted"] == 100 and c["queue_overflow"] == 90 and c["callback_error"] == 1
        assert seen == list(range(100))
        assert [r.samples.get_nowait().sample.sequence for _ in range(10)] == list(range(10))
    finally:
        r.stop()


# --- real UDP against the sender emulator ---------------------------------------------------------

def drain(r: MocapReceiver) -> list[ReceivedSample]:
    out = []
    while not r.samples.empty():
        out.append(r.samples.get_nowait())
    return out


def settle(r: MocapReceiver, expected: int, timeout_s: float = 10.0) -> None:
    """Wait until the receiver accounts for ``expected`` datagrams (accepted, rejected or
    dropped by the kernel); polls, so the generous deadline costs nothing when they are there."""
    assert wait_for(lambda: datagrams_accounted(r.counters()) >= expected, timeout_s, poll_s=0.01), r.counters()


def velocity_restarts(got: list[ReceivedSample], window_s: float = 0.02) -> int:
    """Samples the velocity estimator has no estimate for: the first one, and each after a gap in
    sender time longer than its window (a late sender, a datagram dropped by the kernel)."""
    gap_s = np.diff([g.sample.sender_time_ns for g in got]) * 1e-9
    return 1 + int(np.count_nonzero(gap_s > window_s))


def run_stream(motion, receiver: dict | None = None, **sender):
    """Stream ``motion`` from a MocapSender thread (signed with KEY) to a fresh receiver (KEYS)
    until the sender ends; return the sender, every accepted sample in order, and the counters."""
    with MocapReceiver(bind=("127.0.0.1", 0), **{"keys": KEYS, **(receiver or {})}) as r:
        s = MocapSender(r.address, motion, **{"key": KEY, **sender}).start()
        s.join(5)
        settle(r, s.sent)
        return s, drain(r), r.counters()


def test_2khz_stream_from_sender_process(tmp_path):
    write_key_file(tmp_path / "cell.key", ROTATION)
    with MocapReceiver(bind=("127.0.0.1", 0), keys=ROTATION) as r:
        host, port = r.address
        proc = subprocess.Popen(
            [sys.executable, "-m", "coboguider.emulators.mocap_sender", "--to", f"{host}:{port}",
             "--rate", "2000", "--duration", "2.0", "--no-velocity", "--key-file", str(tmp_path / "cell.key"),
             "--key-id", "2"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 0, err
        sent = int(out.split()[1])
        settle(r, sent)
        got = drain(r)
        c = r.counters()
    seqs = [g.sample.sequence for g in got]
    t = np.array([g.state.t for g in got])
    rate = (len(t) - 1) / (t[-1] - t[0])
    gaps = np.diff(t)
    print(f"2 kHz stream: sent {sent}, accepted {len(got)} ({len(got) / sent:.2%}), kernel dropped "
          f"{c['kernel_dropped']}, receive rate {rate:.0f} Hz, max gap {gaps.max() * 1e3:.2f} ms, "
          f"p99 gap {np.percentile(gaps, 99) * 1e3:.2f} ms")
    assert sent == 4000  # one datagram per 0.5 ms slot of the 2 s (a late sender catches up)
    assert len(got) == c["accepted"] and c["accepted"] + c["kernel_dropped"] == sent  # none rejected
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert {g.sample.key_id for g in got} == {2}
    # exactly the samples after an estimator restart have no velocity estimate, whatever the load
    assert sum(g.velocity_source != "estimated" for g in got) == velocity_restarts(got)


def test_spoofed_source_is_dropped():
    near, far = line((0.5, 0.0, 0.3), (0.0, 0.0, 0.0)), line((4.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], keys=KEYS) as r:
        legit = MocapSender(r.address, near, rate_hz=1000, duration_s=0.5, source=("127.0.0.1", 0), key=KEY).start()
        spoof = MocapSender(r.address, far, rate_hz=1000, duration_s=0.5, source=("127.0.0.2", 0),
                            seq_start=10**6, key=KEY).start()
        legit.join(5)
        spoof.join(5)
        settle(r, legit.sent + spoof.sent)
        got = drain(r)
        c = r.counters()
        latest = r.latest()["hand"]
    assert c["source_not_allowed"] == spoof.sent > 400
    assert c["accepted"] == legit.sent == len(got)
    assert {g.source[0] for g in got} == {"127.0.0.1"}
    assert max(np.linalg.norm(g.state.position - [0.5, 0.0, 0.3]) for g in got) < 1e-12
    np.testing.assert_allclose(latest.position, [0.5, 0.0, 0.3])


def test_duplicates_and_reordering_are_dropped():
    faults = Faults(duplicate_prob=0.1, reorder_prob=0.1, seed=3)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.1, 0.0, 0.0)), rate_hz=2000, duration_s=0.5, faults=faults)
    seqs = [g.sample.sequence for g in got]
    assert all(b > a for a, b in zip(seqs, seqs[1:]))
    assert c["duplicate"] > 20 and c["replayed"] > 20  # signed: a late (reordered) datagram is not newer
    assert c["accepted"] + c["duplicate"] + c["replayed"] == s.sent
    assert c["accepted"] + c["lost"] == s.generated  # a reordered sample is lost, the rest arrive once
    u, got, c = run_stream(line((0.2, 0.0, 0.0), (0.1, 0.0, 0.0)), rate_hz=2000, duration_s=0.5, faults=faults,
                           key=None, receiver=dict(keys=None, allow_unsigned=True))
    assert c["duplicate"] > 20 and c["out_of_order"] > 20  # unsigned: by sequence number
    assert c["accepted"] + c["duplicate"] + c["out_of_order"] == u.sent


@pytest.mark.parametrize("replay_port", ["same", "other"])
def test_replayed_capture_is_dropped(replay_port):
    """A captured signed stream sent again, from the bridge's address and port or another port
    of the allowed host, is dropped as replayed (also after the bridge has gone silent)."""
    with MocapReceiver(bind=("127.0.0.1", 0), keys=KEYS) as r:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        attacker = sock if replay_port == "same" else socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            stream = [encode_datagram(sample(seq=i, t_ns=10**9 + i * 500_000), key=KEY) for i in range(200)]
            for i, d in enumerate(stream):
                sock.sendto(d, r.address)
                if i % 50 == 49:
                    time.sleep(0.005)  # stay within the kernel's receive buffer
            settle(r, 200)
            latest = r.latest()["hand"]
            time.sleep(0.6)  # longer than restart_silence_s: signed streams do not forget
            for i, d in enumerate(stream[:100] + stream[150:]):
                attacker.sendto(d, r.address)
                if i % 50 == 49:
                    time.sleep(0.005)
            settle(r, 350)
        finally:
            sock.close()
            attacker.close()
        c = r.counters()
        assert r.latest()["hand"] is latest  # the monitor's input did not change
    assert (c["accepted"], c["replayed"], c["duplicate"]) == (200, 149, 1)


def test_sender_restart_and_wrap_over_udp():
    faults = Faults(restart_at_s=0.2, restart_silence_s=0.7)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.0, 0.1, 0.0)), rate_hz=1000, duration_s=1.1,
                           seq_start=2**32 - 100, faults=faults, receiver=dict(restart_silence_s=0.5))
    assert c["restarts"] == 1 and c["accepted"] == s.sent and c["replayed"] == 0
    seqs = [g.sample.sequence for g in got]
    assert 2**32 - 1 in seqs and 0 in seqs  # wrapped before the restart, restarted at 0 after it


def test_corruption_is_detected():
    faults = Faults(corrupt_prob=0.3, seed=5)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.2, 0.0, 0.0)), rate_hz=2000, duration_s=0.5, faults=faults)
    rejected = sum(c[k.value] for k in Reason)
    assert c["bad_mac"] > 100 and c["accepted"] + rejected == s.sent
    for g in got:  # every accepted sample is exactly on the sent line
        t = (g.sample.sender_time_ns - got[0].sample.sender_time_ns) * 1e-9
        assert abs(g.state.position[1]) == 0 and abs(g.state.velocity[0] - 0.2) < 1e-9
        assert g.state.position[0] == pytest.approx(got[0].state.position[0] + 0.2 * t, abs=1e-6)


@pytest.mark.parametrize("fmt", ["binary", "json"])
def test_estimated_velocity_matches_constant_velocity(fmt):
    v = np.array([0.3, -0.2, 0.15])
    rot = Rotation.from_euler("z", math.pi / 2)
    transform = Transform(rot.as_matrix(), np.array([1.0, 0.0, 0.5]))
    s, got, _ = run_stream(line((0.1, 0.2, 0.0), v), rate_hz=2000, duration_s=0.4, fmt=fmt,
                           send_velocity=False, receiver=dict(transform=transform))
    estimated = [g for g in got if g.velocity_source == "estimated"]
    assert len(got) - len(estimated) == velocity_restarts(got) < len(got)  # "none": only after a restart
    est = np.array([g.state.velocity for g in estimated])
    err = np.linalg.norm(est - rot.apply(v), axis=1)
    print(f"estimated velocity ({fmt}): max error {err.max() * 1e3:.3f} mm/s over {len(est)} samples")
    assert err.max() < 0.005
    t0_ns, p0 = got[0].sample.sender_time_ns, got[0].sample.position_m
    for g in got:  # the sent line, and its image in the base frame
        np.testing.assert_allclose(g.sample.position_m - v * (g.sample.sender_time_ns - t0_ns) * 1e-9, p0, atol=1e-12)
        np.testing.assert_allclose(g.state.position, rot.apply(g.sample.position_m) + [1.0, 0.0, 0.5], atol=1e-12)


def test_stall_and_burst_timing():
    faults = Faults(stall_at_s=0.1, stall_for_s=0.3, burst_at_s=0.5, burst_hold_s=0.1)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.0, 0.0, 0.1)), rate_hz=1000, duration_s=0.7, faults=faults)
    assert c["accepted"] == s.sent and c["lost"] == 0  # the sequence continues across the stall
    sender_gaps = np.diff([g.sample.sender_time_ns * 1e-9 for g in got])
    # The 0.3 s stall: the first sample after it waits for its slot, so the gap is the stall less
    # however late the sample before it was sent; a busy machine's lateness is tolerated up to
    # half the stall. (No upper bound: lateness after the stall only makes the gap longer.)
    assert sender_gaps.max() > 0.15
    gaps = np.diff([g.state.t for g in got])
    burst = np.count_nonzero(gaps < 200e-6)  # nominal spacing is 1 ms
    assert burst > 50  # ~100 held samples arrive back to back


def test_csv_trace(tmp_path):
    path = tmp_path / "hand.csv"
    path.write_text("timestamp,x,y,z\n10.0,0.0,0.0,0.0\n10.5,0.5,0.0,0.25\n")
    trace = CsvTrace(path)
    assert trace.duration_s == 0.5
    s, got, _ = run_stream(trace, rate_hz=1000)
    assert 0 < len(got) == s.sent <= 501  # fewer if the sender lags: the trace ends at 0.5 s of real time
    for g in got:
        x, _, z = g.state.position
        assert z == pytest.approx(x / 2, abs=1e-12)
        if g.velocity_source == "estimated":
            np.testing.assert_allclose(g.state.velocity, [1.0, 0.0, 0.5], atol=1e-6)
    with pytest.raises(ValueError):
        bad = tmp_path / "bad.csv"
        bad.write_text("0,1,2\n1,2,3\n")
        CsvTrace(bad)


def test_receiver_survives_garbage_over_udp():
    rng = np.random.default_rng(7)
    with MocapReceiver(bind=("127.0.0.1", 0), keys=KEYS) as r:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for _ in range(300):
                sock.sendto(rng.bytes(int(rng.integers(0, 2000))), r.address)
            sock.sendto(b"CGMC" + rng.bytes(100), r.address)
            sock.sendto(b"{" + rng.bytes(50), r.address)
            sock.sendto(b"x" * 60000, r.address)
            sock.sendto(encode_datagram(sample(seq=1), key=KEY), r.address)
            settle(r, 304)
        finally:
            sock.close()
        c = r.counters()
        assert r._thread.is_alive()
    assert c["accepted"] == 1 and c["internal_error"] == 0
    assert sum(c[k.value] for k in Reason) == 303


def test_arrival_is_the_kernels_receive_time_not_the_read_time():
    """A datagram that waits in the socket keeps its arrival time: the wait counts as latency."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], queue_size=None, keys=KEYS)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        before = time.monotonic()
        tx.sendto(encode_datagram(sample(seq=1), key=KEY), r.address)
        after_send = time.monotonic()
        time.sleep(0.05)  # the reader is late
        read = time.monotonic()
        (got,) = r.receive_pending()
        # The kernel's wall-clock stamp is moved onto the monotonic clock with an offset read in
        # two calls; a preemption between them shifts it by its length, so 20 ms either side
        # (less than half of the 50 ms the reader is late: a read-time stamp still fails).
        assert before - 0.02 <= got.state.t <= after_send + 0.02, (before, got.state.t, read)
        assert read - got.state.t >= 0.045
    finally:
        tx.close()
        r.stop()


def test_an_injected_clock_is_used_as_given():
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], queue_size=None, clock=lambda: 42.0,
                      keys=KEYS)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(encode_datagram(sample(seq=1), key=KEY), r.address)
        time.sleep(0.01)
        (got,) = r.receive_pending()
        assert got.state.t == 42.0
    finally:
        tx.close()
        r.stop()


def test_receive_pending_returns_after_a_bounded_number_of_datagrams():
    """A flood (two bridges, an attacker) cannot keep the loop from stepping the monitor."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], queue_size=None, keys=KEYS)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        n = 300
        for i in range(n):
            tx.sendto(encode_datagram(sample(seq=i, t_ns=1000 + i), key=KEY), r.address)
        assert wait_for(lambda: r.queued_bytes >= n * BINARY_SIZE_WITH_VELOCITY, 5.0)
        first = r.receive_pending(max_datagrams=256)
        rest = r.receive_pending()
        assert len(first) == 256 and len(rest) == n - 256 and MAX_PENDING > 4000
    finally:
        tx.close()
        r.stop()
