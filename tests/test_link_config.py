"""The robot link's settings (coboguider.io.robot.link_config): the reactions a cell's program allows."""

from __future__ import annotations

import pytest

from coboguider.io.robot import URLinkConfig


def test_script_reactions_are_refused_on_a_cell_program():
    for reaction in ("stop_j", "speed_stop", "protective_stop"):
        with pytest.raises(ValueError, match=f"robot reaction {reaction} needs ur_rtde's control script"):
            URLinkConfig(reaction=reaction)
    with pytest.raises(ValueError, match="protective_stop needs"):
        URLinkConfig(reaction="safeguard_output", escalation=("pause", "protective_stop"))
    assert URLinkConfig(reaction="stop_j", external_control_urcap=True).uses_script
    assert URLinkConfig(reaction="stop_j", drives_robot=True).uses_script
    assert not URLinkConfig(reaction="safeguard_output", escalation=("pause", "slider")).uses_script
