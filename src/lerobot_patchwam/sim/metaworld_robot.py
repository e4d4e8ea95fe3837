"""MetaWorld as a LeRobot robot (``--robot.type=patchwam_metaworld``): a policy runs through
``lerobot-rollout`` or LeRobot's async inference exactly as it would on hardware.

The robot wraps :class:`~lerobot_patchwam.sim.metaworld.CheapMetaworldEnv`, the env of
``--env.type=patchwam_metaworld``, and speaks LeRobot's robot conventions:

- observation: ``hand_x.pos``, ``hand_y.pos``, ``hand_z.pos``, ``gripper.pos`` (MetaWorld's 4-d
  ``agent_pos``: the hand position and the gripper opening), which LeRobot gathers into
  ``observation.state``, and the ``corner2`` camera as an ``(H, W, 3)`` uint8 frame, which LeRobot
  names ``observation.images.corner2``. The frame is the env's ``pixels``, in the orientation LeRobot
  gives MetaWorld's ``corner2`` camera (flipped upright), so a policy trained on ``patchwam-record``
  data sees the picture it was trained on.
- action: ``hand_dx.pos``, ``hand_dy.pos``, ``hand_dz.pos``, ``grip_effort.pos``, MetaWorld's 4-d
  action (a displacement of the hand and the gripper's effort, each in [-1, 1]). The suffix is
  ``.pos`` because ``lerobot-rollout`` passes only ``.pos``/``.vel`` action features to a robot; the
  names differ from the observation's because these are not positions: a caller that sends
  positions back (``lerobot-rollout``'s return to the initial position) is refused with a message
  instead of being read as displacements.

Where it departs from a robot: time. A real robot moves on between commands; the simulator advances
one MetaWorld step (12.5 ms of simulated time, MetaWorld's 80 Hz) per ``send_action`` and waits
otherwise. The control rate is the caller's: ``lerobot-rollout --fps`` and ``RobotClient``'s
``--fps`` sleep to their rate (``--fps=80``, the rate of the recordings, is real time), so the robot
does not pace itself. At the end of an episode (MetaWorld's success or ``episode_length`` steps)
``send_action`` resets the scene with the next seed, and the next observation is the new episode's
first.
"""

from __future__ import annotations

import atexit
import logging
import weakref
from functools import cached_property

import numpy as np
from lerobot.lerobot_types import RobotAction, RobotObservation
from lerobot.robots.robot import Robot
from lerobot.utils.decorators import check_if_already_connected, check_if_not_connected

from .config_metaworld_robot import PatchWAMMetaworldRobotConfig

logger = logging.getLogger(__name__)

CAMERA = "corner2"  # MetaWorld's camera of LeRobot's MetaWorld env and of `patchwam-record`
STATE_NAMES = ("hand_x.pos", "hand_y.pos", "hand_z.pos", "gripper.pos")
ACTION_NAMES = ("hand_dx.pos", "hand_dy.pos", "hand_dz.pos", "grip_effort.pos")


class PatchWAMMetaworldRobot(Robot):
    """A simulated MetaWorld arm behind LeRobot's ``Robot`` interface (see the module's docstring)."""

    config_class = PatchWAMMetaworldRobotConfig
    name = "patchwam_metaworld"

    def __init__(self, config: PatchWAMMetaworldRobotConfig):
        super().__init__(config)
        self.config = config
        self._env = None
        self._obs: dict[str, np.ndarray] | None = None
        self._next_seed = config.seed
        self.episode_index = -1  # episodes started since connect, minus one
        self.episode_step = 0  # steps of the current episode

    @cached_property
    def observation_features(self) -> dict[str, type | tuple]:
        camera = (self.config.observation_height, self.config.observation_width, 3)
        return {**dict.fromkeys(STATE_NAMES, float), CAMERA: camera}

    @cached_property
    def action_features(self) -> dict[str, type]:
        return dict.fromkeys(ACTION_NAMES, float)

    @property
    def is_connected(self) -> bool:
        return self._env is not None

    @check_if_already_connected
    def connect(self, calibrate: bool = True) -> None:
        """Build the env (MetaWorld is imported here, not with the plugin) and start an episode."""
        from .metaworld import CheapMetaworldEnv

        c = self.config
        self._env = CheapMetaworldEnv(
            c.task,
            observation_height=c.observation_height,
            observation_width=c.observation_width,
            cheap_render=c.cheap_render,
            max_episode_steps=c.episode_length,
        )
        self.configure()
        self._start_episode()
        # A caller that stops on an error leaves the robot connected (lerobot-rollout does, when the
        # policy and the robot disagree): close the renderer before the interpreter tears MuJoCo's EGL
        # bindings down, which would otherwise print a traceback per renderer at exit.
        robot = weakref.ref(self)

        def close_at_exit():
            if (r := robot()) is not None and r.is_connected:
                r.disconnect()

        self._close_at_exit = close_at_exit
        atexit.register(close_at_exit)
        logger.info("%s connected: MetaWorld %s, %s", self, c.task, self._env.task_description)

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        """Nothing to do: a simulator has no motors, and its joint readings are exact."""

    def configure(self) -> None:
        """Nothing to do: the env is built from the config on ``connect``, with nothing to set after."""

    def _start_episode(self) -> None:
        seed = self._next_seed
        if seed is not None:
            self._next_seed = seed + 1
        self._obs, _ = self._env.reset(seed=seed)
        self.episode_index += 1
        self.episode_step = 0

    @check_if_not_connected
    def get_observation(self) -> RobotObservation:
        """The current state and camera frame (the simulator does not move between actions)."""
        pos = self._obs["agent_pos"]
        return {**{k: float(pos[i]) for i, k in enumerate(STATE_NAMES)}, CAMERA: self._obs["pixels"]}

    @check_if_not_connected
    def send_action(self, action: RobotAction) -> RobotAction:
        """Step the simulator once with ``action`` clipped to MetaWorld's action space; returns the
        action actually executed. Resets the scene when the episode ends."""
        if any(k not in action for k in ACTION_NAMES):
            positions = set(action) <= set(STATE_NAMES)  # what lerobot-rollout's return to the start sends
            raise ValueError(
                f"The simulated MetaWorld robot takes the actions {list(ACTION_NAMES)} (a displacement of "
                f"the hand and the gripper's effort), got {sorted(action)}."
                + (
                    " These are positions, which it cannot take: run lerobot-rollout with "
                    "`--return_to_initial_position=false`."
                    if positions
                    else ""
                )
            )
        values = np.array([action[k] for k in ACTION_NAMES], dtype=np.float32)
        if not np.isfinite(values).all():
            raise ValueError(f"The action {dict(zip(ACTION_NAMES, values.tolist()))} is not finite.")
        space = self._env.action_space
        executed = np.clip(values, space.low, space.high).astype(np.float32)
        self._obs, _, terminated, truncated, info = self._env.step(executed)
        self.episode_step += 1
        if terminated or truncated or self.episode_step >= self.config.episode_length:
            outcome = "success" if info.get("is_success") else "no success"
            logger.info(
                "Episode %d ended after %d steps (%s); resetting the scene",
                self.episode_index,
                self.episode_step,
                outcome,
            )
            self._start_episode()
        return {k: float(v) for k, v in zip(ACTION_NAMES, executed)}

    @check_if_not_connected
    def disconnect(self) -> None:
        self._env.close()
        self._env = None
        atexit.unregister(self._close_at_exit)
        logger.info("%s disconnected.", self)
