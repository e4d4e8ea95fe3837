"""Write episodes into a LeRobotDataset v3 without ever leaving a half-written dataset behind.

Episodes are written to a temporary folder beside the target root and moved into place only after
``finalize``; an existing root is refused unless ``overwrite`` is set, and then it is replaced only
once the new dataset is complete.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from .atomic import atomic_folder
from .reading import video_backend_for


@contextmanager
def atomic_dataset(
    repo_id: str,
    root: str | Path,
    fps: int,
    features: dict,
    overwrite: bool = False,
    use_videos: bool = False,
    robot_type: str | None = None,
) -> Iterator[LeRobotDataset]:
    """Yield a dataset being recorded in a temporary folder; move it to ``root`` on success."""
    with atomic_folder(root, overwrite) as staging:
        dataset = None
        try:
            dataset = LeRobotDataset.create(
                repo_id,
                fps,
                features,
                root=staging,
                use_videos=use_videos,
                video_backend=video_backend_for(use_videos),
                robot_type=robot_type,
            )
            yield dataset
            dataset.finalize()
        finally:
            if dataset is not None:
                # Close the writers now: LeRobot's writers finalise themselves when garbage collected,
                # which would otherwise write files into the staging folder after it is removed.
                with contextlib.suppress(Exception):
                    dataset.finalize()


def atomic_copy_of(
    meta, output: str | Path, features: dict, repo_id: str | None = None, overwrite: bool = False
):
    """``atomic_dataset`` for a dataset made from an existing one (its metadata ``meta``): the
    source's frame rate, storage (videos or images) and robot type, ``features`` for its features
    and ``local/<output's name>`` unless ``repo_id`` is given."""
    return atomic_dataset(
        repo_id or f"local/{Path(output).name}",
        output,
        int(meta.fps),
        features,
        overwrite=overwrite,
        use_videos=bool(meta.video_keys),
        robot_type=meta.robot_type,
    )


def write_episodes(dataset: LeRobotDataset, episodes: Iterable[list[dict]]) -> int:
    """Add each episode's frames (dicts of feature -> value, with ``task``) and save it."""
    count = 0
    for frames in episodes:
        for frame in frames:
            dataset.add_frame({k: (np.asarray(v) if k != "task" else v) for k, v in frame.items()})
        dataset.save_episode()
        count += 1
    return count


def stored_frame(item: dict, features: dict) -> dict:
    """A dataset item (``dataset[i]``) as ``add_frame`` takes it, for the ``features`` given: images
    back to (h, w, 3) uint8, exactly as they were stored."""
    frame = {"task": item["task"]}
    for key in features:
        value = item[key]
        if features[key]["dtype"] in ("image", "video"):
            value = (value * 255).round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0)
        frame[key] = value.numpy() if isinstance(value, torch.Tensor) else value
    return frame
