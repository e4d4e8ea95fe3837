"""The robot type this package registers with LeRobot: ``--robot.type=patchwam_metaworld``.

MetaWorld behind LeRobot's ``Robot`` interface, so that ``lerobot-rollout`` and LeRobot's async
inference (``RobotClient``) run a policy with no hardware. Only the configuration lives here, so
that importing the plugin stays cheap; LeRobot's ``make_robot_from_config`` finds the robot class
by its naming rule (``PatchWAMMetaworldRobotConfig`` in ``config_metaworld_robot`` ->
``PatchWAMMetaworldRobot`` in ``metaworld_robot``), and MetaWorld is imported on ``connect``.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig

# MetaWorld's own episode limit: its envs refuse to step further.
METAWORLD_MAX_PATH_LENGTH = 500


@RobotConfig.register_subclass("patchwam_metaworld")
@dataclass(kw_only=True)
class PatchWAMMetaworldRobotConfig(RobotConfig):
    """The simulated robot: the env of ``--env.type=patchwam_metaworld`` with LeRobot's robot
    conventions (see :class:`~lerobot_patchwam.sim.metaworld_robot.PatchWAMMetaworldRobot`)."""

    # The MetaWorld task (scene and success test), as the env type's `--env.task`.
    task: str = "drawer-open-v3"
    # Size of the `corner2` camera frame; the policy resizes whatever it gets to its training size.
    observation_height: int = 128
    observation_width: int = 128
    # No shadows, no multisampling, no reflections (about 8 ms a step at 128x128).
    cheap_render: bool = True
    # Steps after which an episode is cut and the scene reset (MetaWorld allows at most 500).
    episode_length: int = 200
    # Seed of the first episode's scene; each reset takes the next one (None: unseeded).
    seed: int | None = 0

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.episode_length <= METAWORLD_MAX_PATH_LENGTH:
            raise ValueError(
                f"`--robot.episode_length` must be between 1 and {METAWORLD_MAX_PATH_LENGTH} (MetaWorld's "
                f"own limit), got {self.episode_length}."
            )
        if self.observation_height < 1 or self.observation_width < 1:
            raise ValueError(
                "`--robot.observation_height` and `--robot.observation_width` must be positive, got "
                f"{self.observation_height}x{self.observation_width}."
            )
