"""A non-editable install works outside the checkout, and on a machine without a C++ compiler.

The wheel is built offline (``--no-build-isolation``: the test environment's setuptools) from a
copy of this checkout without what git ignores (a core built in place would travel in the wheel),
with no C++ compiler to be found (``CC`` and ``CXX`` name none), as the README says the install may
be: the compiled core's build fails, says so, and the install goes on. The wheel is
unpacked into a temporary ``--target``; every command then runs from another directory with that
copy first on ``sys.path``, so a default that is looked up next to the checkout (``../models``) is
missing, and the command fails; the shipped models travel as package data, and the copy runs the
Python path and says why.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from coboguider.experiments.reaction_time.protocol import RETRIED, Protocol

ROOT = Path(__file__).resolve().parents[1]
COMMAND_S = 300.0
"""Deadline per command (s): a hang, not a slow machine, breaks it."""


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """(working directory outside the checkout, environment whose ``coboguider`` is the installed copy)."""
    base = tmp_path_factory.mktemp("install")
    wheels, site, work, source = base / "wheels", base / "site", base / "work", base / "source"
    work.mkdir()
    ignored = (".git", ".venv", "build", "*.egg-info", "__pycache__", "*.so", ".hypothesis", ".*_cache", "out")
    shutil.copytree(ROOT, source, symlinks=True, ignore=shutil.ignore_patterns(*ignored, "recordings", "mutants"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    no_compiler = {**os.environ, "CC": str(base / "no-cc"), "CXX": str(base / "no-c++")}
    build = subprocess.run(
        [*pip, "-v", "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(source)],
        cwd=base,
        timeout=COMMAND_S,
        env=no_compiler,
        text=True,
        capture_output=True,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    assert 'building extension "coboguider.kinematics.pair_core" failed' in build.stdout + build.stderr
    (wheel,) = wheels.glob("coboguider-*.whl")
    subprocess.run(
        [*pip, "-q", "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)],
        check=True,
        cwd=base,
        timeout=COMMAND_S,
    )
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    return work, env


def run(installed: tuple[Path, dict[str, str]], *args: str) -> subprocess.CompletedProcess[str]:
    work, env = installed
    script = Path(env["PYTHONPATH"]) / "bin" / "coboguider"  # the console script pip wrote
    return subprocess.run(
        [sys.executable, str(script), *args], cwd=work, env=env, text=True, capture_output=True, timeout=COMMAND_S
    )


def test_the_installed_copy_is_the_one_imported_and_has_its_models(installed: tuple[Path, dict[str, str]]) -> None:
    work, env = installed
    probe = (
        "import json, coboguider, coboguider.config as c, coboguider.experiments.reaction_time as r; "
        "from coboguider.kinematics.compiled import core_path_line; "
        "print(json.dumps([coboguider.__file__, str(c.DEFAULT_CONFIG_PATH), str(r.DEFAULT_CONFIG), core_path_line()]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=work, env=env, text=True, capture_output=True, check=True, timeout=COMMAND_S
    ).stdout
    *paths, path_line = json.loads(out)
    package, cell, reaction = (Path(p) for p in paths)
    assert path_line.startswith("pair geometry and decision: python path (the compiled core is not built"), path_line
    site = Path(env["PYTHONPATH"])
    assert package.is_relative_to(site), package
    for shipped in (cell, reaction):
        assert shipped.is_relative_to(site) and shipped.is_file(), shipped
        assert shipped.read_bytes() == (ROOT / "models" / shipped.name).read_bytes()


def test_demo_reaction_time_and_replay_run_from_the_installed_copy(installed: tuple[Path, dict[str, str]]) -> None:
    work, _ = installed
    demo = run(installed, "demo", "--duration", "5")
    assert demo.returncode == 0, demo.stderr[-3000:]
    trials = run(
        installed, "reaction-time", "--participant", "P1", "--trials", "2", "--demo", "--out", str(work / "rt")
    )
    assert trials.returncode == 0, trials.stderr[-3000:]
    with (work / "rt" / "trials.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    # Two trials completed. A trial the cell spoilt (a stale input on a busy machine: input_fault)
    # is done again under the next number, up to the protocol's retries (once in CI: 4 rows).
    outcomes = [row["outcome"] for row in rows]
    assert [row["trial"] for row in rows] == [str(i) for i in range(1, len(rows) + 1)], outcomes
    assert sum(outcome not in RETRIED for outcome in outcomes) == 2, outcomes
    assert len(rows) <= 2 + Protocol().retries, outcomes
    replay = run(
        installed,
        "replay",
        str(ROOT / "examples" / "recording" / "robot.csv"),
        "--body",
        str(ROOT / "examples" / "recording" / "bodies.csv"),
        "--out",
        str(work / "replay"),
    )
    assert replay.returncode == 0, replay.stderr[-3000:]
    assert json.loads((work / "replay" / "summary.json").read_text())["metrics"]["whole_arm"]["samples"] > 0
