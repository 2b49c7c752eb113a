"""The robot link's settings (coboguider.io.robot.link_config): built from the cell's robot
configuration; the reactions a cell's program allows; the heartbeat only where something is sent."""

from __future__ import annotations

import dataclasses

import pytest

from coboguider.config import CellConfig, HeartbeatConfig, RobotConfig
from coboguider.io.robot import URLinkConfig


def test_script_reactions_are_refused_on_a_cell_program():
    for reaction in ("stop_j", "speed_stop", "protective_stop"):
        with pytest.raises(ValueError, match=f"robot reaction {reaction} needs ur_rtde's control script"):
            URLinkConfig(RobotConfig(reaction=reaction))
    with pytest.raises(ValueError, match="protective_stop needs"):
        URLinkConfig(RobotConfig(reaction="safeguard_output", escalation=("pause", "protective_stop")))
    assert URLinkConfig(RobotConfig(reaction="stop_j", external_control_urcap=True)).uses_script
    assert URLinkConfig(RobotConfig(reaction="stop_j"), drives_robot=True).uses_script
    assert not URLinkConfig(RobotConfig(reaction="safeguard_output", escalation=("pause", "slider"))).uses_script


def test_a_cells_link_is_its_robot_configuration_with_the_monitors_stale_limit():
    cell = CellConfig().with_robot(host="10.0.0.7", reaction="pause", escalation=(), model="ur10")
    cell = cell.with_safety(stale_limit_s=0.04)
    link = URLinkConfig.of(cell)
    assert link.robot is cell.robot and link.stale_limit_s == 0.04 and link.modes == ("pause",)
    assert link.robot.rtde_frequency_hz == 125.0  # a CB3's rate, from the model
    assert (link.heartbeat_register, link.guard_register, link.heartbeat_output) == (18, 18, 1)
    assert link.speed_slider  # the default bracelet's loss slows the robot
    quiet = dataclasses.replace(cell, workers=())
    assert not URLinkConfig.of(quiet).speed_slider
    observer = URLinkConfig.of(cell.with_robot(reaction="observe"))
    assert (observer.heartbeat_register, observer.heartbeat_output, observer.guard_register) == (None, None, 18)
    off = URLinkConfig.of(cell.with_robot(heartbeat=HeartbeatConfig(enabled=False)))
    assert (off.heartbeat_register, off.heartbeat_output, off.guard_register) == (None, None, None)
    no_relay = URLinkConfig.of(cell.with_robot(heartbeat=HeartbeatConfig(output=-1)))
    assert (no_relay.heartbeat_register, no_relay.heartbeat_output) == (18, None)
