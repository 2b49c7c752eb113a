"""Cell configuration: the shipped file equals the embedded defaults; bad files name the key."""

from pathlib import Path

import pytest

from coboguider.config import DEFAULT_CONFIG_PATH, CellConfig, ConfigError, Worker, load_config, parse_config
from coboguider.config.load import tomllib
from coboguider.config.shipped import SHIPPED, render

MODELS = Path(__file__).resolve().parent.parent / "models"


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_files_are_generated_from_the_code(name):
    """Each ``models/`` file holds its configuration's values (regenerate: python -m coboguider.config.shipped)."""
    text = (MODELS / name).read_text()
    assert render(text, SHIPPED[name]) == text
    assert load_config(MODELS / name) == SHIPPED[name]
    assert SHIPPED["ur10_cell.toml"] == CellConfig() == load_config(DEFAULT_CONFIG_PATH)


def test_a_drifted_file_is_rendered_back_with_its_comments():
    text = DEFAULT_CONFIG_PATH.read_text()
    drifted = text.replace("stale_limit_s = 0.05 ", "stale_limit_s = 0.07 ").replace("cell_id = 1 ", "cell_id = 9 ")
    drifted = drifted.replace("allow_unchallenged = false", "# gone")
    assert drifted != text
    assert render(drifted, CellConfig()).replace("allow_unchallenged = false\n", "") == drifted.replace(
        "stale_limit_s = 0.07", "stale_limit_s = 0.05"
    ).replace("cell_id = 9", "cell_id = 1")
    assert "allow_unchallenged = false" in render(drifted, CellConfig()).split("[haptic]")[0]
    with pytest.raises(ValueError, match="safety.fixed_d_ha_m: None"):
        render(text.replace("[safety]\n", "[safety]\nfixed_d_ha_m = 0.4\n"), CellConfig())


def test_defaults_are_the_papers_values():
    s = CellConfig().safety
    assert (s.psd_m, s.pdd_m, s.reaction_time_s, s.d_hmax_m, s.k_r, s.k_h) == (0.25, 0.4, 0.3243, 1.3, 1.0, 1.0)
    assert s.hand_speed_threshold_m_s == 0.1


def test_a_resting_bodys_bound_may_not_exceed_a_moving_ones():
    CellConfig().with_safety(hand_accel_m_s2=5.0, hand_start_accel_m_s2=1.0)
    with pytest.raises(ConfigError, match="hand_accel_m_s2: must not be smaller than safety.hand_start_accel_m_s2"):
        CellConfig().with_safety(hand_start_accel_m_s2=1.0)


def test_every_shipped_model_loads():
    files = sorted(MODELS.glob("*.toml"))
    assert files
    for path in files:
        load_config(path)


def _table():
    return tomllib.loads(DEFAULT_CONFIG_PATH.read_text())


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t["safety"].pop("psd_m"), "missing key safety.psd_m"),
        (lambda t: t["safety"].update(psd_m=-0.1), "safety.psd_m"),
        (lambda t: t["safety"].update(reaction_time_s=float("nan")), "safety.reaction_time_s"),
        (lambda t: t["safety"].update(d_hmax_m="far"), "safety.d_hmax_m"),
        (lambda t: t["safety"].update(psd_n=0.2), "unknown key safety.psd_n"),
        (lambda t: t["safety"]["iso"].update(robot_stopping_time_s=-1.0), "safety.iso.robot_stopping_time_s"),
        (lambda t: t["robot"].update(links=["forearm_link", "elbow_link"]), "unknown link 'elbow_link'"),
        (lambda t: t["robot"].update(reaction="brake"), "robot.reaction"),
        (lambda t: t["robot"].update(tool={"shape": "cone", "size_m": [0.1, 0.1]}), "robot.tool.shape"),
        (lambda t: t["robot"].update(tool={"shape": "box", "size_m": [0.1, 0.1]}), "robot.tool.size_m"),
        (lambda t: t["robot"].update(tool={"size_m": [0.1, 0.1]}), "missing key robot.tool.shape"),
        (lambda t: t["body"][0].pop("radius_m"), "missing key body[0].radius_m"),
        (lambda t: t["body"][0].update(radius_m=0.0), "body[0].radius_m"),
        (lambda t: t.update(body=[]), "body"),
        (lambda t: t["safety"].update(d_hmax_m=0.1), "safety.d_hmax_m"),
        (lambda t: t["worker"][0].update(reaction_time_s=0.0), "worker[0].reaction_time_s: must be a positive"),
        (lambda t: t["worker"][0].update(reaction_time_s="slow"), "worker[0].reaction_time_s: expected a number"),
        (lambda t: t["live"].update(busy_poll=True), "live.busy_poll: needs live.cpus"),
        (lambda t: t["live"].update(cpus=[1, 1]), "live.cpus"),
        (lambda t: t["live"].update(cpus=[-1]), "live.cpus"),
        (lambda t: t["live"].update(cpus=1), "live.cpus: expected a list"),
        (lambda t: t["live"].update(poll=True), "unknown key live.poll"),
        (lambda t: t["robot"].update(model="ur5"), "robot.model: must be one of ur10, ur10e, got 'ur5'"),
        (lambda t: t["robot"].update(pause_deadline_s=0.0), "robot.pause_deadline_s"),
        (
            lambda t: t["robot"].update(upper_range_registers=True),
            "robot.heartbeat.input_register: one of ur_rtde's registers 42-46 \\(robot.upper_range_registers\\)",
        ),
        (
            lambda t: t["robot"].update(model="ur10", frequency_hz=500.0),
            "robot.frequency_hz: a UR10 \\(CB3\\) controller streams RTDE at up to 125 Hz, got 500",
        ),
    ],
)
def test_invalid_configuration_names_the_key(edit, message):
    table = _table()
    edit(table)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_config(table)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "cell.toml"
    bad.write_text("[safety\npsd_m = 0.2")
    with pytest.raises(ConfigError, match="cell.toml: not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(tmp_path / "missing.toml")


def test_tool_and_several_bodies_parse():
    table = _table()
    table["robot"]["tool"] = {"shape": "capsule", "size_m": [0.03, 0.2], "xyz_m": [0, 0, 0.1]}
    table["body"].append({"name": "elbow", "radius_m": 0.07, "mocap_id": 1})
    cfg = parse_config(table)
    assert cfg.robot.tool.size_m == (0.03, 0.2)
    assert [b.name for b in cfg.bodies] == ["hand", "forearm", "elbow"]  # the shipped file's two, then the elbow
    assert cfg.trackers == {0: "forearm", 1: "elbow"}


def test_robot_model_sets_the_default_rtde_rate():
    table = _table()
    assert parse_config(table).robot.rtde_frequency_hz == 500.0  # the default UR10e
    table["robot"].update(model="ur10")
    cb3 = parse_config(table).robot
    assert (cb3.model, cb3.rtde_frequency_hz, cb3.ur_model.controller_major) == ("ur10", 125.0, 3)
    table["robot"].update(frequency_hz=100.0)
    assert parse_config(table).robot.rtde_frequency_hz == 100.0


def test_tcp_only_in_the_file_is_the_one_switch_the_monitor_and_the_viewer_read():
    """The configuration is the only switch: with ``tcp_only = true`` in the TOML and no flag,
    the live loop, the recorder's columns and the viewer all take the TCP-only method (the
    cell used to override the file with its own default and monitor the whole arm)."""
    from coboguider.live import LiveLoop
    from coboguider.viewer.live_view import LiveViewer
    from coboguider.viewer.scene import CellScene

    table = _table()
    table["robot"]["tcp_only"] = True
    cfg = parse_config(table)
    whole = CellConfig()
    for config, links in ((cfg, ("tcp",)), (whole, whole.robot.arm_links)):
        loop = LiveLoop(config)
        try:
            assert loop.monitor.tcp_only == config.robot.tcp_only
            assert loop.monitor.link_names == config.robot.monitored_links == links
        finally:
            loop.close()
    assert LiveViewer(cfg).link_names == ("tcp",) and CellScene(cfg).link_names == ("tcp",)
    assert whole.with_robot(tcp_only=True).robot.monitored_links == ("tcp",)


def test_body_parts_workers_and_the_older_forms_parse():
    """The shipped file is the paper's set-up; an older file's sphere per tracker and its
    ``[haptic] port`` still mean one worker with that bracelet; inconsistent trackers are refused."""
    shipped = parse_config(_table())
    hand, forearm = shipped.bodies
    assert (hand.tracker_name, hand.xyz_m, forearm.shape, forearm.length_m) == (
        "forearm",
        (0.12, 0.0, 0.0),
        "capsule",
        0.22,
    )
    older = _table()
    older["body"] = [{"name": "hand", "radius_m": 0.05, "mocap_id": 0}]
    del older["worker"]
    older["haptic"]["port"] = "/dev/rfcomm7"
    cfg = parse_config(older)
    assert cfg.workers == (Worker("worker", "/dev/rfcomm7"),) and cfg.bodies[0].on_tracker
    both = _table()
    both["haptic"]["port"] = "/dev/rfcomm7"
    with pytest.raises(ConfigError, match="each worker names its bracelet_port"):
        parse_config(both)
    clash = _table()
    clash["body"][1]["tracker"] = "elbow"  # same mocap id, another tracker name
    with pytest.raises(ConfigError, match="mocap id 0 is tracker 'forearm'"):
        parse_config(clash)
    sphere_with_length = _table()
    sphere_with_length["body"][0]["length_m"] = 0.1
    with pytest.raises(ConfigError, match="only a capsule has a length"):
        parse_config(sphere_with_length)


def test_the_upper_registers_move_the_heartbeat_counter_with_them():
    table = _table()
    table["robot"].update(upper_range_registers=True)
    table["robot"]["heartbeat"].update(input_register=42)
    assert parse_config(table).robot.heartbeat.input_register == 42
