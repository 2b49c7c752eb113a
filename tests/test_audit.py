"""``audit`` on a real local Dask cluster (2 worker processes): equal to ``replay`` run on each
recording alone, sweeps on the kept geometry, a worker killed mid-audit, a corrupt recording."""

import csv
import dataclasses
import json
import math
import os
import shutil
import signal
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from support import HAND_CELL

from coboguider.cli import main
from coboguider.config import CellConfig, ConfigError
from coboguider.io.traces import TraceError
from coboguider.offline.audit import (
    DEFAULT,
    AuditSettings,
    ParameterSet,
    audit,
    local_client,
    parameter_sets,
    parse_sweep,
    write_outputs,
)
from coboguider.offline.audit.store import key_of
from coboguider.offline.replay import CHUNK, open_inputs, replay
from coboguider.sim import SimConfig, simulate

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "recording"
SETTINGS = AuditSettings(HAND_CELL, chunk_blocks=1)
"""One replay block per geometry task: the simulated recordings span several tasks."""
PSD_VALUES_M = (0.2, 0.3)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """The example recording and two simulated ones (6 s at 500 Hz: 3001 samples, 2 chunks)."""
    root = tmp_path_factory.mktemp("fleet")
    shutil.copytree(EXAMPLE, root / "example")
    for seed in (1, 2):
        simulate(HAND_CELL, SimConfig(duration_s=6.0, seed=seed, shelf_every=1), root / f"sim{seed}")
    return [root / "example", root / "sim1", root / "sim2"]


@pytest.fixture(scope="module")
def client():
    c = local_client(2)
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


def _replay(folder: Path, out: Path, config: CellConfig) -> dict:
    summary = replay(folder / "robot.csv", folder / "bodies.csv", config, out)
    with open(out / "events.csv") as f:
        summary["events"] = list(csv.DictReader(f))
    return summary


@pytest.fixture(scope="module")
def replays(recordings, tmp_path_factory):
    """(recording name, psd_m or None) -> a plain replay's summary and events."""
    out = tmp_path_factory.mktemp("replays")
    result = {}
    for folder in recordings:
        result[folder.name, None] = _replay(folder, out / folder.name, HAND_CELL)
        for psd in PSD_VALUES_M:
            result[folder.name, psd] = _replay(folder, out / f"{folder.name}-{psd}", HAND_CELL.with_safety(psd_m=psd))
    return result


def _metrics(decided) -> dict:
    """Audit metrics in the form of a replay summary's (infinities as JSON null)."""
    return json.loads(
        json.dumps({m: dataclasses.asdict(v) for m, v in decided.metrics.items()}, allow_nan=True).replace(
            "Infinity", "null"
        )
    )


def _events(decided) -> list[dict]:
    """Audit episodes as the rows of a replay's events.csv."""
    rows = []
    for method, episodes in decided.episodes.items():
        rows += [
            {
                "method": method,
                "kind": e.kind,
                "t_start_s": repr(e.t_start_s),
                "t_end_s": repr(e.t_end_s),
                "duration_s": repr(e.t_end_s - e.t_start_s),
                "body": e.body,
                "link": e.link,
                "min_distance_m": "" if math.isnan(e.min_distance_m) else repr(e.min_distance_m),
                "reason": e.reason.text,
                "reason_kind": e.reason.kind,
            }
            for e in episodes
        ]
    return rows


def _assert_equal_to_replays(result, recordings, replays, psd_of=lambda name: None):
    for d in result.decided:
        expected = replays[d.recording, psd_of(d.parameter_set.name)]
        assert _metrics(d) == expected["metrics"], (d.recording, d.parameter_set.name)
        assert _events(d) == expected["events"], (d.recording, d.parameter_set.name)
    assert {d.recording for d in result.decided} >= {f.name for f in recordings}


def test_audit_equals_replay_of_each_recording_for_both_methods(recordings, replays, client, tmp_path):
    result = audit(recordings, tmp_path, SETTINGS, client=client)
    assert not result.failures
    assert [d.recording for d in result.decided] == ["example", "sim1", "sim2"]
    assert [len(result.prepared[n].chunks) for n in ("example", "sim1", "sim2")] == [1, 2, 2]
    _assert_equal_to_replays(result, recordings, replays)
    for name in ("example", "sim1", "sim2"):  # the recordings exercise what is compared
        m = result.of(name).metrics
        assert m["whole_arm"].warn_onsets > 0 and m["whole_arm"].stop_onsets > 0
        assert m["tcp_only"].min_distance_m > m["whole_arm"].min_distance_m
    assert result.of("example").metrics["whole_arm"].psd_breaches > 0
    kept = sorted((tmp_path / "geometry").rglob("geometry-*.parquet"))
    assert len(kept) == 5 and all(key_of(p) == result.prepared[p.parent.name.rsplit("-", 1)[0]].key for p in kept)
    assert not list((tmp_path / "geometry").rglob("grid-*.parquet"))  # removed once their geometry is kept


def test_sweep_on_kept_geometry_equals_replays_with_those_parameters(recordings, replays, client, tmp_path):
    audit(recordings, tmp_path, SETTINGS, client=client)
    sets = parameter_sets(parse_sweep([f"psd_m={PSD_VALUES_M[0]},{PSD_VALUES_M[1]}"]), HAND_CELL)
    assert [p.name for p in sets] == [DEFAULT, "psd_m=0.2", "psd_m=0.3"]
    result = audit(recordings, tmp_path, SETTINGS, sets, client=client)
    assert all(p.reused for p in result.prepared.values())  # nothing read or recomputed: the kept geometry
    assert len(result.decided) == 3 * len(sets)
    changes = {p.name: dict(p.changes) for p in sets}
    _assert_equal_to_replays(result, recordings, replays, lambda name: changes[name].get("psd_m"))
    breaches = [sum(result.of(r.name, p.name).metrics["whole_arm"].psd_breaches for r in recordings) for p in sets]
    assert breaches[1] <= breaches[0] <= breaches[2] and breaches[1] < breaches[2]


def test_changed_input_recomputes_its_geometry(recordings, client, tmp_path):
    folder = tmp_path / "rec"
    shutil.copytree(recordings[0], folder)
    first = audit([folder], tmp_path / "out", SETTINGS, client=client)
    lines = (folder / "bodies.csv").read_text().splitlines(keepends=True)
    last_hand = max(i for i, line in enumerate(lines) if ",hand," in line)
    (folder / "bodies.csv").write_text("".join(lines[:last_hand] + lines[last_hand + 1 :]))  # one hand sample less
    second = audit([folder], tmp_path / "out", SETTINGS, client=client)
    assert not first.prepared["rec"].reused and not second.prepared["rec"].reused
    assert first.prepared["rec"].key != second.prepared["rec"].key
    assert second.prepared["rec"].inputs["hand"]["samples"] == first.prepared["rec"].inputs["hand"]["samples"] - 1
    again = audit([folder], tmp_path / "out", SETTINGS, client=client)
    assert again.prepared["rec"].reused


def test_corrupt_recording_reported_by_name_with_the_readers_message(recordings, replays, client, tmp_path):
    bad = tmp_path / "truncated"
    shutil.copytree(recordings[0], bad)
    rows = (bad / "robot.csv").read_text().splitlines(keepends=True)
    (bad / "robot.csv").write_text("".join(rows[:400]) + "3.2,0.1,abc\n" + "".join(rows[400:]))
    with pytest.raises(TraceError) as reader:
        open_inputs(bad / "robot.csv", bad / "bodies.csv")
    result = audit([recordings[1], bad, recordings[2]], tmp_path / "out", SETTINGS, client=client)
    assert [(f.recording, f.error) for f in result.failures] == [("truncated", str(reader.value))]
    assert "robot.csv:401" in result.failures[0].error
    assert [d.recording for d in result.decided] == ["sim1", "sim2"]
    _assert_equal_to_replays(result, recordings[1:], replays)
    written = write_outputs(result, tmp_path / "out", 0.25)
    with open(written["failures.csv"]) as f:
        assert list(csv.DictReader(f)) == [{"recording": "truncated", "error": str(reader.value)}]
    assert "truncated" in written["report.html"].read_text()


def test_outputs_table_events_and_report(recordings, replays, client, tmp_path):
    sets = [ParameterSet(DEFAULT), ParameterSet("psd_m=0.3", (("psd_m", 0.3),))]
    result = audit(recordings, tmp_path, SETTINGS, sets, client=client)
    written = write_outputs(result, tmp_path, 0.25)
    table = pq.read_table(written["audit.parquet"]).to_pylist()
    assert len(table) == 3 * 2 * 2  # recordings x methods x parameter sets
    with open(written["audit.csv"]) as f:
        assert len(list(csv.DictReader(f))) == len(table)
    for row in table:
        expected = replays[row["recording"], row["psd_m"]]["metrics"][row["method"]]
        assert row["min_distance_m"] == expected["min_distance_m"]
        assert row[f"min_distance_{row['min_distance_link']}_m"] == row["min_distance_m"]
        assert (row["psd_breaches"], row["time_warn_s"]) == (expected["psd_breaches"], expected["time_warn_s"])
    events = pq.read_table(written["events.parquet"]).to_pylist()
    sim1 = [e for e in events if e["recording"] == "sim1" and e["parameter_set"] == DEFAULT]
    assert [e["kind"] for e in sim1] == [e["kind"] for e in replays["sim1", None]["events"]]
    page = written["report.html"].read_text()
    for png in ("closest_approach.png", "whole_arm_vs_tcp.png", "sweep_tradeoff.png"):
        assert f"src='{png}'" in page and (tmp_path / png).read_bytes().startswith(b"\x89PNG")
    closest = min((r for r in table if r["method"] == "whole_arm"), key=lambda r: r["min_distance_m"])
    assert page.index(closest["recording"]) < page.index("Whole arm vs TCP only")


def test_cli_audit_on_a_running_scheduler(recordings, client, tmp_path, capsys):
    code = main(
        [
            "audit",
            str(recordings[0].parent / "sim*"),
            "--out",
            str(tmp_path),
            "--quiet",
            "--scheduler",
            client.scheduler.address,
            "--sweep",
            "release_hold_s=0.1,0.5",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "2 recordings, 3 parameter set(s)" in out and "sim1" in out and "sim2" in out
    assert len(pq.read_table(tmp_path / "audit.parquet")) == 2 * 2 * 3
    assert client.status == "running"  # the cluster given by address is left running


def test_sweep_rejects_parameters_the_geometry_depends_on():
    with pytest.raises(ConfigError, match="k_r"):
        parse_sweep(["k_r=0.5,1"])
    with pytest.raises(ConfigError, match="stale_limit_s"):
        parse_sweep(["stale_limit_s=0.1"])
    with pytest.raises(ConfigError, match="d_hmax_m"):  # d_hmax below the PSD
        parameter_sets(parse_sweep(["d_hmax_m=0.1"]), HAND_CELL)
    sets = parameter_sets(parse_sweep(["iso.robot_stopping_time_s=0.2,0.3", "psd_mode=iso"]), HAND_CELL)
    assert sets[1].apply(HAND_CELL).safety.iso.robot_stopping_time_s == 0.2
    with pytest.raises(ConfigError, match="no warning band"):  # 0.4 s at the 1.5 m/s limit: S_p 1.45 m > d_hmax
        parameter_sets(parse_sweep(["iso.robot_stopping_time_s=0.4", "psd_mode=iso"]), HAND_CELL)


def test_worker_killed_mid_audit_still_completes_with_the_same_results(recordings, replays, client, tmp_path):
    """Runs last: the nanny restarts the killed worker, the cluster is whole again afterwards."""
    killed = []

    def kill_a_busy_worker(chunks_done: int) -> None:
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        pids = client.run(os.getpid, workers=busy[:1])
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    result = audit(recordings, tmp_path, SETTINGS, client=client, on_chunk=kill_a_busy_worker)
    assert killed and not result.failures
    assert len(result.decided) == 3
    _assert_equal_to_replays(result, recordings, replays)
    assert sum(len(p.chunks) for p in result.prepared.values()) == 5
    assert all(n <= CHUNK for p in result.prepared.values() for n in p.chunks)
