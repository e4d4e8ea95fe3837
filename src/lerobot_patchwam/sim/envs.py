"""Env types this package registers with LeRobot (``--env.type=...``).

Only configurations live here, so that importing the plugin stays cheap; each simulator is imported
when its envs are created.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig, _make_vec_env_cls
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE


@EnvConfig.register_subclass("patchwam_metaworld")
@dataclass
class PatchWAMMetaworldEnvConfig(EnvConfig):
    """MetaWorld with a chosen render size and cheap rendering (see the module docstring)."""

    task: str = "drawer-open-v3"
    fps: int = 80
    episode_length: int = 200
    observation_height: int = 128
    observation_width: int = 128
    cheap_render: bool = True
    obs_type: str = "pixels_agent_pos"
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "pixels": OBS_IMAGE}
    )

    def __post_init__(self):
        self.features["pixels"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
        )
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(4,))

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "cheap_render": self.cheap_render,
            "max_episode_steps": self.episode_length,
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        from .metaworld import CheapMetaworldEnv, check_task

        env_cls = _make_vec_env_cls(use_async_envs, n_envs)
        tasks = [check_task(t.strip()) for t in self.task.split(",") if t.strip()]
        kwargs = self.gym_kwargs
        return {
            "metaworld": {
                i: env_cls([(lambda t=task: CheapMetaworldEnv(t, **kwargs)) for _ in range(n_envs)])
                for i, task in enumerate(tasks)
            }
        }
