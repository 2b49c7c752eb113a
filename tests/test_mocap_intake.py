"""Mocap intake, the receiver's per-datagram step (MocapReceiver.handle): streams, freshness,
conflicts, allow-list, configuration, consumers, angular velocity (coboguider.io.mocap.intake)."""

from __future__ import annotations

import numpy as np
import pytest
from mocap_samples import KEY, KEY2, KEYS, ROTATION, challenge_of, sample
from scipy.spatial.transform import Rotation

from coboguider.config import ConfigError
from coboguider.io.mocap import MocapReceiver, Reason, ReceivedSample, Rejection, Transform, encode_datagram
from coboguider.io.mocap.keys import write_key_file

SRC = ("127.0.0.1", 40000)


@pytest.fixture
def rx():
    """An unsigned receiver (allow_unsigned): one stream per (source, body)."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], restart_silence_s=0.5, allow_unsigned=True)
    yield r
    r.stop()


@pytest.fixture
def srx():
    """A receiver of signed datagrams (keys 1 and 2), conflict silence 50 ms."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], keys=ROTATION, conflict_silence_s=0.05)
    yield r
    r.stop()


def sfeed(
    r: MocapReceiver, seq: int, now_s: float, t_ns: int | None = None, source=SRC, p=(0.1, 0.2, 0.3), key=KEY, body=0
):
    """A signed datagram (t_ns from seq unless given, echoing the receiver's first challenge)
    handled at ``now_s``."""
    s = sample(seq=seq, t_ns=seq * 500_000 + 1 if t_ns is None else t_ns, p=p, body=body, echo=challenge_of(r))
    data = encode_datagram(s, key=key)
    return r.handle(data, source, now_s)


def feed(r: MocapReceiver, seq: int, now_s: float, t_ns: int | None = None, source=SRC, p=(0.1, 0.2, 0.3)):
    return r.handle(
        encode_datagram(sample(seq=seq, t_ns=seq * 500_000 + 1 if t_ns is None else t_ns, p=p)), source, now_s
    )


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
    assert (c["accepted"], c["duplicate"], c["out_of_order"], c["time_not_increasing"], c["restarts"], c["lost"]) == (
        4,
        1,
        2,
        1,
        1,
        2,
    )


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


@pytest.mark.parametrize("behind_ns", [1_000_000, 3600 * 10**9])
def test_a_second_bridge_with_a_clock_behind_is_a_conflict_though_never_accepted(srx, behind_ns):
    """Two bridges with the cell's key on two PCs: unrelated clocks. The one behind (1 ms, or an
    hour) has every datagram refused as not newer; it answers the current challenge, so it is
    live, and the samples accepted from the one ahead carry the conflict, whichever of the two is
    the cell's. Once it is silent for the conflict silence, no conflict."""
    ahead, behind = ("127.0.0.1", 40000), ("127.0.0.1", 40001)
    t0 = 10 * 3600 * 10**9
    assert sfeed(srx, 0, 0.000, t_ns=t0, source=ahead).state.conflict == ""
    conflicts = []
    for i in range(1, 20):  # interleaved, 1 ms apart, both at the same positions
        now_s = i * 1e-3
        assert sfeed(srx, i, now_s, t_ns=t0 + i * 10**6 - behind_ns, source=behind).reason is Reason.REPLAYED
        got = sfeed(srx, i, now_s + 5e-4, t_ns=t0 + i * 10**6 + 500_000, source=ahead)
        conflicts.append(got.state.conflict)
    assert all("127.0.0.1:40001" in c and "127.0.0.1:40000" in c for c in conflicts), conflicts
    assert srx.counters()["conflicting"] == 19 and srx.counters()["replayed"] == 19
    assert sfeed(srx, 30, 0.071, t_ns=t0 + 30 * 10**6, source=ahead).state.conflict == ""  # 51.5 ms silent


def test_a_capture_from_another_port_echoing_an_older_challenge_is_no_conflict(srx):
    """Refused for its echo (older than the one the stream echoes), not for its time: it does not
    show a bridge that is sending now, and the stream's samples carry no conflict."""
    first = challenge_of(srx)
    newer = srx.challenger.issue(0.0005)
    for i in range(3):
        data = encode_datagram(sample(seq=i, t_ns=10**9 + i * 10**6, echo=newer), key=KEY)
        assert srx.handle(data, SRC, 0.001 + i * 1e-3).state.conflict == ""
    capture = encode_datagram(sample(seq=0, t_ns=10**9, echo=first), key=KEY)
    assert srx.handle(capture, ("127.0.0.1", 40001), 0.0035).reason is Reason.REPLAYED
    data = encode_datagram(sample(seq=3, t_ns=10**9 + 3 * 10**6, echo=newer), key=KEY)
    assert srx.handle(data, SRC, 0.004).state.conflict == ""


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
        assert r.authentication == "signed datagrams only (key ids 1, cell 1), challenged"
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
    cfg = CellConfig(
        bodies=(BodyPart("hand", 0.05, 3), BodyPart("elbow", 0.07, 1)),
        mocap=replace(
            MocapConfig(),
            bind_port=0,
            allowed_sources=("127.0.0.4",),
            rotation=tuple(rot.ravel()),
            translation_m=(0.1, 0.2, 0.3),
            key_file=str(tmp_path / "cell.key"),
        ),
    )
    r = MocapReceiver.from_config(cfg)
    try:
        assert r.address[0] == "127.0.0.1" and r.body_names == {3: "hand", 1: "elbow"}
        assert r.conflict_silence_s == cfg.safety.stale_limit_s and not r.allow_unsigned
        echo = challenge_of(r)
        got = r.handle(
            encode_datagram(sample(seq=1, body=3, p=(1.0, 0.0, 0.0), echo=echo), key=KEY), ("127.0.0.4", 9), 0.0
        )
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


AXIS = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
Q0 = Rotation.from_euler("zyx", [0.3, -1.0, 2.0])


def turned(r, seq: int, t_ns: int, omega_rad_s: np.ndarray, sign: float = 1.0, v=(0.1, 0.0, 0.0)) -> bytes:
    """A signed datagram for ``r`` of a tracker turning at ``omega_rad_s`` (mocap frame) from Q0 at t_ns = 0."""
    q = (Rotation.from_rotvec(omega_rad_s * t_ns * 1e-9) * Q0).as_quat() * sign
    return encode_datagram(sample(seq=seq, t_ns=t_ns, q=q, v=v, echo=challenge_of(r)), key=KEY)


def test_angular_velocity_is_in_the_base_frame_and_starts_afresh_with_the_velocity():
    rot = Rotation.from_euler("zyx", [0.7, -0.2, 1.1])
    omega = 5.0 * AXIS
    r = MocapReceiver(bind=("127.0.0.1", 0), keys=KEYS, transform=Transform(rot.as_matrix(), np.array([0.5, 0.0, 0.8])))
    try:
        first = r.handle(turned(r, 1, 500_000, omega), SRC, 0.0)
        assert first.state.angular_velocity is None and r.latest()["hand"].angular_velocity is None  # velocity sent
        got = [r.handle(turned(r, i, i * 500_000, omega, (-1.0) ** i), SRC, i * 5e-4).state for i in range(2, 60)]
        for s in got:  # q and -q alike; exact: the timestamps are whole 0.5 ms
            np.testing.assert_allclose(s.angular_velocity, rot.apply(omega), rtol=0, atol=1e-9)
        assert np.linalg.norm(rot.apply(omega) - omega) > 1.0  # the frame matters
        late = r.handle(turned(r, 60, 60 * 500_000 + 25_000_000, omega), SRC, 0.06)  # 25 ms gap > 20 ms window
        assert late.state.angular_velocity is None and late.velocity_source == "sent"
        assert r.handle(turned(r, 61, 61 * 500_000 + 25_000_000, omega), SRC, 0.061).state.angular_velocity is not None
        restarted = r.handle(turned(r, 0, 62 * 500_000 + 25_000_000, omega), SRC, 0.062)  # bridge restart
        assert r.counters()["restarts"] == 1 and restarted.state.angular_velocity is None
        estimated = r.handle(turned(r, 1, 63 * 500_000 + 25_000_000, omega, v=None), SRC, 0.063)
        np.testing.assert_allclose(estimated.state.angular_velocity, rot.apply(omega), rtol=0, atol=1e-9)
    finally:
        r.stop()


@pytest.mark.parametrize("fmt", ["binary", "json"])
def test_a_bad_orientation_is_dropped_and_the_estimate_goes_on(srx, fmt):
    """Not finite or not unit: the datagram is dropped (counted, never a body state); the
    stream's next good sample is estimated from the good ones around it."""
    omega = 2.0 * AXIS
    bad = [(np.nan, 0.0, 0.0, 1.0), (0.0, np.inf, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1, 1.0)]
    states = []
    for i in range(1, 40):
        if i % 8 == 0:
            data = encode_datagram(sample(seq=i, t_ns=i * 500_000, q=bad[i // 8 - 1], echo=challenge_of(srx)), fmt, KEY)
            assert isinstance(srx.handle(data, SRC, i * 5e-4), Rejection)
        else:
            states.append(srx.handle(turned(srx, i, i * 500_000, omega), SRC, i * 5e-4).state)
    c = srx.counters()
    assert (c["accepted"], c["not_finite"] + c["non_unit_quaternion"] + c["bad_json"]) == (35, 4)
    assert c["non_unit_quaternion"] == 2
    assert states[0].angular_velocity is None
    for s in states[1:]:
        np.testing.assert_allclose(s.angular_velocity, omega, rtol=0, atol=1e-9)
