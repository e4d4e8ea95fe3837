"""``patchwam-fit-codec``: fit the PCA frame codec (``--policy.image_codec=pca``) to recorded frames.

    patchwam-fit-codec --dataset-root data/drawer-open --output data/drawer-open-codec

The codec itself (:class:`~lerobot_patchwam.core.image_codecs.PCAPatchCodec`) is a frozen part of
the model; this command reads a dataset's frames, fits it, and writes its folder atomically.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from torch import Tensor

from ..core.image_codecs import PCAPatchCodec
from ..data.atomic import atomic_folder
from ..data.reading import open_dataset
from ..world_model.metrics import psnr


def dataset_frames(root: Path, image_key: str | None = None, max_frames: int = 4096) -> Tensor:
    """Up to ``max_frames`` frames, evenly spaced, of one camera of a local LeRobotDataset."""
    dataset = open_dataset(root, "local/frames")
    cameras = dataset.meta.camera_keys
    if not cameras:
        raise ValueError(f"The dataset at {root} has no camera features to fit an image codec to.")
    key = image_key or cameras[0]
    if key not in cameras:
        raise ValueError(f"The dataset has no camera `{key}`; its cameras are {cameras}.")
    step = max(1, math.ceil(len(dataset) / max_frames))
    return torch.stack([dataset[i][key] for i in range(0, len(dataset), step)])


def fit_codec(
    root: Path,
    output: Path,
    patch_size: int = 8,
    token_dim: int = 48,
    image_key: str | None = None,
    overwrite: bool = False,
) -> dict:
    """Fit a :class:`PCAPatchCodec` to a dataset's frames and save it to ``output`` (atomically)."""
    frames = dataset_frames(Path(root), image_key)
    codec = PCAPatchCodec.fit(frames, patch_size, token_dim)
    grid = (frames.shape[-2] // patch_size, frames.shape[-1] // patch_size)
    reconstruction_psnr = psnr(codec.decode(codec.encode(frames), grid), frames).mean().item()
    with atomic_folder(output, overwrite) as staging:
        codec.save_pretrained(staging)
    return {"frames": len(frames), "token_dim": token_dim, "reconstruction_psnr": reconstruction_psnr}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="patchwam-fit-codec", description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset-root", type=Path, required=True, help="a local LeRobotDataset")
    p.add_argument("--output", type=Path, required=True, help="folder to write the codec to")
    p.add_argument("--patch-size", type=int, default=8)
    p.add_argument("--token-dim", type=int, default=48)
    p.add_argument("--image-key", default=None, help="camera to fit (default: the dataset's first)")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    try:
        info = fit_codec(
            args.dataset_root, args.output, args.patch_size, args.token_dim, args.image_key, args.overwrite
        )
    except (FileExistsError, ValueError) as err:
        p.error(str(err))
    print(
        f"Fitted a {args.token_dim}-value PCA patch codec on {info['frames']} frames "
        f"(reconstruction {info['reconstruction_psnr']:.1f} dB); use it with "
        f"`--policy.image_codec=pca --policy.vae_path={args.output}`."
    )


if __name__ == "__main__":
    main()
