"""Mocap receiver over real UDP sockets against the sender emulator (coboguider.io.mocap.receiver,
coboguider.emulators.mocap_sender)."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mocap_samples import KEY, KEYS, ROTATION, challenge_of, sample
from scipy.spatial.transform import Rotation
from support import datagrams_accounted, wait_for

from coboguider.emulators.mocap_sender import CsvTrace, Faults, MocapSender, line, spinning
from coboguider.io.mocap import (
    BINARY_SIZE_WITH_VELOCITY,
    MAX_PENDING,
    MocapReceiver,
    Reason,
    ReceivedSample,
    Transform,
    encode_datagram,
)
from coboguider.io.mocap.keys import write_key_file

REPO = Path(__file__).resolve().parent.parent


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


AXIS = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])  # tilted: no frame axis


def windows(got: list[ReceivedSample], window_s: float = 0.02) -> list[np.ndarray]:
    """For each sample, the sender-time gaps between the consecutive samples of its estimator
    window (s): those the fit unwraps the orientation over."""
    t = np.array([g.sample.sender_time_ns for g in got]) * 1e-9
    return [np.diff(t[(t >= t[i] - window_s) & (t <= t[i])]) for i in range(len(t))]


def ended(sender: MocapSender) -> MocapSender:
    """``sender`` once it has ended on its own. A poll: a starved sender takes longer than its
    duration (a join of 5 s counted one still sending against what it had sent so far)."""
    sender.join(60.0)
    assert not sender.is_alive(), "the sender did not end"
    return sender


def run_stream(motion, receiver: dict | None = None, **sender):
    """Stream ``motion`` from a MocapSender thread (signed with KEY) to a fresh receiver (KEYS)
    until the sender ends; return the sender, every accepted sample in order, and the counters."""
    with MocapReceiver(bind=("127.0.0.1", 0), **{"keys": KEYS, **(receiver or {})}) as r:
        s = ended(MocapSender(r.address, motion, **{"key": KEY, **sender}).start())
        settle(r, s.sent)
        return s, drain(r), r.counters()


def test_2khz_stream_from_sender_process(tmp_path):
    write_key_file(tmp_path / "cell.key", ROTATION)
    with MocapReceiver(bind=("127.0.0.1", 0), keys=ROTATION) as r:
        host, port = r.address
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "coboguider.emulators.mocap_sender",
                "--to",
                f"{host}:{port}",
                "--rate",
                "2000",
                "--duration",
                "2.0",
                "--no-velocity",
                "--key-file",
                str(tmp_path / "cell.key"),
                "--key-id",
                "2",
                "--spin",
                "0.0",
                "0.0",
                "3.0",
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            out, err = proc.communicate(timeout=120)  # a new interpreter and 2 s of stream: slow when busy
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
    print(
        f"2 kHz stream: sent {sent}, accepted {len(got)} ({len(got) / sent:.2%}), kernel dropped "
        f"{c['kernel_dropped']}, receive rate {rate:.0f} Hz, max gap {gaps.max() * 1e3:.2f} ms, "
        f"p99 gap {np.percentile(gaps, 99) * 1e3:.2f} ms"
    )
    assert sent == 4000  # one datagram per 0.5 ms slot of the 2 s (a late sender catches up)
    # none rejected but the first, sent before the receiver knew the bridge to challenge it
    assert len(got) == c["accepted"] and c["accepted"] + c["kernel_dropped"] + c["unchallenged"] == sent
    assert 1 <= c["unchallenged"] < 100 and got[0].sample.sequence == c["unchallenged"]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert {g.sample.key_id for g in got} == {2}
    # exactly the samples after an estimator restart have no velocity estimate, whatever the load
    assert sum(g.velocity_source != "estimated" for g in got) == velocity_restarts(got)
    u = np.spacing(
        got[-1].sample.sender_time_ns * 1e-9
    )  # the bound: test_angular_velocity_of_a_turning_tracker_over_udp
    for g, gaps in zip(got, windows(got)):
        if g.state.angular_velocity is not None:
            assert np.linalg.norm(g.state.angular_velocity - [0.0, 0.0, 3.0]) <= 4 * (3.0 * u + 1e-15) / gaps.min()


def test_spoofed_source_is_dropped():
    near, far = line((0.5, 0.0, 0.3), (0.0, 0.0, 0.0)), line((4.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], keys=KEYS) as r:
        legit = MocapSender(r.address, near, rate_hz=1000, duration_s=0.5, source=("127.0.0.1", 0), key=KEY).start()
        spoof = MocapSender(
            r.address, far, rate_hz=1000, duration_s=0.5, source=("127.0.0.2", 0), seq_start=10**6, key=KEY
        ).start()
        ended(legit)
        ended(spoof)
        settle(r, legit.sent + spoof.sent)
        got = drain(r)
        c = r.counters()
        latest = r.latest()["hand"]
    assert c["source_not_allowed"] == spoof.sent > 400
    assert c["accepted"] + c["unchallenged"] == legit.sent and c["accepted"] == len(got) > 400
    assert {g.source[0] for g in got} == {"127.0.0.1"}
    assert max(np.linalg.norm(g.state.position - [0.5, 0.0, 0.3]) for g in got) < 1e-12
    np.testing.assert_allclose(latest.position, [0.5, 0.0, 0.3])


def test_duplicates_and_reordering_are_dropped():
    faults = Faults(duplicate_prob=0.1, reorder_prob=0.1, seed=3)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.1, 0.0, 0.0)), rate_hz=2000, duration_s=0.5, faults=faults)
    seqs = [g.sample.sequence for g in got]
    assert all(b > a for a, b in zip(seqs, seqs[1:]))
    assert c["duplicate"] > 20 and c["replayed"] > 20  # signed: a late (reordered) datagram is not newer
    assert c["accepted"] + c["duplicate"] + c["replayed"] + c["unchallenged"] == s.sent
    # a reordered sample is lost, the rest arrive once (from the first one the receiver could challenge)
    assert c["accepted"] + c["lost"] == s.generated - got[0].sample.sequence
    u, got, c = run_stream(
        line((0.2, 0.0, 0.0), (0.1, 0.0, 0.0)),
        rate_hz=2000,
        duration_s=0.5,
        faults=faults,
        key=None,
        receiver=dict(keys=None, allow_unsigned=True),
    )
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
            echo = challenge_of(r)
            stream = [encode_datagram(sample(seq=i, t_ns=10**9 + i * 500_000, echo=echo), key=KEY) for i in range(200)]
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
    s, got, c = run_stream(
        line((0.2, 0.0, 0.0), (0.0, 0.1, 0.0)),
        rate_hz=1000,
        duration_s=1.1,
        seq_start=2**32 - 100,
        faults=faults,
        receiver=dict(restart_silence_s=0.5),
    )
    assert c["restarts"] == 1 and c["accepted"] + c["unchallenged"] == s.sent and c["replayed"] == 0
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
    s, got, _ = run_stream(
        line((0.1, 0.2, 0.0), v),
        rate_hz=2000,
        duration_s=0.4,
        fmt=fmt,
        send_velocity=False,
        receiver=dict(transform=transform),
    )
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


@pytest.mark.parametrize("rate_rad_s", [0.5, 6.0, 40.0, 300.0])
def test_angular_velocity_of_a_turning_tracker_over_udp(rate_rad_s):
    """A tracker turning at a constant rate about a tilted axis, from the sender thread at 2 kHz,
    quaternion signs flipping ~every other sample, through a rotated mocap frame: the estimate is
    the turn in the base frame. 300 rad/s turns 6 rad per 20 ms window (> pi).

    The sender computes each orientation at its own timestamp (integer ns), so the path is exactly
    linear in time; the fit sees those times rounded to u = ulp(t) (7e-12 s at 12 h of uptime) and
    the orientations to ~1e-15 rad. The slope's error, sum tau_i e_i / sum tau_i^2 for errors
    |e_i| <= 2 (u |omega| + 1e-15) over times at least d apart, is at most 4 (u |omega| + 1e-15) / d
    (two samples d apart are the worst case). Unwrapping holds while consecutive samples in the
    window are less than pi / |omega| apart (always below 157 rad/s, the stream restarting after
    20 ms gaps); a window with a longer gap, possible only at 300 rad/s after a 10.5-20 ms stall of
    the sender on a busy machine, is left out and counted."""
    omega = rate_rad_s * AXIS
    rot = Rotation.from_euler("zyx", [0.7, -0.2, 1.1])
    turning = spinning(omega, Rotation.from_euler("x", 0.4).as_quat())
    flipping = lambda t_s: turning(t_s) * (-1.0 if math.sin(1e4 * t_s) > 0 else 1.0)  # noqa: E731
    s, got, _ = run_stream(
        line((0.2, 0.0, 0.3), (0.0, 0.0, 0.0)),
        rate_hz=2000,
        duration_s=0.3,
        orientation_xyzw=flipping,
        receiver=dict(transform=Transform(rot.as_matrix(), np.zeros(3))),
    )
    quats = np.array([g.sample.orientation_xyzw for g in got])
    flips = np.count_nonzero(np.einsum("ij,ij->i", quats[1:], quats[:-1]) < 0)
    # like the linear velocity: no estimate exactly for the first sample and after each gap > 20 ms
    assert sum(g.state.angular_velocity is None for g in got) == velocity_restarts(got)
    u = np.spacing(got[-1].sample.sender_time_ns * 1e-9)
    checked, aliased, worst = 0, 0, 0.0
    for g, gaps in zip(got, windows(got)):
        if g.state.angular_velocity is None:
            continue
        if gaps.max() * rate_rad_s >= math.pi:
            aliased += 1
            continue
        error = np.linalg.norm(g.state.angular_velocity - rot.apply(omega))
        assert error <= 4 * (u * rate_rad_s + 1e-15) / gaps.min()
        worst, checked = max(worst, error / rate_rad_s), checked + 1
    print(
        f"{rate_rad_s} rad/s over UDP: {checked} estimates, largest error {worst:.1e} x rate, {flips} sign "
        f"flips, {aliased} windows with a gap of more than pi of turn (left out)"
    )
    assert flips > 50 and checked > 50
    assert aliased == 0 or rate_rad_s * 0.02 > math.pi


def test_stall_and_burst_timing():
    faults = Faults(stall_at_s=0.1, stall_for_s=0.3, burst_at_s=0.5, burst_hold_s=0.1)
    s, got, c = run_stream(line((0.2, 0.0, 0.0), (0.0, 0.0, 0.1)), rate_hz=1000, duration_s=0.7, faults=faults)
    assert c["accepted"] + c["unchallenged"] == s.sent and c["lost"] == 0  # the sequence goes on across the stall
    sender_gaps = np.diff([g.sample.sender_time_ns * 1e-9 for g in got])
    # The 0.3 s stall: the first sample after it waits for its slot, so the gap is the stall less
    # however late the sample before it was sent; a busy machine's lateness is tolerated up to
    # half the stall. (No upper bound: lateness after the stall only makes the gap longer.)
    assert sender_gaps.max() > 0.15
    # The burst: the samples of [0.5, 0.6) s are held until 0.6 s, so those due in its first 60 ms
    # reach the receiver >= 40 ms after they were taken (the receiver thread reads the same
    # monotonic clock the sender stamps with; a busy machine only makes them later). Sent at once,
    # every sample would be < 1 ms late.
    latency_s = np.array([g.arrival_s - g.sample.sender_time_ns * 1e-9 for g in got])
    assert np.count_nonzero(latency_s > 0.04) >= 40
    # and their echoes say so: each sample's time (its arrival less its bound) is never later than it was taken
    assert all(g.state.t <= g.sample.sender_time_ns * 1e-9 for g in got)
    assert c["late"] >= 40


def test_csv_trace(tmp_path):
    path = tmp_path / "hand.csv"
    path.write_text("timestamp,x,y,z\n10.0,0.0,0.0,0.0\n10.5,0.5,0.0,0.25\n")
    trace = CsvTrace(path)
    assert trace.duration_s == 0.5
    s, got, c = run_stream(trace, rate_hz=1000)
    assert 0 < len(got) == s.sent - c["unchallenged"] <= 501  # fewer if the sender lags: the trace ends at 0.5 s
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
            echo = challenge_of(r)
            for i, q in enumerate([(math.nan, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 1.0)]):
                sock.sendto(encode_datagram(sample(seq=2 + i, t_ns=2_000_000 + i, q=q, echo=echo), key=KEY), r.address)
            sock.sendto(encode_datagram(sample(seq=1, echo=echo), key=KEY), r.address)
            settle(r, 307)
        finally:
            sock.close()
        c = r.counters()
        assert r._thread.is_alive()
        hand = r.latest()["hand"]
    assert c["accepted"] == 1 and c["internal_error"] == 0
    assert (c["not_finite"], c["non_unit_quaternion"]) == (1, 2)  # bad orientations: dropped, never a state
    assert sum(c[k.value] for k in Reason) == 306
    assert hand.angular_velocity is None and np.all(np.isfinite(hand.orientation))  # one sample: no turn yet


def test_arrival_is_the_kernels_receive_time_not_the_read_time():
    """A datagram that waits in the socket keeps its arrival time: the wait counts as latency."""
    r = MocapReceiver(bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], queue_size=None, keys=KEYS)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        before = time.monotonic()
        tx.sendto(encode_datagram(sample(seq=1, echo=challenge_of(r)), key=KEY), r.address)
        after_send = time.monotonic()
        time.sleep(0.05)  # the reader is late
        read = time.monotonic()
        # loopback delivers in a softirq, which a busy machine defers to ksoftirqd (the kernel
        # stamps the datagram before that wait): read once it is in the socket
        assert wait_for(lambda: r.queued_bytes > 0, 10.0, 0.005)
        (got,) = r.receive_pending()
        # The kernel's wall-clock stamp is moved onto the monotonic clock with an offset read in
        # two calls; a preemption between them shifts it by its length, so 20 ms either side
        # (less than half of the 50 ms the reader is late: a read-time stamp still fails).
        assert before - 0.02 <= got.arrival_s <= after_send + 0.02, (before, got.arrival_s, read)
        assert read - got.arrival_s >= 0.045
    finally:
        tx.close()
        r.stop()


def test_an_injected_clock_is_used_as_given():
    r = MocapReceiver(
        bind=("127.0.0.1", 0), allowed_sources=["127.0.0.1"], queue_size=None, clock=lambda: 42.0, keys=KEYS
    )
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(encode_datagram(sample(seq=1, echo=r.challenger.issue(41.999)), key=KEY), r.address)
        assert wait_for(lambda: r.queued_bytes > 0, 10.0, 0.005)  # was 10 ms of sleep: a busy machine's softirq
        (got,) = r.receive_pending()
        assert got.arrival_s == 42.0 and got.state.t == 42.0 - got.delay_s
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
            tx.sendto(encode_datagram(sample(seq=i, t_ns=1000 + i, echo=challenge_of(r)), key=KEY), r.address)
        assert wait_for(lambda: r.queued_bytes >= n * BINARY_SIZE_WITH_VELOCITY, 5.0)
        first = r.receive_pending(max_datagrams=256)
        rest = r.receive_pending()
        assert len(first) == 256 and len(rest) == n - 256 and MAX_PENDING > 4000
    finally:
        tx.close()
        r.stop()
