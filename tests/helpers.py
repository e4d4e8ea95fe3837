"""Tiny, seeded models and datasets built inside the tests (nothing is downloaded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_patchwam.sim.dataset_writer import atomic_dataset, write_episodes

CAM = "observation.images.top"


def policy_features(cams=(CAM,), action_dim=14, state_dim=14, hw=(32, 32)):
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, *hw)) for k in cams}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (state_dim,))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}


def training_batch(B=2, cams=(CAM,), action_dim=14, state_dim=14, hw=(32, 32), H=16, tasks=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    batch = {k: torch.rand(B, 2, 3, *hw, generator=g) for k in cams}
    batch["observation.state"] = torch.randn(B, 2, state_dim, generator=g)
    batch["action"] = torch.randn(B, H, action_dim, generator=g)
    batch["action_is_pad"] = torch.zeros(B, H, dtype=torch.bool)
    batch["task"] = tasks or ["pick up the cube"] * B
    return batch


def observation(B=2, cams=(CAM,), state_dim=14, hw=(32, 32), tasks=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.rand(B, 3, *hw, generator=g) for k in cams}
    obs["observation.state"] = torch.randn(B, state_dim, generator=g)
    obs["task"] = tasks or ["pick up the cube"] * B
    return obs


def make_dataset(root: Path, episodes=2, length=24, action_dim=14, state_dim=14, hw=(32, 32), cam="top", seed=0):
    """A LeRobotDataset v3 of random frames with aloha's feature names, stored as images."""
    rng = np.random.default_rng(seed)
    features = {
        f"observation.images.{cam}": {"dtype": "image", "shape": (*hw, 3), "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": None},
    }

    def episode():
        return [
            {
                f"observation.images.{cam}": rng.integers(0, 255, (*hw, 3), dtype=np.uint8),
                "observation.state": rng.standard_normal(state_dim).astype(np.float32),
                "action": rng.standard_normal(action_dim).astype(np.float32),
                "task": "insert the peg",
            }
            for _ in range(length)
        ]

    with atomic_dataset("local/tiny", root, fps=50, features=features) as ds:
        write_episodes(ds, (episode() for _ in range(episodes)))
    return root
