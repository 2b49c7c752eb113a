"""UR's stopping data (coboguider.core.stopping): the table's values, interpolation that never
extrapolates downward, and the one braking rule the emulated controller, the simulated robot and
the monitor's S_p share."""

import dataclasses

import numpy as np
import pytest

from coboguider.config import CellConfig, ConfigError
from coboguider.core.field import IsoSeparation, iso_separation_distance
from coboguider.core.stopping import UR10_CB3_STOPPING, StoppingData, brake_per_s, stopping_time_s
from coboguider.emulators.ur_controller import Controller, default_trajectory
from coboguider.sim.playback import Playback, next_playback


def test_the_ur10_table_is_the_manuals():
    """UR10/CB3 User Manual 1.6.2: 450, 500, 550, 600, 650 ms at TCP speed limits 1.0-3.0 m/s, 10 kg."""
    for limit, t in zip((1.0, 1.5, 2.0, 2.5, 3.0), (0.45, 0.50, 0.55, 0.60, 0.65)):
        assert stopping_time_s(limit, 10.0) == pytest.approx(t)
    assert stopping_time_s(1.75, 10.0) == pytest.approx(0.525)  # between rows: linear


def test_outside_the_data_the_stopping_time_is_never_extrapolated_downward():
    # below the smallest limit and payload of the data: the value there (a slower or lighter robot
    # is not assumed to stop sooner than UR measured)
    assert stopping_time_s(0.2, 10.0) == pytest.approx(0.45)
    assert stopping_time_s(1.0, 2.0) == stopping_time_s(1.0, 10.0)
    assert stopping_time_s(1.0, 10.0, extension=0.33) == stopping_time_s(1.0, 10.0)
    # above the largest limit: extrapolated upward along the last row
    assert stopping_time_s(3.5, 10.0) == pytest.approx(0.70)


def test_a_grid_interpolates_in_payload_and_extension_and_stays_conservative_beyond_it():
    grid = StoppingData(
        "made up",
        payload_kg=(2.0, 10.0),
        extension=(0.5, 1.0),
        tcp_speed_m_s=(0.5, 1.0),
        stopping_time_s=(((0.1, 0.2), (0.2, 0.3)), ((0.3, 0.4), (0.4, 0.6))),
    )
    assert stopping_time_s(0.5, 6.0, 0.5, grid) == pytest.approx(0.2)  # half way between payloads
    assert stopping_time_s(0.75, 10.0, 0.75, grid) == pytest.approx((0.35 + 0.5) / 2)
    assert stopping_time_s(0.1, 1.0, 0.1, grid) == pytest.approx(0.1)  # the grid's corner, not below it
    assert stopping_time_s(1.0, 12.0, 1.0, grid) == pytest.approx(0.6 + 0.3 / 8 * 2)  # heavier: longer
    with pytest.raises(ValueError, match="must be"):
        StoppingData("bad", (1.0,), (1.0,), (1.0, 2.0), (((0.1,),),))
    with pytest.raises(ValueError, match="increase"):
        StoppingData("bad", (1.0,), (1.0,), (2.0, 1.0), (((0.1, 0.2),),))
    assert "1.6.2" in UR10_CB3_STOPPING.source


def test_the_psd_uses_urs_stopping_time_unless_one_is_configured():
    iso = IsoSeparation()
    assert iso.stopping_time_s == pytest.approx(0.5)  # 1.5 m/s, 10 kg
    assert IsoSeparation(robot_max_speed_m_s=3.0).stopping_time_s == pytest.approx(0.65)
    assert IsoSeparation(robot_stopping_time_s=0.2).stopping_time_s == 0.2
    # S_s = v T_s / 2 and S_h = K (T_r + T_s): both with UR's 0.5 s
    grown = iso_separation_distance(1.0, 0.0, iso) - iso_separation_distance(0.0, 0.0, iso)
    assert grown == pytest.approx(1.0 * (0.1 + 0.01) + 1.0 * 0.5 / 2)
    with pytest.raises(ConfigError, match="payload_kg"):
        CellConfig().with_safety(iso=dataclasses.replace(iso, payload_kg=12.5))
    CellConfig().with_safety(iso=dataclasses.replace(iso, payload_kg=12.5, robot_stopping_time_s=0.6))
    with pytest.raises(ConfigError, match="robot_stopping_time_s"):
        CellConfig().with_safety(iso=dataclasses.replace(iso, robot_stopping_time_s=0.0))


def _emulated_stop(stopping_s: float) -> tuple[float, float]:
    """The emulated controller playing its program at full speed, then its safeguard input opened:
    (controller time to rest, s; the program's progress while braking over its speed at the stop, s)."""
    c = Controller(
        default_trajectory(), 500.0, safeguard_output=0, safeguard_reset="automatic", stopping_time_s=stopping_s
    )
    c.set_digital_outputs(1, 1)
    for _ in range(1000):  # 2 s of the program at full speed
        c.step(0.002)
    t0, tau0 = c.timestamp_s, c.program.tau_s
    c.set_digital_outputs(1, 0)
    while np.any(c.qd) or c.scaling > 0.0:
        c.step(0.002)
        assert c.timestamp_s - t0 < 5.0
    return c.timestamp_s - t0, c.program.tau_s - tau0


def test_the_emulated_controller_and_the_simulated_robot_brake_the_same_way():
    """A safeguard stop from full speed takes UR's stopping time (not the ~20 ms of a kind
    emulator), and program time advances by T_s / 2 while braking (S_s = v T_s / 2), in the
    emulated controller as in the simulated robot."""
    t_s = stopping_time_s(1.5, 10.0)
    rest_s, progress_s = _emulated_stop(t_s)
    assert rest_s == pytest.approx(t_s, abs=0.004) and progress_s == pytest.approx(t_s / 2, abs=0.004)
    assert _emulated_stop(0.65)[0] == pytest.approx(0.65, abs=0.004)  # a 3.0 m/s limit: longer
    playback, elapsed, progress = Playback(1.0), 0.0, 0.0
    while not playback.at_rest:
        playback = next_playback(playback, 1.0, True, 1.0, 0.002, t_s)
        elapsed, progress = elapsed + 0.002, progress + playback.scaling * 0.002
    assert elapsed == pytest.approx(rest_s, abs=0.004) and progress == pytest.approx(progress_s, abs=0.004)
    assert brake_per_s(0.5, t_s) == pytest.approx(1.0)  # half speed: half the fall per second, same T_s
