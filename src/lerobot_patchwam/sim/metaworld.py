"""MetaWorld at laptop cost: the env behind ``--env.type=patchwam_metaworld``.

LeRobot's stock ``--env.type=metaworld`` renders 480x480 with shadows and 4x multisampling, about
140-250 ms a step on a CPU. This env type keeps LeRobot's MetaWorld conventions (the ``corner2``
camera as ``observation.image``, the 4-d hand-and-gripper ``agent_pos`` as ``observation.state``,
4-d actions, ``is_success``, the task description as the instruction) and adds the render size, a
cheap-render switch (no shadows, no multisampling, no reflections: about 8 ms a step at 128x128)
and the episode length. A policy trained on its data evaluates on the stock env as well: PatchWAM
resizes whatever image it gets.
"""

from __future__ import annotations

import functools

from .rendering import make_cheap, prepare_offscreen_rendering, require_simulator

require_simulator("metaworld", "The MetaWorld env")
prepare_offscreen_rendering()  # before MuJoCo is imported

import metaworld  # noqa: E402
import numpy as np  # noqa: E402
from lerobot.envs.metaworld import TASK_POLICY_MAPPING, MetaworldEnv  # noqa: E402


def metaworld_tasks() -> list[str]:
    return sorted(TASK_POLICY_MAPPING)


def check_task(task: str) -> str:
    task = task.removeprefix("metaworld-")
    tasks = metaworld_tasks()
    if task not in tasks:
        raise ValueError(f"Unknown MetaWorld task {task!r}. Valid tasks: {', '.join(tasks)}.")
    return task


@functools.cache
def _benchmark(task: str):
    """MetaWorld's MT1 benchmark of ``task`` (seed 42, as LeRobot's env), built once a process:
    building it takes about a second, and the envs of one vector env (ten in an evaluation batch)
    each built their own. It holds only the task's class and its sampled task data, which
    ``set_task`` copies into each env."""
    return metaworld.MT1(task, seed=42)


class CheapMetaworldEnv(MetaworldEnv):
    """LeRobot's ``MetaworldEnv`` with a chosen render size, cheap rendering and episode length.

    The instruction is LeRobot's description of the task unless ``task_description_override``
    gives another. Also exposes ``expert_action()``, the task's scripted MetaWorld expert on the current full state.
    """

    def __init__(
        self,
        task: str,
        observation_height: int = 128,
        observation_width: int = 128,
        cheap_render: bool = True,
        max_episode_steps: int = 200,
        obs_type: str = "pixels_agent_pos",
        render_mode: str = "rgb_array",
        task_description_override: str = "",
        **_,
    ):
        super().__init__(
            task=check_task(task),
            obs_type=obs_type,
            render_mode=render_mode,
            observation_height=observation_height,
            observation_width=observation_width,
        )
        self.cheap_render = cheap_render
        self._max_episode_steps = max_episode_steps
        self._raw_obs = None
        self._frame = None  # the last observation's image, which render() returns
        if task_description_override:  # the scene stays the task's; the instruction changes
            self.task_description = task_description_override

    def _ensure_env(self) -> None:
        if self._env is not None:
            return
        mt1 = _benchmark(self._env_name)
        env = mt1.train_classes[self._env_name](
            render_mode="rgb_array",
            camera_name=self.camera_name,
            width=self.observation_width,
            height=self.observation_height,
        )
        env.set_task(mt1.train_tasks[0])
        if self.camera_name == "corner2":
            env.model.cam_pos[2] = [0.75, 0.075, 0.7]  # as LeRobot's MetaworldEnv
        if self.cheap_render:
            make_cheap(env.model)
        env.reset()
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
        self._env = env

    def _format_raw_obs(self, raw_obs: np.ndarray):
        self._raw_obs = raw_obs
        obs = super()._format_raw_obs(raw_obs)
        self._frame = obs["pixels"]  # LeRobot's render() draws this same image again
        return obs

    def render(self) -> np.ndarray:
        """The frame of the last observation: LeRobot's ``render()`` and observation draw the same
        camera at the same size with the same flip, and ``lerobot-eval`` renders every step of the
        episodes it writes videos of, which would otherwise draw each of those frames twice."""
        return self._frame.copy() if self._frame is not None else super().render()

    def expert_action(self) -> np.ndarray:
        return np.clip(self.expert_policy.get_action(self._raw_obs), -1, 1).astype(np.float32)
