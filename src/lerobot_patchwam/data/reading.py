"""Open local LeRobot datasets the way this package's own tools need them.

LeRobot picks its video decoder when a dataset is opened, by importing torchcodec; where FFmpeg's
shared libraries are missing that import fails and LeRobot logs a long traceback before falling
back to PyAV. The datasets this package records store frames as images, so for them the decoder
is never used: they are opened with PyAV named outright, and nothing is probed.
"""

from __future__ import annotations

from pathlib import Path

from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata


def video_backend_for(has_videos: bool) -> str | None:
    """``"pyav"`` for a dataset without videos; ``None`` (LeRobot's own choice) otherwise."""
    return None if has_videos else "pyav"


def open_dataset(
    root: str | Path, repo_id: str = "local/data", policy_config: PreTrainedConfig | None = None, **kwargs
) -> LeRobotDataset:
    """A local ``LeRobotDataset`` at ``root``; with ``policy_config``, each item holds the frames
    and actions that policy trains on (its delta timestamps, as ``lerobot-train`` loads them).
    ``kwargs`` go to ``LeRobotDataset``."""
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    if policy_config is not None:
        kwargs["delta_timestamps"] = resolve_delta_timestamps(policy_config, meta)
    return LeRobotDataset(
        repo_id, root=root, video_backend=video_backend_for(bool(meta.video_keys)), **kwargs
    )
