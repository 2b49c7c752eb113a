"""Write the small example recording ``examples/recording/`` from the simulated cell.

12 s of the gearbox cell (seed 0, haptic feedback, robot and hand at 125 Hz): the first
cycle's shelf reach next to the elbow (warned by the whole-arm monitor, the worker
withdraws), the robot's delivery and the worker taking the part. Files: ``robot.csv``
(ur_rtde recorder layout), ``bodies.csv`` (parts ``hand`` and ``forearm``, the default worker)
and ``truth.json`` (events, reaction delays, every simulation parameter). Regenerating gives byte-identical files.

Run from the repository root::

    python examples/make_example_recording.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from coboguider.config import CellConfig  # noqa: E402
from coboguider.sim import SimConfig, simulate  # noqa: E402

OUT = ROOT / "examples" / "recording"
SIM = SimConfig(duration_s=12.0, robot_rate_hz=125.0, mocap_rate_hz=125.0, seed=0, feedback="haptic")


def main() -> int:
    for name in ("robot.csv", "bodies.csv", "truth.json"):
        (OUT / name).unlink(missing_ok=True)  # a recording is never overwritten: remove the old one
    result = simulate(CellConfig(), SIM, OUT)
    for path in (result.robot_csv, result.bodies_csv, result.truth_json):
        print(f"{path.relative_to(ROOT)}: {path.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
