"""The simulated shift (coboguider.sim.shift): speed and separation monitoring keeps the worker
outside every whole-arm PSD while the robot moves; the paper's TCP-only monitor does not."""

import numpy as np
import pytest

from coboguider.config import CellConfig, ConfigError
from coboguider.sim.shift import format_table, run_shift, shift_config
from coboguider.sim.simulate import SimConfig


def test_speed_scaling_has_no_psd_breach_where_the_tcp_only_monitor_has_some(tmp_path):
    # seed 2: with UR's stopping time (0.5 s) the TCP's larger PSD and HPF warn the worker away from
    # seed 0's shelf reach within 20 s; seed 2's reaches still pass the elbow unseen by the TCP
    rows = run_shift(
        CellConfig(), SimConfig(duration_s=20.0, seed=2), tmp_path, modes=("tcp_only_stop", "whole_arm_speed_scaling")
    )
    tcp, scaled = rows
    assert tcp.psd_breaches > 0 and tcp.breach_s > 0.0  # the judge sees what TCP-only misses (the shelf reach)
    assert scaled.psd_breaches == 0 and scaled.breach_s == 0.0
    assert scaled.min_distance_m > 0.0
    assert 0.0 < scaled.speed_kept < 1.0  # it did slow down (or stop) for the worker
    assert "| whole_arm_speed_scaling | 0 |" in format_table(rows) and "| time in WARN |" in format_table(rows)


def test_the_shift_modes_use_iso_separation_from_measured_speeds():
    cfg = shift_config(CellConfig(), "whole_arm_speed_scaling")
    assert cfg.safety.psd_mode == "iso" and cfg.robot.separation_scaling and not cfg.robot.tcp_only
    assert cfg.safety.iso.human_speed_m_s == 0.0
    assert shift_config(CellConfig(), "tcp_only_stop").robot.tcp_only
    with pytest.raises(ValueError):
        shift_config(CellConfig(), "tcp_only_speed_scaling")


def test_separation_scaling_needs_an_iso_psd():
    with pytest.raises(ConfigError, match='separation_scaling: needs safety.psd_mode = "iso"'):
        CellConfig().with_robot(separation_scaling=True)
    with pytest.raises(ConfigError, match="slider_stop_below"):
        CellConfig().with_safety(psd_mode="iso", d_hmax_m=2.0).with_robot(
            separation_scaling=True, slider_stop_below=0.0
        )


def test_the_shift_hpf_bounds_the_hands_acceleration_and_takes_the_robots():
    from coboguider.sim.shift import HAND_ACCEL_M_S2, HAND_START_ACCEL_M_S2, ROBOT_ACCEL_M_S2

    safety = shift_config(CellConfig(), "whole_arm_stop").safety
    assert safety.hand_accel_m_s2 == HAND_ACCEL_M_S2 > safety.hand_start_accel_m_s2 == HAND_START_ACCEL_M_S2 > 0.0
    assert safety.robot_accel_m_s2 == ROBOT_ACCEL_M_S2 > 0.0
    default = CellConfig().safety
    # the default HPF is the paper's
    assert default.hand_accel_m_s2 == default.hand_start_accel_m_s2 == default.robot_accel_m_s2 == 0.0


def test_the_scenarios_place_a_still_hand_beside_the_path_or_under_the_drop():
    from coboguider.sim.program import RobotProgram
    from coboguider.sim.scenarios import APPROACH_POINT_M, PASS_BY_OFFSET_M, bench_point

    program = RobotProgram()
    t0, t1 = program.segment("transfer")
    tcp = program.tcp_position((t0 + t1) / 2)
    x, y, z = bench_point(program, "pass-by")
    assert np.hypot(x, y) == pytest.approx(np.hypot(*tcp[:2]) + PASS_BY_OFFSET_M) and z == pytest.approx(tcp[2])
    assert bench_point(program, "approach") == APPROACH_POINT_M
    with pytest.raises(ValueError, match="unknown scenario"):
        SimConfig(scenario="walk-by")


def test_on_pass_by_speed_scaling_slows_the_robot_instead_of_stopping_it(tmp_path):
    rows = run_shift(
        CellConfig(),
        SimConfig(duration_s=12.0, scenario="pass-by"),
        tmp_path,
        modes=("whole_arm_stop", "whole_arm_speed_scaling"),
    )
    stop, scaled = rows
    assert stop.warn_leads_s and stop.psd_breaches == 0  # the passing links stop the robot
    # the HPF's robot side warns of a link speeding up towards the hand: every STOP is led by t_r
    # (without it 236 ms at the least over 45 s), at the cost of WARN for much of the passes
    assert stop.warn_lead_min_s >= CellConfig().safety.reaction_time_s
    assert 0.0 < stop.warn_share < 1.0
    # slowed, never inside a PSD; fewer STOPs (with UR's stopping time of 0.5 s not none: S_p grows by
    # T_r + T_s / 2 = 0.41 s per m/s, and one pass of the 12 s still needs a STOP)
    assert scaled.psd_breaches == 0 and len(scaled.warn_leads_s) < len(stop.warn_leads_s)
    assert scaled.slowed_s > 0.5 and scaled.time_stopped_s < stop.time_stopped_s
    assert "| whole_arm_speed_scaling | 0 |" in format_table(rows)
