"""A simulated shift under three ways of protecting the worker, same seed: the comparison table.

The part-supply cycle of :mod:`coboguider.sim` in one of the scenarios of
:mod:`coboguider.sim.scenarios` (``shift``: the worker reaching in, with impatient reaches and
the overhead shelf next to the elbow path; ``pass-by``: a hand at a bench beside the robot's
path; ``approach``: a still hand the wrist comes down towards), run under

- ``tcp_only_stop``: the paper's TCP-only monitor, STOP on a PSD breach;
- ``whole_arm_stop``: the whole-arm monitor, STOP on a PSD breach;
- ``whole_arm_speed_scaling``: the whole-arm monitor with ISO speed and separation monitoring
  (``robot.separation_scaling``: the speed slider keeps ``S_p <= d`` for every pair with the
  separation predicted as far ahead as the slider takes to be in force, STOP where the monitor
  finds ``d < S_p`` or the separation now allows less than ``robot.slider_stop_below``).

Every mode uses ``psd_mode = "iso"`` (the PSD is ISO/TS 15066's ``S_p`` of each pair's speeds),
with the hand's *measured* approach speed: the mocap measures it, so ISO 13855's constant ``K``
(``human_speed_m_s``, 2.0 m/s) is not imposed as a floor here; with it, ``S_p`` is at least
0.75 m even with the robot at rest, and a worker at the bench would stop the cell for good.
Each run is judged by a whole-arm monitor with the same parameters: a *PSD breach* is the hand
inside one of its PSDs while no stop is in force (the robot braking for a stop is what the PSD's
``S_s`` allows for). The simulated robot brakes over ``T_s`` and ramps its speed within the
controller's limits (:mod:`coboguider.sim.playback`), for a stop and for the slider alike.

Run::

    python -m coboguider.sim.shift [--scenario shift|pass-by|approach|all] [--duration 300] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import statistics
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from coboguider.config import CellConfig, load_config
from coboguider.sim.program import RobotProgram
from coboguider.sim.scenarios import SCENARIOS
from coboguider.sim.simulate import SimConfig, SimResult, simulate

MODES = ("tcp_only_stop", "whole_arm_stop", "whole_arm_speed_scaling")

HAND_ACCEL_M_S2 = 5.0
"""The bound on the hand's acceleration the shift's HPF uses (``[safety] hand_accel_m_s2``), m/s^2:
so that a WARN leads its STOP by the worker's reaction time once a reach has started."""
HAND_START_ACCEL_M_S2 = 1.0
"""The same bound for a hand at rest (``[safety] hand_start_accel_m_s2``), m/s^2: a resting hand's HPF
is 0.2 m wider, so a WARN leads by ``t_r`` the shift's STOPs that follow a reach's start by less
than ``t_r`` (docs/ssm.md: why not the reaches' own ~7 m/s^2, and what it costs)."""
ROBOT_ACCEL_M_S2 = 5.0
"""The bound on a link's measured acceleration towards the hand the shift's HPF takes (``[safety]
robot_accel_m_s2``), m/s^2: so that a WARN leads by ``t_r`` the STOPs of a link speeding up towards
the hand (the robot resuming after a stop, a move starting), which ``V_a t_r`` alone warns of late."""


def shift_config(base: CellConfig, mode: str) -> CellConfig:
    """The configuration of one mode (:data:`MODES`): ISO PSDs from measured speeds, and the
    mode's monitor (TCP-only or whole arm) and reaction (stop or speed scaling)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r} (one of {', '.join(MODES)})")
    iso = dataclasses.replace(base.safety.iso, human_speed_m_s=0.0, human_speed_far_m_s=0.0)
    cfg = base.with_safety(
        psd_mode="iso",
        iso=iso,
        hand_accel_m_s2=max(base.safety.hand_accel_m_s2, HAND_ACCEL_M_S2),
        hand_start_accel_m_s2=max(base.safety.hand_start_accel_m_s2, HAND_START_ACCEL_M_S2),
        robot_accel_m_s2=max(base.safety.robot_accel_m_s2, ROBOT_ACCEL_M_S2),
    )
    return cfg.with_robot(tcp_only=mode == "tcp_only_stop", separation_scaling=mode == "whole_arm_speed_scaling")


@dataclass(frozen=True)
class ShiftRow:
    """One mode's shift. Times in s, distances in m.

    Attributes:
        mode: the mode (:data:`MODES`).
        psd_breaches: times the hand was inside a whole-arm PSD with no stop in force.
        breach_s: time it was so.
        min_distance_m: smallest whole-arm distance hand <-> robot.
        cycle_time_s: simulated time per robot cycle (the shift over the cycles the program did).
        speed_kept: the share of the unmonitored program's progress (1: never slowed or stopped).
        time_stopped_s: time the robot stood at rest for a stop (braking not included).
        slowed_s: time the robot ran with a speed slider below 1 and no stop in force.
        warn_leads_s: for each proximity STOP onset (by its reason's kind), how long WARN had been in
            force before it (0: none).
        warn_share: the share of the shift the level was WARN (the warning's cost), 1.
    """

    mode: str
    psd_breaches: int
    breach_s: float
    min_distance_m: float
    cycle_time_s: float
    speed_kept: float
    time_stopped_s: float
    slowed_s: float = 0.0
    warn_leads_s: tuple[float, ...] = ()
    warn_share: float = 0.0

    @property
    def warn_lead_median_s(self) -> float:
        """Median WARN lead before a STOP onset, s (NaN without a STOP)."""
        return statistics.median(self.warn_leads_s) if self.warn_leads_s else float("nan")

    @property
    def warn_lead_min_s(self) -> float:
        """Shortest WARN lead before a STOP onset, s (NaN without a STOP)."""
        return min(self.warn_leads_s) if self.warn_leads_s else float("nan")

    @staticmethod
    def of(mode: str, result: SimResult, duration_s: float, period_s: float, min_distance_m: float) -> ShiftRow:
        cycles = result.program_time_s / period_s
        return ShiftRow(
            mode,
            result.psd_breaches,
            result.breach_s,
            min_distance_m,
            duration_s / cycles if cycles > 0 else float("inf"),
            result.program_time_s / duration_s,
            result.time_stopped_s,
            result.slowed_s,
            result.warn_leads_s,
            result.warn_s / duration_s,
        )


def run_shift(base: CellConfig, sim: SimConfig, out_dir: str | Path, modes: Sequence[str] = MODES) -> list[ShiftRow]:
    """Simulate the shift under each mode (recordings in ``out_dir/<mode>``) and judge it."""
    judge = shift_config(base, "whole_arm_stop")
    period_s = RobotProgram(model=base.robot.model).period_s
    rows = []
    for mode in modes:
        result = simulate(shift_config(base, mode), sim, Path(out_dir) / mode, judge=judge)
        rows.append(ShiftRow.of(mode, result, sim.duration_s, period_s, result.judge_min_distance_m))
    return rows


def format_table(rows: Sequence[ShiftRow]) -> str:
    """The rows as a Markdown table (WARN lead: median / minimum over the STOP onsets, and their count)."""
    lines = [
        "| mode | PSD breaches | inside a PSD, no stop | min distance | cycle time | speed kept | time stopped "
        "| slowed, no stop | WARN lead before STOP | time in WARN |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r.mode} | {r.psd_breaches} | {r.breach_s:.2f} s | {r.min_distance_m:.3f} m | {r.cycle_time_s:.2f} s "
        f"| {100 * r.speed_kept:.0f} % | {r.time_stopped_s:.1f} s | {r.slowed_s:.1f} s | {_leads(r)} "
        f"| {100 * r.warn_share:.0f} % |"
        for r in rows
    ]
    return "\n".join(lines)


def _leads(row: ShiftRow) -> str:
    if not row.warn_leads_s:
        return "no STOP"
    return f"{1000 * row.warn_lead_median_s:.0f} / {1000 * row.warn_lead_min_s:.0f} ms ({len(row.warn_leads_s)})"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coboguider.sim.shift", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", choices=(*SCENARIOS, "all"), default="shift", help="where the hand is")
    parser.add_argument("--duration", type=float, default=300.0, help="simulated shift, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", help="cell configuration TOML (default: the embedded defaults)")
    parser.add_argument("--out", help="folder for the recordings, one per scenario and mode (default: a temporary one)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(name)s %(levelname)s %(message)s")
    config = load_config(args.config)
    scenarios = SCENARIOS if args.scenario == "all" else (args.scenario,)
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in scenarios:
            sim = SimConfig(duration_s=args.duration, seed=args.seed, scenario=scenario)
            rows = run_shift(config, sim, Path(args.out or tmp) / scenario)
            print(f"scenario {scenario}, simulated for {args.duration:g} s, seed {args.seed}:\n")
            print(format_table(rows) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
