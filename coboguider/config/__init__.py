"""Cell configuration: safety parameters, robot, tool, tracked body parts and hardware links.

The configuration is a TOML file (see ``models/ur10_cell.toml``, which spells out every
default with its source). :func:`load_config` validates it strictly: a missing safety key,
an unknown key, a wrong type, a negative distance, a NaN or an unknown link name is a
:class:`ConfigError` naming the key. All values are SI (m, s, m/s, rad).

Modules: :mod:`~coboguider.config.schema` (the dataclasses, link names and choices),
:mod:`~coboguider.config.load` (TOML -> dataclasses), :mod:`~coboguider.config.validate`
(ranges and cross-field rules), :mod:`~coboguider.config.shipped` (the shipped ``models/*.toml``,
generated from the dataclasses), :mod:`~coboguider.config.toml_lines` (a TOML file edited line by
line, comments kept).
"""

from coboguider.config.load import DEFAULT_CONFIG_PATH, MODELS_DIR, config_from_dict, load_config, parse_config
from coboguider.config.schema import (
    PAPER_BODY_PARTS,
    TCP_LINK,
    TOOL_LINK,
    UR10_LINKS,
    BodyPart,
    BodyShape,
    CellConfig,
    ConfigError,
    HapticConfig,
    HeartbeatConfig,
    LiveConfig,
    MocapConfig,
    OnLost,
    PsdMode,
    Reaction,
    RobotConfig,
    SafetyConfig,
    ToolShape,
    ToolShapeKind,
    Worker,
)
from coboguider.config.validate import check_choice, validate
from coboguider.core.field import IsoSeparation  # the type of SafetyConfig.iso

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "MODELS_DIR",
    "TCP_LINK",
    "TOOL_LINK",
    "UR10_LINKS",
    "BodyPart",
    "BodyShape",
    "CellConfig",
    "PAPER_BODY_PARTS",
    "Worker",
    "ConfigError",
    "HapticConfig",
    "HeartbeatConfig",
    "IsoSeparation",
    "LiveConfig",
    "MocapConfig",
    "OnLost",
    "PsdMode",
    "Reaction",
    "RobotConfig",
    "SafetyConfig",
    "ToolShape",
    "ToolShapeKind",
    "check_choice",
    "config_from_dict",
    "load_config",
    "parse_config",
    "validate",
]
