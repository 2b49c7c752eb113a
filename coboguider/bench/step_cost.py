"""``coboguider bench``: the monitor's cost per step, with the baselines measured in the same run.

All variants run on the same random samples (configurations, joint velocities, hand
positions and velocities in the UR10's workspace). Prints median and p99 per step in µs and
the ratios to the baselines: the paper's TCP-only step, the bare ``pin.computeDistances``
call (the C++ floor) and pybullet's distance-only query (when pybullet is installed).
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from coboguider.config import BodyPart, CellConfig, RobotConfig, ToolShape
from coboguider.kinematics.distances import WholeArmQuery
from coboguider.bench.timing import Timing, time_calls
from coboguider.monitor import Monitor
from coboguider.state import BodyState, RobotState

BENCH_TOOL = ToolShape("cylinder", (0.04, 0.15), (0.0, 0.0, 0.075))
"""A gripper-sized tool, so the whole-arm case monitors 7 links + tool."""


def _samples(n: int, n_bodies: int, seed: int):
    """Random joint states and body parts in the workspace, every body outside every link."""
    rng = np.random.default_rng(seed)
    probe = WholeArmQuery(RobotConfig(tool=BENCH_TOOL), (0.05,) * n_bodies)
    q, qd, centres = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, n_bodies, 3))
    i = 0
    while i < n:
        q[i] = rng.uniform(-np.pi, np.pi, 6)
        centres[i] = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.4], (n_bodies, 3))
        if probe.compute(q[i], np.zeros(6), centres[i]).distance.min() > 0.0:
            i += 1
    qd[:] = rng.uniform(-1.0, 1.0, (n, 6))
    velocities = rng.uniform(-0.5, 0.5, (n, n_bodies, 3))
    return q, qd, centres, velocities


def run_bench(n: int = 5000, seed: int = 0) -> list[Timing]:
    """Time every variant on the same ``n`` random samples (monitor logging muted)."""
    logging.getLogger("coboguider.monitor").setLevel(logging.ERROR)
    q, qd, centres, velocities = _samples(n, 4, seed)
    robot = [RobotState(0.0, q[i], qd[i]) for i in range(n)]
    names = ("hand", "forearm", "elbow", "head")
    bodies = [
        {b: BodyState(b, 0.0, centres[i, k], velocities[i, k]) for k, b in enumerate(names)} for i in range(n)
    ]
    one = CellConfig(robot=RobotConfig(tool=BENCH_TOOL))
    four = CellConfig(robot=RobotConfig(tool=BENCH_TOOL), bodies=tuple(BodyPart(b, 0.05, k) for k, b in enumerate(names)))
    tcp, whole, whole4 = Monitor(one.with_robot(tcp_only=True)), Monitor(one), Monitor(four)
    geo = whole.query
    assert isinstance(geo, WholeArmQuery)  # narrows the type: ``one`` is not tcp_only
    timings = [
        time_calls("TCP-only step (paper)", lambda i: tcp.step(robot[i], bodies[i], 0.0), n),
        time_calls("whole-arm step, 1 body", lambda i: whole.step(robot[i], bodies[i], 0.0), n),
        time_calls("whole-arm step, 4 bodies", lambda i: whole4.step(robot[i], bodies[i], 0.0), n),
        time_calls("pin.computeDistances only", lambda i: pin.computeDistances(geo.geom_model, geo.geom_data), n),
    ]
    try:
        from coboguider.kinematics.pybullet_reference import PybulletReference
    except ImportError:
        return timings
    reference = PybulletReference(0.05)

    def pybullet_query(i: int) -> None:
        reference.set_state(q[i], centres[i, 0])
        reference.closest()

    timings.append(time_calls("pybullet getClosestPoints", pybullet_query, n))
    reference.close()
    return timings


def format_report(timings: list[Timing]) -> str:
    """A table of the timings and the ratios the targets are stated in."""
    by = {t.name: t for t in timings}
    lines = [f"{'variant':32s} {'median µs':>10s} {'p99 µs':>10s}"]
    lines += [f"{t.name:32s} {t.median_us:10.2f} {t.p99_us:10.2f}" for t in timings]
    whole, tcp = by["whole-arm step, 1 body"], by["TCP-only step (paper)"]
    lines.append("")
    lines.append(f"whole-arm / TCP-only (median):           {whole.median_us / tcp.median_us:6.2f}x")
    lines.append(
        f"whole-arm / bare computeDistances:       {whole.median_us / by['pin.computeDistances only'].median_us:6.2f}x"
    )
    lines.append(
        f"4 bodies / 1 body (target <= 3x):         {by['whole-arm step, 4 bodies'].median_us / whole.median_us:6.2f}x"
    )
    if "pybullet getClosestPoints" in by:
        ratio = whole.median_us / by["pybullet getClosestPoints"].median_us
        lines.append(f"whole-arm step / pybullet distances only: {ratio:6.2f}x (target <= 0.5x)")
    lines.append(f"whole-arm step targets: median <= 25 µs ({whole.median_us:.1f}), p99 <= 80 µs ({whole.p99_us:.1f})")
    return "\n".join(lines)
