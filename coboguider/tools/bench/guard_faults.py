"""``coboguider bench --guard``: for each fault of the monitor (:data:`~.guard_cell.FAULTS`), the
time from the fault to the robot leaving normal running, on the emulated controller running the
cell's program with the shipped configuration (:mod:`.guard_cell`).

Two cells in the same run: *guarded* (the shipped heartbeat guard in the cell's program and a
watchdog relay on the heartbeat output) and the *baseline* (the cell as it was before the
heartbeat: neither). A trial watches the robot for :data:`WATCH_S` after the fault; one in which
it does not leave normal running counts as "kept running". Times from the controller's own log
(:meth:`~.guard_cell.ControllerSide.left_normal_after`), median and p99 over the trials: when it
left normal running (safety mode or program state: what the guard's timeout bounds) and when it
was at rest (later by the braking: UR's stopping time, :mod:`coboguider.core.stopping`).

Each fault gets the requested number of *timed* trials: a trial spoiled before the fault (a busy
machine gave a fail-safe STOP of the monitor's own just before it, so there was no normal running
to leave; or the monitor never got the robot running) is repeated, up to :data:`MAX_ATTEMPTS_PER_TRIAL`
attempts per requested trial, and the table says how many were repeated and why.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
from pathlib import Path

import numpy as np

from coboguider.tools.bench.guard_cell import ALREADY_STOPPED, FAULTS, Trial, guard_cell, run_trial

WATCH_S = 3.0
"""How long a trial watches the robot after the fault, s."""
MAX_ATTEMPTS_PER_TRIAL = 3
"""A fault's attempts stop at this many per requested trial (a cell that never runs normally
must not loop forever): the table then shows fewer timed trials than requested."""


@dataclasses.dataclass
class FaultTrials:
    """A fault's timed trials and the attempts repeated: spoiled by a stop of the monitor's own
    before the fault, or by a monitor that never got the robot running."""

    timed: list[Trial] = dataclasses.field(default_factory=list)
    stopped_before: int = 0
    never_running: int = 0

    def repeated(self) -> str:
        """Why trials were repeated, or ""."""
        why = [f"{self.stopped_before} stopped before the fault"] if self.stopped_before else []
        why += [f"{self.never_running} never running"] if self.never_running else []
        return f" (+{self.stopped_before + self.never_running} repeated: {', '.join(why)})" if why else ""


def _median_p99_ms(values: list[float]) -> str:
    ms = np.asarray(values) * 1e3
    return f"{np.median(ms):.0f} / {np.percentile(ms, 99):.0f} ms"


def _summary(f: FaultTrials) -> str:
    """``stopped/timed, left normal median / p99 ms`` (+ ``at rest ...``) and the repeats."""
    times = [t.left_s for t in f.timed if t.left_s is not None]
    stopped = f"{len(times)}/{len(f.timed)} stopped"
    if not times:
        return f"{stopped}: kept running for {WATCH_S:g} s{f.repeated()}"
    rest = [t.rest_s for t in f.timed if t.rest_s is not None]
    at_rest = f", at rest {_median_p99_ms(rest)}" if rest else ""
    return f"{stopped}, left normal {_median_p99_ms(times)}{at_rest}{f.repeated()}"


def fault_trials(fault: str, n: int, attempt) -> FaultTrials:
    """``n`` timed trials of ``fault``, ``attempt(i)`` giving each attempt's :class:`Trial` (or
    raising RuntimeError when the monitor never got the robot running); spoiled attempts are
    repeated, up to :data:`MAX_ATTEMPTS_PER_TRIAL` ``* n`` attempts in all."""
    f = FaultTrials()
    for i in range(MAX_ATTEMPTS_PER_TRIAL * n):
        if len(f.timed) == n:
            break
        try:
            trial = attempt(i)
        except RuntimeError as exc:  # the robot never ran under that monitor: no trial
            print(f"{fault} attempt {i}: {exc}", file=sys.stderr)
            f.never_running += 1
            continue
        if trial.how == ALREADY_STOPPED:
            f.stopped_before += 1
        else:
            f.timed.append(trial)
    return f


def run_guard_bench(trials: int = 20, baseline_trials: int = 3, folder: Path | None = None) -> str:
    """The table: per fault, the guarded cell's timed trials (stopped, median / p99 ms to leaving
    normal running and to rest, the repeats) and the baseline's."""
    folder = folder or Path(tempfile.mkdtemp(prefix="coboguider-guard-"))
    results: dict[bool, dict[str, FaultTrials]] = {}
    for guard, n in ((True, trials), (False, baseline_trials)):
        with guard_cell(folder, guard) as (side, cell):
            results[guard] = {
                fault: fault_trials(
                    fault, n, lambda i, fault=fault: run_trial(fault, side, cell, side.folder / f"{fault}-{i}", WATCH_S)
                )
                for fault in FAULTS
            }
    lines = [
        "fault -> robot leaves normal running (safety mode / program state), then at rest "
        "(emulated controller, shipped configuration; median / p99)",
        f"{'fault':<20} {'guard + watchdog relay':<64} baseline (neither)",
    ]
    for fault in FAULTS:
        lines.append(f"{fault:<20} {_summary(results[True][fault]):<64} {_summary(results[False][fault])}")
    how = sorted({t.how for f in results[True].values() for t in f.timed if t.how})
    lines.append("how (guarded): " + "; ".join(h.split(" WARNING ")[-1] for h in how))
    lines.append(f"logs: {folder}")
    return "\n".join(lines)
