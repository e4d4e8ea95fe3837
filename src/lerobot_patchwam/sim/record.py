"""Scripted-expert demonstrations recorded into a LeRobotDataset v3 (``patchwam-record``).

One dataset may hold several tasks (a comma-separated list, or ``mt10``): each episode carries its
task's description as its ``task`` string. The summary gives each task's longest successful
demonstration, from which ``evaluation_episode_length`` sets the episode length to evaluate it with.

The clean expert action is recorded while a noisy one (``--action-noise``) may be executed, so the
data covers recoveries from small mistakes. Only successful episodes are kept unless
``--keep-failures`` is given. Images are stored as PNG frames (no video decoder needed). The
dataset is written to a temporary folder and moved into place at the end: an interrupted or failed
recording leaves nothing behind, and an existing root is refused unless ``--overwrite`` is given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from datasets.utils.logging import disable_progress_bar
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_IMAGES, OBS_STATE
from tqdm import tqdm

from ..data.action_free import MISSING_ACTION, MISSING_ACTION_FEATURE, action_free_frame
from ..data.writing import atomic_dataset
from .libero import CAMERAS as LIBERO_CAMERAS
from .tasks import FETCH_TASKS, is_libero, make_expert_env, resolve_tasks, task_spec


def camera_keys(cameras: Sequence[str] = ()) -> list[str]:
    """The dataset keys of a recording's cameras: LeRobot's ``observation.image`` for the env's one
    default camera, ``observation.images.<name>`` for each named one."""
    return [f"{OBS_IMAGES}.{c}" for c in cameras] if cameras else [OBS_IMAGE]


def dataset_features(
    image_size: int,
    state_dim: int,
    action_dim: int,
    use_videos: bool,
    action_free: bool = False,
    cameras: Sequence[str] = (),
) -> dict:
    """LeRobot's features of a recording; ``action_free`` adds the missing-action flag."""
    image = {
        "dtype": "video" if use_videos else "image",
        "shape": (image_size, image_size, 3),
        "names": ["height", "width", "channels"],
    }
    features = {
        **{key: dict(image) for key in camera_keys(cameras)},
        OBS_STATE: {"dtype": "float32", "shape": (state_dim,), "names": None},
        ACTION: {"dtype": "float32", "shape": (action_dim,), "names": None},
    }
    return features | ({MISSING_ACTION: MISSING_ACTION_FEATURE} if action_free else {})


def rollout(env, seed: int, max_steps: int, action_noise: float, rng: np.random.Generator):
    """One expert episode: (frames, success). Frames carry the clean expert action."""
    obs, _ = env.reset(seed=seed)
    frames, success = [], False
    for _ in range(max_steps):
        action = env.expert_action()
        pixels = obs["pixels"]
        images = (
            {f"{OBS_IMAGES}.{k}": v for k, v in pixels.items()}
            if isinstance(pixels, dict)
            else {OBS_IMAGE: pixels}
        )
        frames.append(
            {
                **images,
                OBS_STATE: np.asarray(obs["agent_pos"], dtype=np.float32),
                ACTION: action,
                "task": env.task_description,
            }
        )
        executed = np.clip(action + action_noise * rng.standard_normal(action.shape), -1, 1).astype(
            np.float32
        )
        obs, _, terminated, truncated, info = env.step(executed)
        success = bool(info.get("is_success", False))
        if success or terminated or truncated:
            break
    return frames, success


def record(
    task: str | Sequence[str],
    root: str | Path,
    episodes: int = 50,
    image_size: int = 64,
    seed: int = 0,
    action_noise: float = 0.0,
    successful_only: bool = True,
    overwrite: bool = False,
    max_steps: int | None = None,
    repo_id: str | None = None,
    use_videos: bool = False,
    max_attempts_factor: int = 3,
    progress: bool = True,
    action_free: bool = False,
    cameras: str = "",
    upsample: int = 1,
) -> dict:
    """Record ``episodes`` expert episodes of each task of ``task`` into one new dataset at ``root``.

    ``task`` is one task, a comma-separated list or a set (``mt10``); each episode carries its
    task's description (LeRobot's for MetaWorld) as its ``task`` string. Every task's episodes use
    the seeds ``seed``, ``seed + 1``, ... Returns a summary: episodes kept, attempts, frames, the
    expert's success rate, and per task (``tasks``) the same counts, the description and
    ``longest_success``, the frames of the longest successful episode kept (``None`` if none).

    ``cameras`` (comma-separated, e.g. ``corner2,gripperPOV``) records each named camera as
    ``observation.images.<name>``, as the env type renders them with ``--env.cameras``; by default
    the env's one camera as ``observation.image``.

    ``upsample`` (MetaWorld) renders at ``image_size`` divided by it and stores each frame enlarged
    back to ``image_size`` (each pixel repeated), as ``--env.upsample`` shows them at evaluation.

    ``action_free`` records video without action labels: each frame's action is the placeholder
    and marked missing (:mod:`lerobot_patchwam.data.action_free`); the expert, its noise and the
    success filter are as for a labelled recording.
    """
    if episodes < 1:
        raise ValueError(f"`episodes` must be at least 1, got {episodes}.")
    tasks = resolve_tasks(task)
    specs = {t: task_spec(t) for t in tasks}
    spec = specs[tasks[0]]
    mixed = {
        t: s
        for t, s in specs.items()
        if (s.fps, s.state_dim, s.action_dim) != (spec.fps, spec.state_dim, spec.action_dim)
    }
    if mixed:
        raise ValueError(
            f"The tasks of one dataset must share frame rate, state and action sizes: {tasks[0]} has "
            f"{spec.fps} fps but {', '.join(mixed)} differ. Record them into separate datasets."
        )
    if upsample != 1 and any(is_libero(t) or t in FETCH_TASKS for t in tasks):
        raise ValueError(f"`upsample` {upsample}: only MetaWorld's env enlarges its frames; record at 1.")
    env_kwargs = {"upsample": upsample} if upsample != 1 else {}
    disable_progress_bar()  # one bar per episode from `datasets` would drown ours
    rng = np.random.default_rng(seed)
    names = [c.strip() for c in cameras.split(",") if c.strip()]
    if not names and is_libero(tasks[0]):  # LIBERO's two views, under LeRobot's names
        names = [key.removeprefix(f"{OBS_IMAGES}.") for key in LIBERO_CAMERAS]
    features = dataset_features(image_size, spec.state_dim, spec.action_dim, use_videos, action_free, names)

    def record_task(ds, task: str, max_steps: int | None = max_steps) -> dict:
        """Record ``episodes`` episodes of one task into ``ds``; its summary."""
        env, spec = make_expert_env(task, image_size, cameras=cameras, **env_kwargs)
        max_steps = max_steps or spec.max_steps
        kept = attempts = frames = successes = 0
        longest = None
        try:
            bar = tqdm(total=episodes, desc=f"Recording {task}", unit="episode", disable=not progress)
            while kept < episodes:
                if attempts >= max_attempts_factor * episodes:
                    raise RuntimeError(
                        f"The expert succeeded in only {successes} of {attempts} episodes of {task}; "
                        f"{episodes} successful episodes were asked for. Lower `--action-noise` or "
                        "pass `--keep-failures`."
                    )
                ep_frames, ok = rollout(env, seed + attempts, max_steps, action_noise, rng)
                attempts += 1
                successes += ok
                if ok or not successful_only:
                    for frame in ep_frames:
                        ds.add_frame(action_free_frame(frame, (spec.action_dim,)) if action_free else frame)
                    ds.save_episode()
                    kept += 1
                    frames += len(ep_frames)
                    if ok:
                        longest = max(longest or 0, len(ep_frames))
                    bar.update(1)
                bar.set_postfix(success=f"{successes}/{attempts}")
            bar.close()
            description = env.task_description
        finally:
            env.close()
        return {
            "description": description,
            "episodes": kept,
            "attempts": attempts,
            "successes": successes,
            "frames": frames,
            "expert_success_rate": successes / attempts,
            "longest_success": longest,
        }

    per_task = {}
    with atomic_dataset(
        repo_id or f"local/{Path(root).name}",
        root,
        spec.fps,
        features,
        overwrite=overwrite,
        use_videos=use_videos,
    ) as ds:
        for t in tasks:
            per_task[t] = record_task(ds, t)
    attempts = sum(s["attempts"] for s in per_task.values())
    return {
        "task": ",".join(tasks),
        "episodes": sum(s["episodes"] for s in per_task.values()),
        "attempts": attempts,
        "frames": sum(s["frames"] for s in per_task.values()),
        "expert_success_rate": sum(s["successes"] for s in per_task.values()) / attempts,
        "tasks": per_task,
        "action_free": action_free,
        "root": str(root),
    }


# The evaluation episode length is the task's longest successful expert demonstration plus this
# fraction of it: room for a policy that is slower than its teacher, without the long idle tails
# of one fixed length for every task.
EPISODE_LENGTH_MARGIN = 0.5


def evaluation_episode_length(longest_demonstration: int, margin: float = EPISODE_LENGTH_MARGIN) -> int:
    """``ceil(longest_demonstration * (1 + margin))`` steps."""
    if longest_demonstration < 1 or margin < 0:
        raise ValueError(
            f"Need a demonstration of at least 1 step and a margin >= 0, got {longest_demonstration} and {margin}."
        )
    return math.ceil(longest_demonstration * (1 + margin))


def longest_demonstrations(root: str | Path) -> dict[str, int]:
    """The frames of the longest episode of each task description in a recorded dataset.

    A dataset recorded with successful episodes only (the default) holds only successful ones, so
    this is the longest successful demonstration of each task; keyed by the ``task`` string."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(f"local/{Path(root).name}", root=root)
    longest: dict[str, int] = {}
    for ep in meta.episodes:
        for t in ep["tasks"]:
            longest[t] = max(longest.get(t, 0), int(ep["length"]))
    return longest
