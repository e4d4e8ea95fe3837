"""A scripted expert for LIBERO-Object ("pick up the X and place it in the basket"), written on the
simulator's privileged object poses, acting through LIBERO's own controller: LeRobot's ``libero``
env (OSC_POSE, 7-d delta end-effector and gripper actions at 20 Hz, the same action space as
``HuggingFaceVLA/libero``).

``LiberoExpertEnv`` is what ``patchwam-record --task libero_object[/N]`` records from: LeRobot's
LIBERO env with ``expert_action()`` and the recorder's observation layout, frames and state as
LeRobot's LIBERO processor gives them to a policy (both views rotated 180 degrees, the 8-d state
``eef pos, eef axis-angle, gripper qpos``), so a dataset recorded here has the features and names of
``HuggingFaceVLA/libero`` (``observation.images.image``, ``observation.images.image2``,
``observation.state``, ``action``). Scenes are drawn by LIBERO's own placement sampler from the
seed (``init_states=False``), not from the 50 fixed initial states its evaluation uses, so a policy
is never evaluated on a layout it was shown.

The expert: above the object, down to it, close, lift, over the basket, open (the object drops in);
each phase a proportional move of the end effector to a waypoint, the orientation held. The grasp
point is the centre of the object's collision geometry, raised where the object is taller than the
fingers so the palm stays above its top (the palm meets a bottle's top 3.5 cm above the grip site,
and pushing on it slid the hand off the salad dressing); a flat box (1.7 cm) is reached to within
6 mm, since a 1 cm tolerance left the pads above it. The gripper keeps its yaw: LIBERO-Object's
sampler places every box with its short side across the fingers, so none needs turning.
"""

from __future__ import annotations

import re

import numpy as np
from lerobot.utils.constants import OBS_IMAGES, OBS_STATE

from .libero import SUITES, require_libero

SUITE_TASKS = dict.fromkeys(SUITES, 10)  # every suite of the paper's Table 1 has ten tasks
EXPERT_SUITES = ("libero_object",)  # the suites the scripted expert solves
TASK_PATTERN = re.compile(rf"^({'|'.join(SUITES)})/(\d+)$")
FPS, STATE_DIM, ACTION_DIM, MAX_STEPS = 20, 8, 7, 280  # LeRobot's step limit for libero_object
OPEN, CLOSE = -1.0, 1.0
GAIN = 1.0 / 0.05  # a 5 cm error is a full-scale action (OSC_POSE's output_max)
LIFT = 0.30  # the height of the hand above the basket's base while carrying and at release (m)
REACHED, PHASE_STEPS = 0.01, 120  # a waypoint is reached within 1 cm; a phase gives up after 120 steps
GRASP_REACHED = 0.006  # the grasp point within 6 mm (a flat box is 1.7 cm tall)
PALM = 0.03  # the grip site at most this far below an object's top (the palm sits 3.5 cm above it)
CORNERS = (
    np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
)  # a box's 8 corners, in half-sizes


def parse_task(task: str) -> tuple[str, int]:
    """``"libero_object/3"`` -> ``("libero_object", 3)``; a clear error otherwise."""
    m = TASK_PATTERN.match(task)
    if not m or int(m.group(2)) >= SUITE_TASKS[m.group(1)]:
        raise ValueError(
            f"Unknown LIBERO task {task!r}: name it SUITE/N with SUITE one of {', '.join(SUITE_TASKS)} "
            "and N its task index (0-9), or the whole suite (for example libero_object)."
        )
    return m.group(1), int(m.group(2))


def lerobot_observation(obs: dict) -> dict:
    """One observation of LeRobot's LIBERO env as its ``LiberoProcessorStep`` hands it to a policy
    (the step itself, on a batch of one): both views rotated 180 degrees, the 8-d state."""
    import torch
    from lerobot.processor.env_processor import LiberoProcessorStep

    batch = {
        f"{OBS_IMAGES}.{k}": torch.from_numpy(np.ascontiguousarray(v)).permute(2, 0, 1)[None]
        for k, v in obs["pixels"].items()
    }
    batch["observation.robot_state"] = {
        group: {k: torch.as_tensor(np.asarray(v))[None] for k, v in fields.items() if v is not None}
        for group, fields in obs["robot_state"].items()
    }
    out = LiberoProcessorStep().observation(batch)
    return {
        "pixels": {k: out[f"{OBS_IMAGES}.{k}"][0].permute(1, 2, 0).numpy() for k in obs["pixels"]},
        "agent_pos": out[OBS_STATE][0].numpy().astype(np.float32),
    }


class LiberoExpertEnv:
    """LeRobot's LIBERO env on one task, with ``expert_action()`` and the recorder's layout."""

    def __init__(self, task: str, observation_height: int = 128, observation_width: int = 128, cameras=""):
        if cameras:
            raise ValueError(
                "LIBERO records its two views (agent and wrist) always; --cameras is not for it."
            )
        require_libero("lerobot_patchwam.commands.record")
        from lerobot.envs.libero import LiberoEnv, _get_suite

        suite, task_id = parse_task(task)
        if suite not in EXPERT_SUITES:
            raise ValueError(
                f"No scripted expert for {suite} yet (only {', '.join(EXPERT_SUITES)}): its tasks are "
                "not pick-and-place into a basket."
            )
        self.env = LiberoEnv(
            _get_suite(suite),
            task_id,
            suite,
            obs_type="pixels_agent_pos",
            observation_height=observation_height,
            observation_width=observation_width,
            init_states=False,
            episode_length=MAX_STEPS,
        )
        self.task_description = self.env.task_description

    # the recorder's interface ---------------------------------------------------------------
    def reset(self, seed: int | None = None):
        obs, info = self.env.reset(seed=seed)
        self._plan()
        return lerobot_observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float64))
        return lerobot_observation(obs), reward, terminated, truncated, info

    def close(self):
        self.env.close()

    def expert_action(self) -> np.ndarray:
        """The next action of the pick-and-place script (7-d, in [-1, 1])."""
        eef = self._eef()
        while True:
            target, grip, hold, reached = self.phases[self.phase]
            if target is None:  # hold still for ``hold`` steps (the gripper closing or opening)
                if self.held < hold:
                    self.held += 1
                    return self._move(eef, eef, grip)
            elif self.held < PHASE_STEPS and np.linalg.norm((goal := target()) - eef) > reached:
                self.held += 1
                return self._move(eef, goal, grip)
            if self.phase == len(self.phases) - 1:
                return self._move(eef, eef, grip)
            self.phase, self.held = self.phase + 1, 0

    # the script -----------------------------------------------------------------------------
    def _plan(self):
        inner = self.env._env.env
        self._inner = inner
        self._object, self._basket = inner.obj_of_interest[0], inner.obj_of_interest[-1]
        self._basket_z = float(self._pos(self._basket)[2])
        model = inner.sim.model._model
        root = model.body_rootid[inner.obj_body_id[self._object]]
        self._geoms = [
            g
            for g in range(model.ngeom)
            if model.body_rootid[model.geom_bodyid[g]] == root
            and (model.geom_contype[g] or model.geom_conaffinity[g])
        ]  # the object's collision geometry
        self.phases = [
            (self._above_object, OPEN, 0, REACHED),
            (self._at_object, OPEN, 0, GRASP_REACHED),
            (None, CLOSE, 15, None),
            (self._lifted, CLOSE, 0, REACHED),
            (self._over_basket, CLOSE, 0, REACHED),
            (None, OPEN, 20, None),
        ]  # (waypoint, gripper, steps to hold where there is no waypoint, how near is reached)
        self.phase = self.held = 0

    # the waypoints, from the objects' poses at the moment
    def _above_object(self):
        return self._at_object() + np.array([0.0, 0.0, 0.18])

    def _at_object(self):
        lo, hi = self._extent()
        centre = (lo + hi) / 2
        return np.r_[centre[:2], max(centre[2], hi[2] - PALM)]

    def _extent(self) -> tuple[np.ndarray, np.ndarray]:
        """The world-frame bounding box of the object's collision geometry now."""
        model, data = self._inner.sim.model._model, self._inner.sim.data._data
        points = [
            data.geom_xpos[g]
            + (model.geom_aabb[g][:3] + CORNERS * model.geom_aabb[g][3:]) @ data.geom_xmat[g].reshape(3, 3).T
            for g in self._geoms
        ]
        points = np.concatenate(points)
        return points.min(0), points.max(0)

    def _lifted(self):
        return np.r_[self._eef()[:2], self._basket_z + LIFT]

    def _over_basket(self):
        return np.r_[self._pos(self._basket)[:2], self._basket_z + LIFT]

    def _pos(self, name: str) -> np.ndarray:
        return np.array(self._inner.sim.data.body_xpos[self._inner.obj_body_id[name]])

    def _eef(self) -> np.ndarray:
        return np.array(self._inner.robots[0].controller.ee_pos)

    @staticmethod
    def _move(eef, target, grip) -> np.ndarray:
        action = np.zeros(ACTION_DIM, dtype=np.float32)
        action[:3] = np.clip(GAIN * (target - eef), -1.0, 1.0)
        action[-1] = grip
        return action
