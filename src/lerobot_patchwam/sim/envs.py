"""Env types this package registers with LeRobot: ``--env.type=patchwam_metaworld`` and
``--env.type=patchwam_fetch``.

Only configurations live here, so that importing the plugin stays cheap; each simulator is
imported when its envs are created. Both keep LeRobot's MetaWorld conventions: the camera as
``observation.image``, a 4-d ``agent_pos`` as ``observation.state``, 4-d actions, ``is_success``,
and a natural-language ``task_description``.

``--env.task_description_override="..."`` gives every episode that instruction instead of its task's
own description (the scene and the success test stay the task's): the "wrong instruction"
evaluation of a language-conditioned policy.

``--env.outcomes_path=FILE`` appends one JSON line per episode with what ``lerobot-eval`` does not
keep: whether the object was grasped and how far it was lifted (:mod:`lerobot_patchwam.sim.outcomes`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig, _make_vec_env_cls
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_IMAGES, OBS_STATE


@dataclass
class _PixelsAgentPosEnvConfig(EnvConfig):
    task: str = ""
    fps: int = 80
    episode_length: int = 200
    observation_height: int = 128
    observation_width: int = 128
    cheap_render: bool = True  # no shadows, no multisampling, no reflections
    task_description_override: str = ""  # when set, the instruction every episode gets
    outcomes_path: str = ""  # when set, each seeded episode's grasp and lift goes there (sim/outcomes.py)
    # comma-separated cameras, each as `observation.images.<name>` (MetaWorld: "corner2,gripperPOV",
    # the scene and a view from the gripper; Fetch: "front,gripper_camera_rgb"); "" gives the one
    # default camera as `observation.image`
    cameras: str = ""
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "pixels": OBS_IMAGE}
    )

    def __post_init__(self):
        pixels = PolicyFeature(
            type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
        )
        names = [c.strip() for c in self.cameras.split(",") if c.strip()]
        if names:  # LeRobot's multi-camera envs: observation["pixels"][name] -> observation.images.<name>
            self.features_map.pop("pixels", None)
            for name in names:
                self.features[f"pixels/{name}"] = pixels
                self.features_map[f"pixels/{name}"] = f"{OBS_IMAGES}.{name}"
        else:
            self.features["pixels"] = pixels
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(4,))

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "cheap_render": self.cheap_render,
            "max_episode_steps": self.episode_length,
            "task_description_override": self.task_description_override,
            "outcomes_path": self.outcomes_path,
            "cameras": self.cameras,
        }

    def env_class(self):
        raise NotImplementedError

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        env_cls, sim_env = _make_vec_env_cls(use_async_envs, n_envs), self.env_class()
        tasks = [t.strip() for t in self.task.split(",") if t.strip()]
        kwargs = self.gym_kwargs
        return {
            self.type: {
                i: env_cls([(lambda t=task: sim_env(t, **kwargs)) for _ in range(n_envs)])
                for i, task in enumerate(tasks)
            }
        }


@EnvConfig.register_subclass("patchwam_metaworld")
@dataclass
class PatchWAMMetaworldEnvConfig(_PixelsAgentPosEnvConfig):
    """MetaWorld with a chosen render size and cheap rendering (about 8 ms a step at 128x128)."""

    task: str = "drawer-open-v3"
    fps: int = 80
    episode_length: int = 200
    # the drawer or window tasks of MT10 start half open, so that opening and closing can both be
    # done: the told-task check (sim/metaworld.py, HALFWAY)
    start_halfway: bool = False
    # render each camera at the observation size divided by this and enlarge it back (each pixel
    # repeated): a larger input with no more detail (sim/metaworld.py)
    upsample: int = 1

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return super().gym_kwargs | {"start_halfway": self.start_halfway, "upsample": self.upsample}

    def env_class(self):
        from .metaworld import CheapMetaworldEnv

        return CheapMetaworldEnv


@EnvConfig.register_subclass("patchwam_fetch")
@dataclass
class PatchWAMFetchEnvConfig(_PixelsAgentPosEnvConfig):
    """gymnasium-robotics Fetch (FetchReach, FetchPush, FetchPickAndPlace); 50-step episodes."""

    task: str = "FetchPickAndPlace"
    fps: int = 25
    episode_length: int = 50

    def env_class(self):
        from .fetch import FetchEnv

        return FetchEnv
