"""Which path computes the whole-arm pair geometry and the live step's decision: the compiled core
(``coboguider/kinematics/pair_core.cpp``, built by ``pip install`` where a C++ compiler is present) or the
Python reference (:mod:`coboguider.kinematics.distances`, :mod:`coboguider.monitor.decision`).

Both give the same values (``tests/test_compiled_core.py``: distances, witness points, velocities
to 1e-12 m, the same levels and deciding pairs). The core is used where it is built, and
refused (with a log line; the Python path runs) when it was built for other Pinocchio / coal
versions than the ones running (their C++ ABI), or from another version of ``pair_core.cpp``
than this code calls (:data:`CORE_INTERFACE`), or when ``COBOGUIDER_CORE=python`` asks for
the Python path. :data:`CORE_PATH` says which path runs and :data:`CORE_REASON` why;
``coboguider bench`` and every run summary print them.
"""

from __future__ import annotations

import importlib
import logging
import os
from types import ModuleType

import coal
import pinocchio as pin  # imported first: the core links to the libraries their modules load

from coboguider.config import SafetyConfig
from coboguider.core.stopping import PROGRAM_STOP_DECEL_RAD_S2

log = logging.getLogger(__name__)

CORE_ENV = "COBOGUIDER_CORE"
"""Environment variable: ``python`` runs the Python path even where the core is built."""

CORE_INTERFACE = 9
"""The calls this code makes of the core, as ``pair_core.cpp``'s ``kInterface`` numbers them
(2: ``step`` returns every pair's ``d_ps``; 3: ``set_safety`` takes each body's reaction time;
4: ``step`` returns the slider's ratio and per-pair arrays (n_bodies, n_links), ``live_step`` and
``set_inputs``; 5: ``Safety`` has the HPF's bounds on the body's acceleration; 6: the level filter
over a block, ``level_filter_block``; 7: ``step`` and ``live_step`` take the joints' accelerations and
``Safety`` the HPF's bound on the robot's; 8: the slider's prediction of a link passing the body, and
the module's ``passing_share`` and ``iso_allowed_ahead``; 9: ``passing_shares`` (also the speed
kept towards the body) for ``passing_share``);
a core built from a source with another number
(or none: 1) is refused rather than misread."""


def _load() -> tuple[ModuleType | None, str]:
    """The compiled module (or None) and a sentence saying why."""
    if os.environ.get(CORE_ENV, "").strip().lower() == "python":
        return None, f"{CORE_ENV}=python"
    try:
        pair_core = importlib.import_module("coboguider.kinematics.pair_core")  # built by setup.py
    except ImportError as error:
        return None, f"the compiled core is not built ({error})"
    built = (pair_core.PINOCCHIO_VERSION, pair_core.COAL_VERSION)
    refused = version_mismatch(built, (pin.__version__, coal.__version__)) or interface_mismatch(
        getattr(pair_core, "INTERFACE", 1)
    )
    if refused is not None:
        log.warning("compiled core refused (%s): the Python path runs; reinstall CoboGuider to rebuild it", refused)
        return None, refused
    return pair_core, f"pinocchio {built[0]}, coal {built[1]}"


def version_mismatch(built: tuple[str, str], running: tuple[str, str]) -> str | None:
    """Why a core built for (pinocchio, coal) versions ``built`` must not run with ``running``
    (their C++ ABI may differ: the core would crash or compute on misread objects), or None."""
    if built == running:
        return None
    return "built for pinocchio {} / coal {}, running {} / {}".format(*built, *running)


def interface_mismatch(built: int) -> str | None:
    """Why a core built from a ``pair_core.cpp`` of interface ``built`` must not run with this
    code (its calls take or return other values than :data:`CORE_INTERFACE`'s), or None."""
    if built == CORE_INTERFACE:
        return None
    return f"built from pair_core.cpp interface {built}, this code calls interface {CORE_INTERFACE}"


CORE, CORE_REASON = _load()
CORE_PATH = "python" if CORE is None else "compiled"
"""``compiled`` or ``python``: the path the whole-arm query and the live step take."""


def core_path_line() -> str:
    """One line saying which path runs, for the bench and the run summaries."""
    return f"pair geometry and decision: {CORE_PATH} path ({CORE_REASON})"


def core_safety(safety: SafetyConfig, slider_fixed_s: float | None = None):
    """The core's copy of the safety parameters the decision reads (SI units, as in ``safety``; the
    reaction times are each body's, given with them to ``Core.set_safety``), and with ``slider_fixed_s``
    (s, :attr:`~coboguider.core.stopping.SliderLead.fixed_s`) the slider's prediction."""
    assert CORE is not None
    s, iso = CORE.Safety(), safety.iso
    s.k_r, s.k_h, s.psd_m = safety.k_r, safety.k_h, safety.psd_m
    s.d_hmax_m, s.stale_limit_s = safety.d_hmax_m, safety.stale_limit_s
    s.iso = safety.psd_mode == "iso"
    s.has_fixed_d_ha = safety.fixed_d_ha_m is not None
    s.fixed_d_ha_m = 0.0 if safety.fixed_d_ha_m is None else safety.fixed_d_ha_m
    s.linear_stopping = iso.stopping_model == "linear"
    s.human_speed, s.human_speed_far = iso.human_speed_m_s, iso.human_speed_far_m_s
    s.robot_reaction_time_s, s.monitor_delay_s = iso.robot_reaction_time_s, iso.monitor_delay_s
    s.stopping_time_s, s.stopping_distance_m = iso.stopping_time_s, iso.robot_stopping_distance_m
    s.intrusion_m = iso.intrusion_distance_m
    s.human_uncertainty_m, s.robot_uncertainty_m = iso.human_position_uncertainty_m, iso.robot_position_uncertainty_m
    s.hand_accel, s.hand_start_accel = safety.hand_accel_m_s2, safety.hand_start_accel_m_s2
    s.hand_speed_threshold = safety.hand_speed_threshold_m_s
    s.robot_accel = safety.robot_accel_m_s2
    s.slider_ahead = slider_fixed_s is not None
    s.slider_fixed_s = 0.0 if slider_fixed_s is None else slider_fixed_s
    s.stop_decel_rad_s2 = PROGRAM_STOP_DECEL_RAD_S2
    return s
