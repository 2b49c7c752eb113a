"""Crash safety, listening sockets and a short soak.

A live emulated cell runs in a subprocess (the monitor process); the test lists the sockets
of that process and of its children, then SIGKILLs it mid-run and checks that

- the recording reads back (``coboguider replay --skip-bad-rows``: at most one torn last
  line) up to the last flushed block, with a loss within the writers' bound (a block of
  256 rows or 0.5 s, whichever comes first; see ``docs/faults.md``);
- no process is left behind: the UR controller emulator (SIGTERM on its parent's death) and
  the robot link child (its pipe to the parent closes) are gone.

The short soak (20 s) checks that no recorded sample is lost and memory stays flat.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coboguider.config import CellConfig, load_config
from coboguider.io.mocap import Reason
from coboguider.io.traces import read_body_traces, read_robot_trace
from coboguider.tools.demo import MOCAP_RATE_HZ as DEMO_MOCAP_HZ
from coboguider.tools.soak import MOCAP_RATE_HZ as MOCAP_HZ
from coboguider.tools.soak import run_soak

HOST = "127.0.0.84"
SOAK_HOST = "127.0.0.85"
REPO = Path(__file__).resolve().parent.parent
BLOCK_ROWS, FLUSH_INTERVAL_S = 256, 0.5  # the recorder's block writers (coboguider.io.traces)
ROBOT_HZ = 500.0
MARGIN_S = 2.0
"""Allowance on the writers' loss bound (a block of 256 rows or 0.5 s): on a busy machine the
writer's flush comes late by tens to hundreds of milliseconds, and at load 10-15 on 2 cores a
writer thread can wait a second for its turn (the project's BLOCK_S, docs/testing.md). It still
catches the failures the bound is for: a writer that keeps rows until close, or for seconds, loses
the whole run before the kill (RUN_BEFORE_KILL_S and more, over 3.3 s; the bound is at most 2.5 s)."""
RUN_BEFORE_KILL_S = 3.0

CHILD = """
import sys
from coboguider.tools.demo import EmulatedCell, demo_config
from coboguider.emulators.mocap_sender import circle

folder, host = sys.argv[1], sys.argv[2]
with EmulatedCell(folder, demo_config(host), motion=circle((-0.7, -0.1, 0.4), 0.35, 0.2)) as emulated:
    print("ready", flush=True)
    emulated.cell.run(60.0)
"""


def descendants(pid: int) -> list[int]:
    """All live descendants of ``pid`` (from /proc/*/stat parent pids)."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            parents.setdefault(ppid, []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def inet_sockets(pid: int) -> list[tuple[str, str, str]]:
    """(protocol, local address, state) of every TCP/UDP socket ``pid`` holds (IPv4 and IPv6)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            cells = line.split()
            if cells[9] in inodes:
                found.append((proto, decode_address(cells[1]), cells[3]))
    return found


def decode_address(hex_address: str) -> str:
    """``0100007F:1F90`` -> ``127.0.0.1:8080`` (IPv6: the 16 bytes as 4 host-order words)."""
    host, port = hex_address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        text = ".".join(str(b) for b in raw[::-1])
    else:
        words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
        import ipaddress

        ip = ipaddress.IPv6Address(words)
        text = str(ip.ipv4_mapped) if ip.ipv4_mapped else str(ip)
    return f"{text}:{int(port, 16)}"


def is_loopback(address: str) -> bool:
    host = address.rsplit(":", 1)[0]
    return host.startswith("127.") or host == "::1"


@pytest.fixture(scope="module")
def killed_cell(tmp_path_factory):
    """A live cell in a subprocess, inspected while it runs, then SIGKILLed."""
    folder = tmp_path_factory.mktemp("crash") / "rec"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(folder), HOST],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)
        assert ready and proc.stdout.readline().strip() == "ready", "the cell did not start"
        children = descendants(proc.pid)
        names = {pid: Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120].decode() for pid in children}
        sockets = {pid: inet_sockets(pid) for pid in [proc.pid] + children}
        time.sleep(RUN_BEFORE_KILL_S)
        deadline = time.monotonic() + 60.0  # a loaded machine: wait until a robot block is on disk
        while time.monotonic() < deadline and (folder / "robot.csv").read_bytes().count(b"\n") < 2:
            time.sleep(0.05)
        time.sleep(0.3)
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5.0)
        deadline = time.monotonic() + 30.0  # a poll: the children end as soon as they are scheduled
        while time.monotonic() < deadline and any(alive(pid) for pid in children):
            time.sleep(0.05)
        left = [pid for pid in children if alive(pid)]
        yield {
            "folder": folder,
            "t_kill": t_kill,
            "children": children,
            "names": names,
            "left": left,
            "sockets": sockets,
            "pid": proc.pid,
        }
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in descendants(proc.pid) if proc.poll() is None else []:
            os.kill(pid, signal.SIGKILL)


def test_every_socket_of_the_live_cell_is_on_loopback(killed_cell):
    sockets = killed_cell["sockets"]
    flat = [(pid, *s) for pid, found in sockets.items() for s in found]
    names = killed_cell["names"]
    for pid, proto, address, state in flat:
        print(f"  pid {pid} {proto:4s} {address:22s} state {state}  {names.get(pid, 'monitor')[:60]}")
    assert all(is_loopback(address) for _, _, address, _ in flat), flat
    monitor = {(proto, address) for proto, address, _ in sockets[killed_cell["pid"]]}
    assert any(proto == "udp" and address.startswith(HOST + ":") for proto, address in monitor)  # mocap receiver
    listening = {address for _, proto, address, state in flat if proto.startswith("tcp") and state == "0A"}
    assert {f"{HOST}:{port}" for port in (29999, 30003, 30004)} <= listening  # the UR emulator's ports
    assert len(killed_cell["children"]) >= 2  # the robot link child and the UR emulator were looked at


def test_defaults_listen_on_loopback_only():
    for config in (CellConfig(), load_config()):
        assert config.mocap.bind_host == "127.0.0.1"
        assert config.robot.host == "127.0.0.1"
        assert all(source.startswith("127.") for source in config.mocap.allowed_sources)


def test_kill_9_leaves_no_process_behind(killed_cell):
    assert killed_cell["left"] == [], f"still running after the monitor was killed: {killed_cell['left']}"


def test_kill_9_leaves_a_recording_that_replays_up_to_the_last_block(killed_cell, tmp_path):
    folder, t_kill = killed_cell["folder"], killed_cell["t_kill"]
    robot = read_robot_trace(folder / "robot.csv", skip_bad_rows=True)
    hand = read_body_traces(folder / "bodies.csv", skip_bad_rows=True)["hand"]
    assert set(robot.skipped) <= {"unterminated_row"} and set(hand.skipped) <= {"unterminated_row"}
    assert sum(robot.skipped.values()) <= 1 and sum(hand.skipped.values()) <= 1  # at most the torn last line
    bounds = {
        "robot": min(BLOCK_ROWS / ROBOT_HZ, FLUSH_INTERVAL_S + 1 / ROBOT_HZ),
        "hand": min(BLOCK_ROWS / DEMO_MOCAP_HZ, FLUSH_INTERVAL_S + 1 / DEMO_MOCAP_HZ),
    }  # the demo's cell
    for name, trace, rate in (("robot", robot, ROBOT_HZ), ("hand", hand, DEMO_MOCAP_HZ)):
        lost_s = t_kill - trace.t[-1]
        print(
            f"  {name}: {len(trace.t)} rows readable, last {lost_s * 1e3:.0f} ms before the kill "
            f"(~{lost_s * rate:.0f} samples; bound {bounds[name] * 1e3:.0f} ms + {MARGIN_S * 1e3:.0f} ms)"
        )
        assert len(trace.t) >= 100
        assert 0 <= lost_s <= bounds[name] + MARGIN_S
    assessment = (folder / "assessment.csv").read_bytes()
    last_t = float(assessment.rsplit(b"\n", 2)[-2].split(b",", 1)[0])
    print(f"  assessment: last complete row {(t_kill - last_t) * 1e3:.0f} ms before the kill")
    assert t_kill - last_t <= FLUSH_INTERVAL_S + MARGIN_S
    out = tmp_path / "replay"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "coboguider.cli",
            "replay",
            str(folder / "robot.csv"),
            "--body",
            f"hand={folder / 'bodies.csv'}",
            "--out",
            str(out),
            "--skip-bad-rows",
            "--quiet",
            "--no-plot",
        ],
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows = (out / "assessment.csv").read_text().count("\n") - 1
    assert rows >= 0.9 * len(robot.t)  # the replay assessed the whole readable trace


def test_short_soak_loses_nothing_and_memory_stays_flat(tmp_path):
    result = run_soak(minutes=20.0 / 60.0, out_dir=tmp_path / "rec", host=SOAK_HOST, report_s=5.0, progress=None)
    for w in result.windows:
        print(
            f"  {w.t_s:5.1f} s RSS {w.rss_mib:6.1f} MiB, loop p99 {w.loop_p99_us:.0f} µs, "
            f"driver origin p99 {w.origin_p99_us:.0f} µs"
        )
    print(f"  mocap {result.mocap}\n  robot {result.robot}")
    # Every mocap datagram and every robot sample the link received is in the recording (the
    # loop takes every unread sample from the link, however late it is).
    assert all(v == 0 for v in result.lost.values()), result.lost
    assert result.recorder_dropped == 0
    # signed by default (a throw-away key), and not one datagram rejected but the bridge's first
    # ones, sent before the receiver knew it to challenge it
    assert result.mocap["authentication"] == "signed datagrams only (key ids 1, cell 1), challenged"
    rejected = {k for k in result.mocap["rejected"] if k in {r.value for r in Reason} | {"conflicting"}}
    assert rejected <= {"unchallenged"} and result.mocap["unchallenged"] < 100, result.mocap
    # What the emulators produced, not what the clock promised (a loaded machine sends less):
    # both streams kept coming in every report window, and all of it is in the recording.
    run_s = result.windows[-1].t_s
    print(
        f"  produced: mocap {result.mocap['sent'] / run_s:.0f} Hz (nominal {MOCAP_HZ:.0f}), "
        f"robot {result.robot['rows'] / run_s:.0f} Hz (nominal {ROBOT_HZ:.0f})"
    )
    assert result.windows and all(w.body_samples > 0 and w.robot_samples > 0 for w in result.windows)
    parts = len(CellConfig().bodies)  # the default tracker carries the hand and the forearm: a row each
    assert result.mocap["rows"] == result.mocap["parts"] == parts * result.mocap["accepted"] > 0
    assert result.mocap["accepted"] + result.mocap["unchallenged"] == result.mocap["sent"]
    assert result.robot["rows"] == result.robot["link"] > 0
    assert result.rss_growth_mib < 10.0
    # A loop stuck for a second in over 1 % of its steps (a blocking write or a lock held across
    # I/O) is a real block; a busy machine delays steps by milliseconds. Latency numbers are
    # measured by `coboguider bench --soak`.
    assert all(w.loop_p99_us < 1_000_000 for w in result.windows)
