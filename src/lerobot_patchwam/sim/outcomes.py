"""What an evaluation episode did besides succeeding: whether the object was grasped and how far it
was lifted, one JSON line per episode (``--env.outcomes_path=FILE``).

``lerobot-eval`` keeps only each episode's success and rewards, which cannot tell a policy that
grasps and misplaces from one that never grasps. The env types of this package append, when
``outcomes_path`` is set, one line per episode that began with a seeded reset (``lerobot-eval``
seeds every episode it counts; the resets a vector env makes after an episode has ended are not
seeded and are not written)::

    {"task": "basketball-v3", "seed": 1003, "steps": 180, "success": false, "grasped": true,
     "max_lift": 0.062, "lifted": true}

- ``grasped``: MetaWorld's own ``grasp_success`` at some step (its test differs by task: for the
  pick-and-place tasks, the gripper closed with the object raised above its start); for Fetch, the
  block lifted (it rises off the table only when held).
- ``max_lift``: the highest the task's object rose above its starting height, in metres
  (MetaWorld's first object, Fetch's block; ``null`` without an object); ``lifted``: at least
  ``LIFT_M``.

Lines are appended with one ``write`` each, so the envs of a vector env (in one process or in
several) may share a file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

LIFT_M = 0.03  # 3 cm: MetaWorld's pick-and-place tasks count an object above this as lifted


class EpisodeOutcomes:
    """One env's episodes: started by a seeded reset, updated each step, written when they end."""

    def __init__(self, path: str | Path | None, task: str):
        self.path, self.task = (Path(path) if path else None), task
        self.current: dict | None = None
        self.start_height: float | None = None
        self.paused = False

    def start(self, seed: int | None, object_position: np.ndarray | None) -> None:
        """A reset: the episode before it ends; a seeded one begins a new episode."""
        self.finish()
        if self.path is None or seed is None:
            return
        self.start_height = None if object_position is None else float(object_position[2])
        lift = None if object_position is None else 0.0
        self.current = {"task": self.task, "seed": int(seed), "steps": 0, "success": False}
        self.current |= {"grasped": False, "max_lift": lift}

    def observe(self, object_position: np.ndarray | None) -> None:
        """The object where it is now (each observation of the episode)."""
        if self.current is None or self.paused or object_position is None or self.start_height is None:
            return
        lift = float(object_position[2]) - self.start_height
        self.current["max_lift"] = max(self.current["max_lift"], lift)

    def pause(self) -> None:
        """The env resets itself inside a step (LeRobot's MetaWorld env does at a success): the
        observations until that step returns are the next scene's, not this episode's."""
        self.paused = True

    def step(self, success: bool, grasped: bool) -> None:
        self.paused = False
        if self.current is None:
            return
        self.current["steps"] += 1
        self.current["success"] |= bool(success)
        self.current["grasped"] |= bool(grasped)

    def finish(self) -> None:
        """Append the episode in progress (if any) to the file."""
        episode, self.current, self.paused = self.current, None, False
        if episode is None or self.path is None:
            return
        lift = episode["max_lift"]
        episode["lifted"] = None if lift is None else lift >= LIFT_M
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(episode) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
        finally:
            os.close(fd)


def read_outcomes(path: str | Path) -> dict[int, dict]:
    """The episodes of an outcomes file by seed (the last line of a seed wins); empty if absent."""
    path = Path(path)
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        if line.strip():
            episode = json.loads(line)
            out[episode["seed"]] = episode
    return out
