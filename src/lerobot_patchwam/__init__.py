"""PatchWAM: a world-action model with Action-as-Patch, as a LeRobot policy plugin.

Importing this package registers ``--policy.type=patchwam`` and ``--policy.type=patchwam_dual`` and
the env types ``--env.type=patchwam_metaworld`` and ``--env.type=patchwam_fetch`` and the simulated
robot ``--robot.type=patchwam_metaworld`` and the learning-rate schedule
``--scheduler.type=wall_clock_cosine`` with LeRobot. It imports configurations only (no model
code, no simulator) and changes nothing in the process.
"""

from .patchwam.configuration_patchwam import PatchWAMConfig
from .patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from .presets import PRESETS
from .sim import config_metaworld_robot as _robot  # noqa: F401  (registers the robot type)
from .sim import envs as _envs  # noqa: F401  (registers the env types)
from .training import schedule as _schedule  # noqa: F401  (registers the wall-clock schedule)

__all__ = ["PRESETS", "PatchWAMConfig", "PatchWAMDualConfig"]
__version__ = "0.1.0"
