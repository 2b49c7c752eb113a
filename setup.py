"""The optional compiled core (coboguider/kinematics/pair_core.cpp; everything else is in pyproject.toml).

The extension is ``optional``: where it cannot be built (no C++ compiler, no pybind11 or Pinocchio
headers in the build environment) setuptools prints a warning, the install goes on and CoboGuider
runs its Python path (``coboguider.kinematics.compiled`` says which path runs, and why);
``COBOGUIDER_BUILD_CORE=0`` skips it on purpose.
It is built against the headers and libraries of the ``libpinocchio`` / ``libcoal`` wheels that the
build environment holds (pinned in ``[build-system] requires`` to the versions the runtime pins) and
links to the ones Pinocchio's own Python module has loaded by the time it is imported.
"""

from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, setup


def _cmeel_prefix() -> Path | None:
    """The ``cmeel.prefix`` folder of the build environment's Pinocchio wheels, or None."""
    for entry in [*sys.path, sysconfig.get_paths()["platlib"]]:
        prefix = Path(entry) / "cmeel.prefix"
        if (prefix / "include" / "pinocchio").is_dir():
            return prefix
    return None


def _extensions() -> list[Extension]:
    if os.environ.get("COBOGUIDER_BUILD_CORE", "1") == "0":
        print("coboguider: COBOGUIDER_BUILD_CORE=0: the compiled core is not built", file=sys.stderr)
        return []
    prefix = _cmeel_prefix()
    try:
        import pybind11
    except ImportError:
        print("coboguider: pybind11 is not installed: the compiled core is not built", file=sys.stderr)
        return []
    if prefix is None:
        print("coboguider: no Pinocchio headers (cmeel.prefix): the compiled core is not built", file=sys.stderr)
        return []
    include, lib = prefix / "include", prefix / "lib"
    python = f"boost_python{sys.version_info.major}{sys.version_info.minor}"
    return [
        Extension(
            "coboguider.kinematics.pair_core",
            ["coboguider/kinematics/pair_core.cpp"],
            include_dirs=[pybind11.get_include(), str(include), str(include / "eigen3")],
            library_dirs=[str(lib)],
            libraries=["pinocchio_collision", "pinocchio_default", "coal", python],
            # the definitions Pinocchio's and coal's CMake targets give their users
            define_macros=[
                ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
                ("PINOCCHIO_WITH_COLLISION", None),
                ("PINOCCHIO_WITH_HPP_FCL", None),
                ("BOOST_MPL_LIMIT_LIST_SIZE", "30"),
                ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None),
                ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                ("COAL_HAS_OCTOMAP", None),
                ("COAL_HAVE_OCTOMAP", None),
                ("OCTOMAP_MAJOR_VERSION", "1"),
                ("OCTOMAP_MINOR_VERSION", "10"),
                ("OCTOMAP_PATCH_VERSION", "0"),
            ],
            # no fused multiply-adds: the core does the Python reference's arithmetic operation by operation
            extra_compile_args=["-std=c++17", "-O2", "-g0", "-fvisibility=hidden", "-w", "-ffp-contract=off"],
            # an installed copy finds the wheels' libraries beside it; an editable one gets them
            # from the process (Pinocchio's module loads them first: coboguider.kinematics.compiled)
            runtime_library_dirs=["$ORIGIN/../../cmeel.prefix/lib"],
            language="c++",
            optional=True,
        )
    ]


setup(ext_modules=_extensions())
