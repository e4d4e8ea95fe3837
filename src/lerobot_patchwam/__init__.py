"""PatchWAM: a world-action model with Action-as-Patch, as a LeRobot policy plugin.

Importing this package registers ``--policy.type=patchwam`` and ``--policy.type=patchwam_dual`` with LeRobot.
"""

from .configuration_patchwam import PRESETS, PatchWAMConfig
from .configuration_patchwam_dual import PatchWAMDualConfig
from .sim import envs as _envs  # noqa: F401  (registers --env.type=patchwam_metaworld, ...)

__all__ = ["PRESETS", "PatchWAMConfig", "PatchWAMDualConfig"]
__version__ = "0.1.0"
