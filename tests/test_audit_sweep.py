"""``audit.sweep``: parameters whose values are names are swept by name."""

import pytest
from support import HAND_CELL

from coboguider.config import ConfigError
from coboguider.offline.audit.sweep import parameter_sets, parse_sweep


def test_iso_stopping_model_is_swept_by_name():
    """It is sweepable (``SWEEPABLE``); its values were parsed as numbers ("'linear' is not a number")."""
    # d_hmax raised: with UR's stopping time (0.5 s) S_p at 1.5 m/s is 1.68 m
    grid = parse_sweep(["iso.stopping_model=linear,constant", "psd_mode=iso", "d_hmax_m=2.0"])
    assert grid["iso.stopping_model"] == ("linear", "constant")
    sets = parameter_sets(grid, HAND_CELL)
    assert [p.apply(HAND_CELL).safety.iso.stopping_model for p in sets[1:]] == ["linear", "constant"]


def test_a_name_that_is_not_a_choice_is_a_config_error_naming_the_key():
    with pytest.raises(ConfigError, match="stopping_model"):
        parameter_sets(parse_sweep(["iso.stopping_model=quadratic"]), HAND_CELL)
