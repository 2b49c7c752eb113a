"""The UR controller emulator (coboguider.emulators.ur_controller) as the real ur_rtde client
sees it: a CB3's rate, the models' calibrated TCP pose, a script command it does not implement.

Each emulator runs on its own loopback address (ports 30004/29999/30003 are fixed).
"""

from __future__ import annotations

import numpy as np
import pytest
from support import start_emulator, stop_emulator
from ur_link_support import collect, connected, controller_steps, dashboard, idle_emulator  # noqa: F401 - a fixture


def test_cb3_streams_at_125_hz():
    proc = start_emulator("127.0.0.46", "--model", "ur10")
    try:
        with connected("127.0.0.46", reaction="observe", model="ur10") as robot:  # the link checks the model
            states = collect(robot, 0.4)
    finally:
        stop_emulator(proc)
    assert controller_steps([t for t, _ in states], 0.008).min() == 1  # CB3: 125 Hz


@pytest.mark.parametrize("model, host", [("ur10", "127.0.0.121"), ("ur10e", "127.0.0.122")])
def test_emulator_reports_the_models_calibrated_tcp_pose(model, host, tmp_path):
    import rtde_receive

    from coboguider.core.ur_models import MODELS, dh_flange_pose

    q = np.array([0.3, -1.2, 1.4, -1.0, -1.5, 0.2])
    still = tmp_path / "still.csv"
    np.savetxt(still, [[0.0, *q], [1.0, *q]], delimiter=",", header="t,q0,q1,q2,q3,q4,q5")
    proc = start_emulator(host, "--model", model, "--trajectory", str(still))
    try:
        receive = rtde_receive.RTDEReceiveInterface(host)
        reported_q, pose = np.array(receive.getActualQ()), np.array(receive.getActualTCPPose())
        receive.disconnect()
    finally:
        stop_emulator(proc)
    np.testing.assert_allclose(reported_q, q, atol=1e-9)
    nominal = dh_flange_pose(MODELS[model].dh, q)[:3, 3]
    # the emulated factory calibration: a few mm from nominal DH, as on a real controller
    assert 1e-4 < np.linalg.norm(pose[:3] - nominal) < 0.003
    other = dh_flange_pose(MODELS["ur10e" if model == "ur10" else "ur10"].dh, q)[:3, 3]
    assert np.linalg.norm(pose[:3] - other) > 0.02


@pytest.mark.parametrize("idle_emulator", ["127.0.0.40"], indirect=True)
def test_unknown_script_command_is_a_runtime_error(idle_emulator):
    import rtde_control

    control = rtde_control.RTDEControlInterface(idle_emulator)
    try:
        assert control.moveL([0.5, 0.1, 0.4, 0.0, 3.14, 0.0], 0.1, 0.1) is False  # not implemented here
        assert not control.isProgramRunning()
        assert dashboard(idle_emulator, "programState") == "STOPPED cell.urp"
    finally:
        control.disconnect()
