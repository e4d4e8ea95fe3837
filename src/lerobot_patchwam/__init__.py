"""PatchWAM: a world-action model with Action-as-Patch, as a LeRobot policy plugin.

Importing this package registers ``--policy.type=patchwam`` with LeRobot.
"""

from .configuration_patchwam import PRESETS, PatchWAMConfig
from .sim import envs as _envs  # noqa: F401  (registers --env.type=patchwam_metaworld, ...)

__all__ = ["PRESETS", "PatchWAMConfig"]
__version__ = "0.1.0"
