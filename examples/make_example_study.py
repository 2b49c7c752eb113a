"""Write the small example study ``examples/study/`` from the simulated cell, and analyse it.

5 participants x 2 conditions (V: visual feedback, VH: visual + haptic), 10 s each, robot
and hand at 125 Hz, seed 0 (:func:`coboguider.experiments.study.generate_study`). Each recording folder
``P<i>_<V|VH>/`` holds ``robot.csv``, ``bodies.csv``, ``truth.json``, ``session.json`` and the
replay's ``summary.json`` and ``events.csv``; the per-sample ``assessment.csv`` (~0.5 MB each)
is not shipped: ``coboguider replay`` regenerates it. The analysis (``results.csv``,
``statistics.json``, ``report.txt``, figures) is in ``examples/study/analysis/``.
Regenerating gives the same files.

Run from the repository root::

    python examples/make_example_study.py
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from coboguider.config import CellConfig  # noqa: E402
from coboguider.experiments.study import analyze, format_report, generate_study, write_outputs  # noqa: E402

OUT = ROOT / "examples" / "study"
PARTICIPANTS, SEED, DURATION_S, RATE_HZ = 5, 0, 10.0, 125.0


def main() -> int:
    shutil.rmtree(OUT, ignore_errors=True)  # recordings are never overwritten: remove the old study
    config = CellConfig()
    recordings = generate_study(OUT, PARTICIPANTS, SEED, DURATION_S, rate_hz=RATE_HZ, config=config)
    result = analyze(recordings, config)
    for rec in recordings:
        (rec / "assessment.csv").unlink()
    write_outputs(result, OUT / "analysis")
    print(format_report(result))
    total = sum(p.stat().st_size for p in OUT.rglob("*") if p.is_file())
    print(f"\n{OUT.relative_to(ROOT)}: {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
