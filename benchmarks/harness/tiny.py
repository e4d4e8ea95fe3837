"""Tiny models and datasets for probes that run in seconds on a CPU (``tiny`` preset, 32 x 32 frames,
14-D state and action), and running ``lerobot-train`` in this process."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
import torch

CAM = "observation.images.top"


# ---- what the cases build -------------------------------------------------------------------
def dataset(root: Path, cam: str = "top", tasks: list[str] | None = None, length: int = 20) -> Path:
    from lerobot_patchwam.data.writing import atomic_dataset, write_episodes

    rng = np.random.default_rng(0)
    tasks = tasks or ["insert the peg"]
    features = {
        f"observation.images.{cam}": {
            "dtype": "image",
            "shape": (32, 32, 3),
            "names": ["height", "width", "channel"],
        },
        "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
        "action": {"dtype": "float32", "shape": (14,), "names": None},
    }
    frame = lambda task: {  # noqa: E731
        f"observation.images.{cam}": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
        "observation.state": rng.standard_normal(14).astype(np.float32),
        "action": rng.standard_normal(14).astype(np.float32),
        "task": task,
    }
    with atomic_dataset("local/probe", root, fps=50, features=features) as ds:
        write_episodes(ds, ([frame(t) for _ in range(length)] for t in tasks))
    return root


def config(**overrides):
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig

    inputs = {
        CAM: PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
        "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (14,))}
    return PatchWAMConfig(
        preset="tiny",
        input_features=inputs,
        output_features=outputs,
        device="cpu",
        push_to_hub=False,
        **overrides,
    )


def policy(**overrides):
    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    torch.manual_seed(0)
    return PatchWAMPolicy(config(**overrides))


def batch(B: int = 2, tasks=None) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        CAM: torch.rand(B, 2, 3, 32, 32, generator=g),
        "observation.state": torch.randn(B, 2, 14, generator=g),
        "action": torch.randn(B, 16, 14, generator=g),
        "action_is_pad": torch.zeros(B, 16, dtype=torch.bool),
        "task": tasks or ["pick up the cube"] * B,
    }


def zero_velocity(text_block, mask, x_ref, x, u, *sigmas):
    return torch.zeros_like(x), torch.zeros_like(u)


def train_args(data: Path, out: Path, *extra: str) -> list[str]:
    return [
        "--policy.type=patchwam", "--policy.preset=tiny", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--dataset.repo_id=local/probe", f"--dataset.root={data}", "--steps=2", "--batch_size=2",
        "--num_workers=0", "--save_freq=2", "--wandb.enable=false", f"--output_dir={out}", *extra,
    ]  # fmt: skip


def lerobot_train(*args: str) -> None:
    from lerobot.scripts.lerobot_train import train

    argv = sys.argv
    sys.argv = ["lerobot-train", *args]
    try:
        train()
    finally:
        sys.argv = argv


class Warnings(logging.Handler):
    """The warnings logged inside a ``with`` block."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())

    def __enter__(self):
        logging.getLogger().addHandler(self)
        return self

    def __exit__(self, *exc):
        logging.getLogger().removeHandler(self)


def first_line(text: str) -> str:
    return str(text).strip().splitlines()[0][:400]
