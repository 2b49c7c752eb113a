"""Scripts received on the script port (30003), and ur_rtde's ``rtde_control`` script run by hand.

What a real controller does with a script (UR's "Remote Control Via TCP/IP" and URScript
manuals): a program (``def ...: ... end``) sent to the script port replaces the running program,
which stops; a secondary program (``sec ...: ... end``) runs beside it without moving the arm
(here: its ``set_standard_digital_out`` lines, the rest is ignored).

ur_rtde's ``rtde_control`` script (ur_rtde's ``RTDEControlInterface``, which uploads it on
construction) is recognised and its register handshake run here: command id in
``input_int_register_0``, arguments in ``input_double_register_*``, state in
``output_int_register_0`` (1 ready, 2 done). Command ids and their effects follow the script
shipped with ur_rtde 1.6: ``speedStop`` (15) ends a ``speedJ`` (it kills the speed thread, so it
does not stop a ``moveJ``), ``servoStop`` (16) ends a ``servoJ``, ``stopJ``/``stopL`` (34/33) stop
any motion, ``triggerProtectiveStop`` (31) is URScript's ``protective_stop()``. A command id the
emulator does not implement is a runtime error: the script ends, and ur_rtde reports its script
as not running.
"""

from __future__ import annotations

import logging
import re

import numpy as np

from coboguider.emulators.ur_controller.controller import Controller, Motion
from coboguider.emulators.ur_controller.kinematics import UR10_SPEED_LIMITS_RAD_S

log = logging.getLogger(__name__)

CMD_MOVEJ, CMD_SPEEDJ, CMD_SERVOJ, CMD_SPEED_STOP, CMD_SERVO_STOP = 1, 9, 11, 15, 16
CMD_PROTECTIVE_STOP, CMD_STOPL, CMD_STOPJ, CMD_STOP_SCRIPT = 31, 33, 34, 255
SET_OUTPUT = re.compile(r"set_standard_digital_out\(\s*([0-7])\s*,\s*(True|False)\s*\)")
"""URScript's ``set_standard_digital_out(n, b)`` (script manual), the one statement of a secondary
program the emulator runs."""
REALTIME_COMMANDS = {CMD_SPEEDJ, CMD_SERVOJ}
"""Commands the script acknowledges at once (ready again), without a done state."""
IMPLEMENTED = {
    CMD_MOVEJ,
    CMD_SPEEDJ,
    CMD_SERVOJ,
    CMD_SPEED_STOP,
    CMD_SERVO_STOP,
    CMD_PROTECTIVE_STOP,
    CMD_STOPL,
    CMD_STOPJ,
    CMD_STOP_SCRIPT,
}


class RtdeControlScript:
    """The ``rtde_control`` script's register handshake on a :class:`Controller` (lock held)."""

    def __init__(self, c: Controller) -> None:
        self.c = c
        self.reg_offset_int = self.reg_offset_float = 0
        self.executing = False
        self.waiting_for_move = False

    def receive(self, text: str) -> None:
        """A script arrived on the script port."""
        c = self.c
        c.commands_received += 1
        if text.lstrip().startswith("sec "):
            writes = SET_OUTPUT.findall(text)
            log.info(
                "secondary program of %d bytes: runs beside the program (its %d output writes)", len(text), len(writes)
            )
            for n, value in writes:
                c.set_digital_outputs(1 << int(n), (value == "True") << int(n))
            return
        c.start_script()
        if "def rtde_control():" not in text:
            log.warning("script of %d bytes is not ur_rtde's rtde_control: not interpreted, it ends at once", len(text))
            c.end_script("not interpreted by the emulator")
            return
        offsets = [re.search(rf"global reg_offset_{kind}\s*=\s*(\d+)", text) for kind in ("int", "float")]
        self.reg_offset_int, self.reg_offset_float = (int(m.group(1)) if m else 0 for m in offsets)
        self.executing = self.waiting_for_move = False
        c.outputs[f"output_int_register_{2 + self.reg_offset_int}"] = 0
        self._signal(1)
        log.info(
            "rtde_control script running (register offsets int %d, float %d)",
            self.reg_offset_int,
            self.reg_offset_float,
        )

    def _in_int(self, i: int) -> int:
        return int(self.c.inputs.get(f"input_int_register_{i + self.reg_offset_int}", 0))

    def _in_float(self, i: int) -> float:
        return float(self.c.inputs.get(f"input_double_register_{i + self.reg_offset_float}", 0.0))

    def _signal(self, value: int) -> None:
        self.c.outputs[f"output_int_register_{self.reg_offset_int}"] = value

    def on_registers(self) -> None:
        """New input registers arrived: run the handshake."""
        c = self.c
        if not c.script_running or c.script_paused:
            return
        cmd = self._in_int(0)
        if cmd in REALTIME_COMMANDS:
            self.run(cmd)
            self._signal(1)
        elif cmd == 0:
            if self.executing and not self.waiting_for_move:
                self.executing = False
                self._signal(1)
        elif not self.executing:
            self.executing = True
            if self.run(cmd):
                self._signal(2)

    def _move_done(self) -> None:
        if self.c.script_running and self.waiting_for_move:
            self.waiting_for_move = False
            self._signal(2 if self._in_int(0) != 0 else 1)
            self.executing = self._in_int(0) != 0

    def run(self, cmd: int) -> bool:
        """Execute script command ``cmd``; True when it is done now, False when done later."""
        c = self.c
        q6 = np.array([self._in_float(i) for i in range(6)])
        if cmd not in IMPLEMENTED:
            log.error("script command %d is not implemented by the emulator: runtime error, script ended", cmd)
            c.end_script(f"runtime error (command {cmd})")
            return False
        if cmd == CMD_MOVEJ:
            asynchronous = self._in_int(1) == 1
            self.waiting_for_move = not asynchronous
            c.start_movej(q6, self._in_float(6), self._in_float(7), on_done=self._move_done)
            return asynchronous
        if cmd == CMD_SPEEDJ:
            c.motion = Motion(
                "speedj",
                target=np.clip(q6, -UR10_SPEED_LIMITS_RAD_S, UR10_SPEED_LIMITS_RAD_S),
                accel_rad_s2=max(self._in_float(6), 1e-3),
            )
        elif cmd == CMD_SERVOJ:
            c.motion = Motion("servoj", target=q6, lookahead_s=max(self._in_float(9), 1.0 / c.frequency_hz))
        elif cmd in (CMD_SPEED_STOP, CMD_SERVO_STOP):
            mode = "speedj" if cmd == CMD_SPEED_STOP else "servoj"
            if c.motion.kind == mode:
                c.stop_joints(max(self._in_float(0), 0.1))
            else:
                log.warning("script command %d ends a %s: no effect on a %s", cmd, mode, c.motion.kind)
        elif cmd in (CMD_STOPJ, CMD_STOPL):
            self.waiting_for_move = False
            c.stop_joints(max(self._in_float(0), 0.1))
        elif cmd == CMD_PROTECTIVE_STOP:
            c.protective_stop()
            c.motion = Motion("stop", decel_rad_s2=c.safety_stop_decel_rad_s2())
        elif cmd == CMD_STOP_SCRIPT:
            c.end_script("stopped by the client")
            return False
        return True
