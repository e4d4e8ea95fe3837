"""gymnasium-robotics Fetch tasks (Reach, Push, PickAndPlace) with LeRobot's observation layout.

The env renders one camera that frames the table, the object and the goal marker, and returns
``{"pixels": HxWx3 uint8, "agent_pos": [gripper x, y, z, finger opening]}``, 4-d actions in
[-1, 1] (gripper displacement and finger command), ``is_success`` in ``info`` and a task
description; episodes last 50 steps. ``expert_action()`` is a scripted expert that reads the
gripper and object positions and the goal from the full observation. ``outcomes_path`` appends each
seeded episode's grasp (the block lifted) and lift to a file (:mod:`.outcomes`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .outcomes import LIFT_M, EpisodeOutcomes
from .rendering import NamedCameras, make_cheap, parse_cameras, prepare_offscreen_rendering, require_simulator

FETCH_IDS = {
    "FetchReach": "FetchReach-v4",
    "FetchPush": "FetchPush-v4",
    "FetchPickAndPlace": "FetchPickAndPlace-v4",
}
DESCRIPTIONS = {
    "FetchReach": "Move the gripper to the red target",
    "FetchPush": "Push the block to the red target",
    "FetchPickAndPlace": "Pick up the block and place it at the red target",
}
# A camera in front of the robot, looking down at the table (the object's and goal's range).
CAMERA = {"distance": 1.1, "azimuth": 180.0, "elevation": -45.0, "lookat": np.array([1.3, 0.75, 0.45])}
# "front" (the camera above, the env's default view) and the cameras of Fetch's robot model.
CAMERAS = ("front", "gripper_camera_rgb", "head_camera_rgb", "external_camera_0")


def check_task(task: str) -> str:
    if task not in FETCH_IDS:
        raise ValueError(f"Unknown Fetch task {task!r}. Valid tasks: {', '.join(FETCH_IDS)}.")
    return task


class FetchEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str,
        observation_height: int = 128,
        observation_width: int = 128,
        cheap_render: bool = True,
        max_episode_steps: int = 50,
        task_description_override: str = "",
        outcomes_path: str = "",
        cameras: str = "",
        **_: Any,
    ):
        require_simulator("gymnasium_robotics", "The Fetch env")
        prepare_offscreen_rendering()  # before MuJoCo is imported
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        self.task = check_task(task)
        self.task_description = task_description_override or DESCRIPTIONS[task]
        self._env = gym.make(
            FETCH_IDS[task],
            render_mode="rgb_array",
            width=observation_width,
            height=observation_height,
            max_episode_steps=max_episode_steps,
            default_camera_config=CAMERA,
        )
        if cheap_render:
            make_cheap(self._env.unwrapped.model)
        self._max_episode_steps = max_episode_steps
        self.cameras = parse_cameras(cameras, CAMERAS, "Fetch")
        self._extra = NamedCameras(observation_height, observation_width)  # besides "front"
        box = spaces.Box(0, 255, (observation_height, observation_width, 3), np.uint8)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict(dict.fromkeys(self.cameras, box)) if self.cameras else box,
                "agent_pos": spaces.Box(-10.0, 10.0, (4,), np.float64),
            }
        )
        self.action_space = spaces.Box(-1, 1, (4,), np.float32)
        self._raw = None
        self._frame = None  # the last observation's image, which render() returns
        self._phase = 0
        self._outcomes = EpisodeOutcomes(outcomes_path, self.task)

    def _object(self) -> np.ndarray | None:
        """The block's position (Reach has none)."""
        return None if self.task == "FetchReach" else self._raw["observation"][3:6]

    def _format(self, raw: dict) -> dict:
        self._raw = raw
        self._outcomes.observe(self._object())
        o = raw["observation"]
        fingers = o[3:5] if self.task == "FetchReach" else o[9:11]  # Reach has no object entries
        agent_pos = np.concatenate([o[:3], [fingers.sum()]])
        front = self._env.render().copy()
        if not self.cameras:
            self._frame = front
            return {"pixels": front.copy(), "agent_pos": agent_pos}
        env = self._env.unwrapped
        pixels = {
            name: front if name == "front" else self._extra.render(env.model, env.data, name)
            for name in self.cameras
        }
        self._frame = pixels[self.cameras[0]]
        return {"pixels": pixels, "agent_pos": agent_pos}

    def reset(self, seed: int | None = None, **kwargs):
        super().reset(seed=seed)
        self._outcomes.finish()
        raw, _ = self._env.reset(seed=seed)
        self._phase = 0
        observation = self._format(raw)
        self._outcomes.start(seed, self._object())
        return observation, {"is_success": False}

    def step(self, action: np.ndarray):
        raw, reward, terminated, truncated, info = self._env.step(np.asarray(action, dtype=np.float32))
        success = bool(info.get("is_success", 0.0))
        info = {"is_success": success, "task": self.task}
        obs = self._format(raw)
        start, block = self._outcomes.start_height, self._object()
        self._outcomes.step(success, start is not None and block is not None and block[2] - start >= LIFT_M)
        terminated = terminated or success
        if terminated or truncated:
            info["final_info"] = {"task": self.task, "is_success": success}
            self._outcomes.finish()
        return obs, float(reward), terminated, truncated, info

    def render(self) -> np.ndarray:
        """The frame of the last observation (the same camera and size, so the same image):
        ``lerobot-eval`` renders every step of the episodes it writes videos of, which would
        otherwise draw each of those frames twice."""
        return self._frame.copy() if self._frame is not None else self._env.render()

    def close(self) -> None:
        self._outcomes.finish()
        self._extra.close()
        self._env.close()

    # ---- scripted experts --------------------------------------------------------------------
    def expert_action(self) -> np.ndarray:
        o, goal = self._raw["observation"], self._raw["desired_goal"]
        grip = o[:3]
        if self.task == "FetchReach":
            return _toward(grip, goal, 1.0)
        obj = o[3:6]
        if self.task == "FetchPush":
            return self._push(grip, obj, goal)
        return self._pick_and_place(grip, obj, goal, fingers=o[9] + o[10])

    def _push(self, grip, obj, goal):
        direction = goal[:2] - obj[:2]
        direction = direction / (np.linalg.norm(direction) + 1e-8)
        behind = np.array([*(obj[:2] - 0.07 * direction), obj[2]])
        if self._phase == 0:  # well above the spot behind the block (lower, it would be knocked off)
            if np.linalg.norm(grip[:2] - behind[:2]) < 0.01:
                self._phase = 1
            return _toward(grip, behind + [0, 0, 0.1], -1.0)
        if self._phase == 1:  # down to the block's height
            if abs(grip[2] - behind[2]) < 0.01:
                self._phase = 2
            return _toward(grip, behind, -1.0)
        # push through the block toward the goal, re-aligning if the block slid sideways
        if np.linalg.norm(grip[:2] - (obj[:2] - 0.05 * direction)) > 0.05:
            self._phase = 0
        return _toward(grip, np.array([*(goal[:2] - 0.04 * direction), behind[2]]), -1.0, gain=6.0)

    def _pick_and_place(self, grip, obj, goal, fingers):
        above = obj + [0, 0, 0.05]
        if self._phase == 0:  # open, above the block
            if np.linalg.norm(grip[:2] - obj[:2]) < 0.008:
                self._phase = 1
            return _toward(grip, above, 1.0)
        if self._phase == 1:  # descend around it
            if abs(grip[2] - obj[2]) < 0.006:
                self._phase = 2
            return _toward(grip, obj, 1.0)
        if self._phase == 2:  # close
            if fingers < 0.055:
                self._phase = 3
            return np.array([0, 0, 0, -1.0], dtype=np.float32)
        return _toward(grip, goal, -1.0)  # carry it to the goal


def _toward(pos, target, gripper: float, gain: float = 10.0) -> np.ndarray:
    delta = np.clip(gain * (np.asarray(target) - pos), -1, 1)
    return np.array([*delta, gripper], dtype=np.float32)
