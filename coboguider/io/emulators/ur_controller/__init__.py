"""Protocol-level emulator of a UR10 (CB3) or UR10e controller for the real ``ur_rtde`` client.

Run it as its own process (ur_rtde's constructors hold the GIL while they block)::

    python -m coboguider.io.emulators.ur_controller --host 127.0.0.1 \
        [--model ur10e] [--frequency 500] [--trajectory FILE.csv] [--tcp X Y Z]

``--model ur10`` plays a CB3 (PolyScope 3, 125 Hz), ``ur10e`` an e-Series (PolyScope 5,
500 Hz). ``actual_TCP_pose`` / ``target_TCP_pose`` come from the model's DH kinematics with an
emulated factory calibration (``kinematics.FACTORY_CALIBRATION``), in the controller's ``base``.

It serves, on ``--host``:

* RTDE on TCP 30004: handshake ``V`` / ``v`` / ``O`` / ``I`` / ``S`` / ``P`` and ``U``
  data packages streamed at each output recipe's frequency (clamped to the
  controller frequency), with UR's documented field types.
* The dashboard on TCP 29999: ``PolyscopeVersion``, ``get serial number``,
  ``robotmode``, ``safetystatus``, ``power on|off``, ``brake release``, ``play``,
  ``pause``, ``stop``, ``unlock protective stop``... plus fault-injection
  commands: ``emulator silence`` (RTDE sockets stay open, nothing is sent),
  ``emulator drop`` (RTDE sockets and the 30004 listener are closed),
  ``emulator resume`` (back to normal), ``emulator status``.
* The script port TCP 30003: the uploaded ``rtde_control`` URScript is
  recognised and its register handshake is run by this process: command id in
  ``input_int_register_0``, arguments in ``input_double_register_*``, state in
  ``output_int_register_0`` (1 ready, 2 done).

Kinematics (joint space, SI units: s, rad, rad/s, rad/s^2): the robot plays a
joint trajectory (CSV ``t,q0..q5``, looping; a return segment closes an open
trajectory) at a playback rate scaled by the speed slider, unless commanded.
``moveJ``, ``speedJ``, ``servoJ``, ``stopJ``, ``speedStop``, ``servoStop`` and
``triggerProtectiveStop`` act on the model. A stop during playback decelerates
*along the path* and pauses playback; any other stop decelerates each joint.
Playback resumes only on dashboard ``play`` (after ``unlock protective stop``
for a protective stop): the arm first returns to the paused path point with a
joint move if a command moved it away. A slider step from exactly 0 to a
non-zero value triggers a protective stop, as on real controllers.

Program state: ``runtime_state`` / the program-running status bit describe the
uploaded rtde_control script only; the trajectory playback stands for the
cell's own motion and is not a program. Dashboard ``stop`` ends the script and
stops script-commanded motion but not playback; ``pause`` pauses both.
"""

from __future__ import annotations


import argparse
import logging

import numpy as np

from coboguider.io.emulators.ur_controller.controller import Controller
from coboguider.io.emulators.ur_controller.kinematics import (
    UR10_SPEED_LIMITS_RAD_S, JointTrajectory, calibrated_dh, default_trajectory, load_trajectory_csv)
from coboguider.io.emulators.ur_controller.servers import Emulator
from coboguider.kinematics.ur_models import MODELS, UR10E, ur_model

__all__ = ["Controller", "Emulator", "JointTrajectory", "UR10_SPEED_LIMITS_RAD_S", "default_trajectory",
           "load_trajectory_csv", "main"]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--frequency", type=float, default=None,
                        help="controller frequency, Hz (default 500 e-Series, 125 CB3)")
    parser.add_argument("--trajectory", help="CSV t,q0..q5 (s, rad) played in a loop")
    parser.add_argument("--model", choices=sorted(MODELS), default=UR10E.name,
                        help="robot model: ur10 (CB3, PolyScope 3, 125 Hz) or ur10e (e-Series, PolyScope 5, 500 Hz)")
    parser.add_argument("--tcp", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                        help="TCP in the flange frame, m, as set on the pendant (default the flange)")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    model = ur_model(args.model)
    frequency = args.frequency or model.rtde_frequency_hz
    trajectory = load_trajectory_csv(args.trajectory) if args.trajectory else default_trajectory()
    controller = Controller(trajectory, frequency, dh=calibrated_dh(model), tcp_m=np.asarray(args.tcp))
    Emulator(args.host, controller, model.controller_major).run()

