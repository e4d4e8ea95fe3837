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

from .outcomes import EpisodeOutcomes
from .rendering import NamedCameras, make_cheap, parse_cameras, prepare_offscreen_rendering, require_simulator

require_simulator("metaworld", "The MetaWorld env")
prepare_offscreen_rendering()  # before MuJoCo is imported

import metaworld  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from lerobot.envs.metaworld import TASK_POLICY_MAPPING, MetaworldEnv  # noqa: E402

# MetaWorld's cameras (its robot model, ``xyz_base.xml``): the scene views and two on the gripper.
CAMERAS = ("corner", "corner2", "corner3", "topview", "behindGripper", "gripperPOV")


# Scenes in which two MT10 tasks that share an object can both be done: the drawer half open (open
# pulls it out to 0.2, close pushes it in from 0.15) or the window half open (0 to 0.2 and back).
# Told either task's instruction there, a policy that follows its instruction does the told task.
HALFWAY = {
    "drawer-open-v3": ("drawer", -0.1),
    "drawer-close-v3": ("drawer", -0.1),
    "window-open-v3": ("window_slide", 0.1),
    "window-close-v3": ("window_slide", 0.1),
}


def _start_halfway(env, task: str) -> np.ndarray:
    """Move the task's drawer or window to ``HALFWAY`` after MetaWorld's reset; the new observation
    (its previous-frame half as MetaWorld's reset writes it)."""
    import mujoco

    joint, position = HALFWAY[task]
    if joint == "drawer":
        qpos, qvel = env.data.qpos.flat.copy(), env.data.qvel.flat.copy()
        qpos[9] = position  # the drawer's slide, as MetaWorld's drawer tasks set it
        env.set_state(qpos, qvel)
    else:
        env.data.joint(joint).qpos = position
        mujoco.mj_forward(env.model, env.data)
    obs = env._get_obs()
    env._prev_obs = obs[:18].copy()
    obs[18:36] = env._prev_obs
    return obs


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
    ``outcomes_path`` appends each seeded episode's grasp and lift to a file (:mod:`.outcomes`);
    ``cameras`` renders several cameras (``observation["pixels"]`` then maps each name to its
    image); ``start_halfway`` starts the drawer or window tasks with it half open (``HALFWAY``);
    ``upsample`` renders each camera at the observation size divided by it and enlarges the image
    back (each pixel repeated): a larger input carrying no more detail, for a policy whose network
    downsamples too far at the rendered size (ACT's ResNet-18 ends at 2x2 on 64x64 frames).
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
        outcomes_path: str = "",
        cameras: str = "",
        start_halfway: bool = False,
        upsample: int = 1,
        **_,
    ):
        if upsample < 1 or observation_height % upsample or observation_width % upsample:
            raise ValueError(
                f"`upsample` {upsample}: it must be a whole number of at least 1 that divides the "
                f"observation size ({observation_height}x{observation_width})."
            )
        self.upsample = upsample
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
        self._outcomes = EpisodeOutcomes(outcomes_path, self.task)
        self._stepping = False
        if start_halfway and self.task not in HALFWAY:
            raise ValueError(
                f"`start_halfway` starts a drawer or window half open; {self.task} has neither. "
                f"It applies to {', '.join(HALFWAY)}."
            )
        self.start_halfway = start_halfway
        self.cameras = parse_cameras(cameras, CAMERAS, "MetaWorld")
        # besides corner2, at the rendered size
        self._extra = NamedCameras(observation_height // upsample, observation_width // upsample)
        if self.cameras:
            box = spaces.Box(0, 255, (observation_height, observation_width, 3), np.uint8)
            self.observation_space = spaces.Dict(
                {
                    "pixels": spaces.Dict(dict.fromkeys(self.cameras, box)),
                    "agent_pos": self.observation_space["agent_pos"],
                }
            )

    def _ensure_env(self) -> None:
        if self._env is not None:
            return
        mt1 = _benchmark(self._env_name)
        env = mt1.train_classes[self._env_name](
            render_mode="rgb_array",
            camera_name=self.camera_name,
            width=self.observation_width // self.upsample,
            height=self.observation_height // self.upsample,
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
        self._outcomes.observe(raw_obs[4:7])  # the task's first object
        obs = super()._format_raw_obs(raw_obs)
        if self.cameras:  # LeRobot's corner2 image, the others rendered beside it
            obs["pixels"] = {
                name: obs["pixels"]
                if name == "corner2"
                else self._extra.render(self._env.model, self._env.data, name)
                for name in self.cameras
            }
            obs["pixels"] = {name: self._enlarged(image) for name, image in obs["pixels"].items()}
            self._frame = obs["pixels"][self.cameras[0]]
        else:
            obs["pixels"] = self._enlarged(obs["pixels"])
            self._frame = obs["pixels"]  # LeRobot's render() draws this same image again
        return obs

    def _enlarged(self, image: np.ndarray) -> np.ndarray:
        k = self.upsample
        return image if k == 1 else image.repeat(k, axis=0).repeat(k, axis=1)

    def reset(self, seed: int | None = None, **kwargs):
        if self._stepping:  # LeRobot's step resets the env after a success; that episode ends in step()
            self._outcomes.pause()
            return self._reset(seed, **kwargs)
        self._outcomes.finish()
        observation, info = self._reset(seed, **kwargs)
        self._outcomes.start(seed, self._raw_obs[4:7])
        return observation, info

    def _reset(self, seed: int | None, **kwargs):
        observation, info = super().reset(seed=seed, **kwargs)
        if self.start_halfway:
            observation = self._format_raw_obs(_start_halfway(self._env, self.task))
        return observation, info

    def step(self, action: np.ndarray):
        self._stepping = True
        try:
            observation, reward, terminated, truncated, info = super().step(action)
        finally:
            self._stepping = False
        self._outcomes.step(info["is_success"], info.get("grasp_success", 0.0) > 0)
        if terminated:
            self._outcomes.finish()
        return observation, reward, terminated, truncated, info

    def close(self) -> None:
        self._outcomes.finish()
        self._extra.close()
        super().close()

    def render(self) -> np.ndarray:
        """The frame of the last observation: LeRobot's ``render()`` and observation draw the same
        camera at the same size with the same flip, and ``lerobot-eval`` renders every step of the
        episodes it writes videos of, which would otherwise draw each of those frames twice."""
        return self._frame.copy() if self._frame is not None else super().render()

    def expert_action(self) -> np.ndarray:
        return np.clip(self.expert_policy.get_action(self._raw_obs), -1, 1).astype(np.float32)
