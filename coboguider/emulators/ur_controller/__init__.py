"""Protocol-level emulator of a UR10 (CB3) or UR10e controller for the real ``ur_rtde`` client.

Run it as its own process (ur_rtde's constructors hold the GIL while they block)::

    python -m coboguider.emulators.ur_controller --host 127.0.0.1 \
        [--model ur10e] [--frequency 500] [--trajectory FILE.csv] [--tcp X Y Z] \
        [--safeguard-output 0] [--safeguard-reset manual|automatic] [--program playing|stopped] \
        [--program-writes-output N] [--control remote|local] [--fieldbus-inputs FIELD,...] \
        [--cell-script guard.script] [--watchdog-output 1 [--watchdog-timeout 0.1]] \
        [--tcp-speed-limit 1.5] [--payload 10]

``--model ur10`` plays a CB3 (PolyScope 3, 125 Hz), ``ur10e`` an e-Series (PolyScope 5,
500 Hz). ``actual_TCP_pose`` / ``target_TCP_pose`` come from the model's DH kinematics with an
emulated factory calibration (``kinematics.FACTORY_CALIBRATION``), in the controller's ``base``.

It serves, on ``--host``:

* RTDE on TCP 30004 (:mod:`.servers`): handshake ``V`` / ``v`` / ``O`` / ``I`` / ``S`` / ``P``
  and ``U`` data packages streamed at each output recipe's frequency, with UR's documented
  field types (:mod:`.wire`); a CB-Series controller refuses recipes above 125 Hz.
* The dashboard on TCP 29999 (:mod:`.dashboard`): UR's reply strings; ``pause`` and ``stop``
  answered once pausing / stopping is complete; an e-Series in local control (``--control
  local``) refuses every command that acts on the robot. Plus the cell's own hands and fault
  injection: ``emulator reset`` (the Safeguard Reset button), ``emulator local`` / ``emulator
  remote`` (the pendant's control switch), ``emulator silence`` (RTDE sockets stay open, nothing
  is sent), ``emulator drop`` (RTDE sockets and the 30004 listener are closed), ``emulator
  resume``, ``emulator status`` (program state and counter, outputs, and how many commands the
  controller received).
* The script port TCP 30003 (:mod:`.script`): a script replaces the loaded program;
  ur_rtde's ``rtde_control`` script is run by its register handshake; a secondary program's
  ``set_standard_digital_out`` lines are run (another writer of an output).

The loaded program's URScript (``--cell-script``: its BeforeStart Script node, such as the
shipped heartbeat guard) runs in the emulator's interpreter (:mod:`.urscript`: the subset the
guard uses) with its threads stepped once per controller cycle; a watchdog relay
(``--watchdog-output``, :mod:`.watchdog`) in series with the safeguard input opens the
circuit when that output stops toggling.

The robot (:mod:`.controller`) runs the cell's loaded program ``cell.urp`` (the trajectory, CSV
``t,q0..q5``, looping; a return segment closes an open one) from start-up, as a cell whose
program was started on the teach pendant (``--program stopped``: loaded, not started). The speed slider and every stop time-scale it (the
program counter advances at ``speed_scaling``); ``play`` after ``pause`` continues, after
``stop`` (or after a script replaced the program) starts from its beginning. A safeguard-stop
safety input can be wired to a standard digital output (``--safeguard-output``, active low);
as UR's default safety configuration (CB3 manual: Safeguard Reset on inputs 0 and 1) the stop
then lasts until the output is high and the reset button is pressed (``--safeguard-reset
automatic``: until the output is high). The cell's program may set the same output high
(``--program-writes-output``). An RTDE input field belongs to one client at a time (another
client's recipe gets ``IN_USE``), and ``--fieldbus-inputs`` are held by a fieldbus adapter (a
PLC). A slider step from exactly 0 to a non-zero value triggers a protective stop. A safety stop
(safeguard or protective) takes the robot's stopping time from UR's published data for the
safety configuration's TCP speed limit and the payload (``--tcp-speed-limit``, ``--payload``;
:func:`coboguider.core.stopping.stopping_time_s`, the UR10/CB3 user manual's table: 500 ms at
1.5 m/s and 10 kg), as the simulated robot does and as the monitor's ``S_p`` assumes.

Known differences from a real controller (none of them changes what CoboGuider is tested for):

* Kinematics are joint space. A safety stop always takes the whole stopping time of UR's table
  for the configured TCP speed limit and payload (a real arm at a lower speed or in a shorter
  pose may stop sooner; UR's data give no shorter time), decelerating linearly from the onset
  (a real one begins braking within 24 ms: UR10/CB3 manual, figure 4.2); the UR10e brakes by
  the UR10/CB3 table too (its manual's graphs are not encoded). A pause or stop of the program
  ramps at a fixed 4 rad/s^2 on the leading joint. No dynamics, no joint limits beyond speed
  clipping, no e-Series Stopping Time or Stopping Distance Limit (the program's speed is not
  lowered to keep one).
* The loaded program's URScript (``--cell-script``) is interpreted in the subset the shipped
  heartbeat guard uses (:mod:`.urscript`); its threads are assumed to wait while the program is
  paused. Its motion is the trajectory, not URScript.
* It starts in remote control (a real e-Series ships in local control; ``--control local``),
  and a connection made in local control is not kept refusing after the switch to remote.
* The Safeguard Reset is a dashboard line (``emulator reset``), not digital inputs 0 and 1;
  the safety mode stays SAFEGUARD_STOP from the stop until the reset.
* A program that writes the safeguard output (``--program-writes-output``) does so at fixed
  program-time intervals, only while its motion runs (a safety stop holds its threads too).
* Scripts sent to the script port other than ur_rtde's ``rtde_control`` are not interpreted: they stop
  the program (as any script does) and end at once; of a secondary program (``sec``) only its
  ``set_standard_digital_out`` lines are run. Of the
  ``rtde_control`` commands only moveJ, speedJ, servoJ, speedStop, servoStop, stopJ, stopL,
  triggerProtectiveStop and the script's own stop are implemented (others: runtime error).
* The External Control URCap is not emulated: the loaded program has no URCap node, so a
  client using ur_rtde's URCap flag waits for a script request that never comes.
* ``programState`` names the loaded program ``cell.urp`` and an uploaded script ``<unnamed>``;
  pausing / stopping (RTDE runtime states 3 and 0) answer PAUSED / STOPPED.
* Only the one safeguard input is modelled (no emergency stop, reduced mode, three-position
  enabling); a protective stop can be unlocked 5 s after it occurred.
* The CB-Series refusal of fast RTDE recipes is a failed setup reply (recipe id 0), as for
  an unknown field; ``get robot model`` answers ``UR10`` for both series (as UR's does: the
  series follows from ``PolyscopeVersion``).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from coboguider.core.stopping import stopping_time_s
from coboguider.core.ur_models import MODELS, UR10E, ur_model
from coboguider.emulators.ur_controller.controller import (
    DEFAULT_PAYLOAD_KG,
    DEFAULT_TCP_SPEED_LIMIT_M_S,
    Controller,
    Program,
)
from coboguider.emulators.ur_controller.kinematics import (
    UR10_SPEED_LIMITS_RAD_S,
    JointTrajectory,
    calibrated_dh,
    default_trajectory,
    load_trajectory_csv,
)
from coboguider.emulators.ur_controller.servers import Emulator
from coboguider.emulators.ur_controller.urscript import ProgramScript
from coboguider.emulators.ur_controller.watchdog import WatchdogRelay
from coboguider.io.robot.ur_protocol import RUNTIME_PLAYING, RUNTIME_STOPPED

__all__ = [
    "Controller",
    "Emulator",
    "JointTrajectory",
    "UR10_SPEED_LIMITS_RAD_S",
    "default_trajectory",
    "load_trajectory_csv",
    "main",
]


def _output_option(parser: argparse.ArgumentParser, flag: str, what: str) -> None:
    """An option naming a standard digital output (0-7), unset by default."""
    parser.add_argument(flag, type=int, default=None, choices=range(8), metavar="N", help=what)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument(
        "--frequency", type=float, default=None, help="controller frequency, Hz (default 500 e-Series, 125 CB3)"
    )
    parser.add_argument("--trajectory", help="CSV t,q0..q5 (s, rad) played in a loop")
    parser.add_argument(
        "--model",
        choices=sorted(MODELS),
        default=UR10E.name,
        help="robot model: ur10 (CB3, PolyScope 3, 125 Hz) or ur10e (e-Series, PolyScope 5, 500 Hz)",
    )
    parser.add_argument(
        "--tcp",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z"),
        help="TCP in the flange frame, m, as set on the pendant (default the flange)",
    )
    _output_option(
        parser, "--safeguard-output", "standard digital output 0-7 wired to a safeguard-stop input (active low)"
    )
    parser.add_argument(
        "--safeguard-reset",
        choices=("manual", "automatic"),
        default="manual",
        help="manual (UR's default: the reset button, 'emulator reset') or automatic (output high again)",
    )
    _output_option(
        parser, "--program-writes-output", "the cell's program sets standard digital output N high while it runs"
    )
    parser.add_argument(
        "--control",
        choices=("remote", "local"),
        default="remote",
        help="e-Series: remote or local control (local refuses dashboard commands that act on the robot)",
    )
    parser.add_argument(
        "--fieldbus-inputs",
        default="",
        metavar="FIELD,...",
        help="RTDE input fields a fieldbus adapter (a PLC) holds: refused to RTDE clients (IN_USE)",
    )
    parser.add_argument(
        "--program",
        choices=("playing", "stopped"),
        default="playing",
        help="the loaded program at start-up: playing (started on the pendant) or stopped",
    )
    parser.add_argument(
        "--cell-script",
        metavar="FILE",
        help="URScript of the loaded program's BeforeStart Script node (the heartbeat guard), run by the emulator",
    )
    parser.add_argument(
        "--watchdog-output",
        type=int,
        default=None,
        choices=range(8),
        metavar="N",
        help="standard digital output 0-7 driving a watchdog relay in the safeguard circuit",
    )
    parser.add_argument(
        "--watchdog-timeout", type=float, default=0.1, help="the relay opens when its input is unchanged this long, s"
    )
    parser.add_argument(
        "--tcp-speed-limit",
        type=float,
        default=DEFAULT_TCP_SPEED_LIMIT_M_S,
        help="the safety configuration's TCP speed limit, m/s: with --payload, the stopping time (UR's data)",
    )
    parser.add_argument("--payload", type=float, default=DEFAULT_PAYLOAD_KG, help="payload at the flange, kg")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    model = ur_model(args.model)
    frequency = args.frequency or model.rtde_frequency_hz
    trajectory = load_trajectory_csv(args.trajectory) if args.trajectory else default_trajectory()
    program = Program(state=RUNTIME_PLAYING if args.program == "playing" else RUNTIME_STOPPED)
    controller = Controller(
        trajectory,
        frequency,
        safeguard_output=args.safeguard_output,
        safeguard_reset=args.safeguard_reset,
        program_writes_output=args.program_writes_output,
        remote_control=args.control == "remote",
        program=program,
        dh=calibrated_dh(model),
        tcp_m=np.asarray(args.tcp),
        stopping_time_s=stopping_time_s(args.tcp_speed_limit, args.payload),
    )
    devices: list = []
    if args.cell_script:
        with controller.lock:
            devices.append(ProgramScript(controller, Path(args.cell_script).read_text(), Path(args.cell_script).name))
    if args.watchdog_output is not None:
        with controller.lock:
            devices.append(WatchdogRelay(controller, args.watchdog_output, args.watchdog_timeout))
    fieldbus = tuple(name for name in args.fieldbus_inputs.split(",") if name)
    Emulator(args.host, controller, model.controller_major, devices, fieldbus).run()
