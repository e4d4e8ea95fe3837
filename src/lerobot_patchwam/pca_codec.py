"""A small frozen image autoencoder fitted to recorded frames: PCA of ``p x p`` pixel patches.

At laptop scale the FLUX.2 autoencoder is too slow and its 128-value tokens too wide for a tiny
backbone, and raw pixel patches (``D = 3 p^2 = 192`` for 8x8) put every pixel's noise into the
tokens. :class:`PCAPatchCodec` keeps the ``D`` principal directions of the recorded patches
(``D = 48`` keeps about 96% of the pixel variance of the demo's MetaWorld frames): a linear
encoder ``z = P^T (x - m) / s`` and its exact least-squares inverse ``x = P s z + m`` (``P`` has
orthonormal columns), with one scale ``s`` that gives the tokens unit variance, as the FLUX.2
autoencoder's batch-norm statistics do for its latents.

It is fitted once, before policy training, and kept separate from the policy as the paper keeps its
autoencoder: ``patchwam-fit-codec`` writes a diffusers-style folder (``config.json`` +
``diffusion_pytorch_model.safetensors``) that ``--policy.image_codec=pca --policy.vae_path=DIR``
loads, frozen, like the FLUX.2 autoencoder; a folder pushed to the Hub loads by its repo id.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from diffusers import ConfigMixin, ModelMixin
from diffusers.configuration_utils import register_to_config
from torch import Tensor

from .atomic import atomic_folder
from .encoders import PatchImageCodec


class PCAPatchCodec(ModelMixin, ConfigMixin):
    """Tokens ``(B, h w, D)`` of ``p x p`` patches of an RGB image in [0, 1], by PCA."""

    config_name = "config.json"

    @register_to_config
    def __init__(self, patch_size: int = 8, token_dim: int = 48):
        super().__init__()
        n = 3 * patch_size**2
        if not 1 <= token_dim <= n:
            raise ValueError(f"`token_dim` must lie in [1, 3 * patch_size^2 = {n}], got {token_dim}.")
        self.register_buffer("basis", torch.zeros(n, token_dim))  # P, orthonormal columns
        self.register_buffer("mean", torch.zeros(n))  # m
        self.register_buffer("scale", torch.ones(()))  # s
        self.patches = PatchImageCodec(patch_size)  # the pixel patches x, in [-1, 1]; no state
        self.requires_grad_(False)

    @property
    def token_dim(self) -> int:
        return self.config.token_dim

    @property
    def downsample(self) -> int:
        return self.config.patch_size

    @torch.no_grad()
    def encode(self, images: Tensor) -> Tensor:
        return (self.patches.encode(images.float()) - self.mean) @ self.basis / self.scale

    @torch.no_grad()
    def decode(self, tokens: Tensor, grid: tuple[int, int]) -> Tensor:
        return self.patches.decode((tokens.float() * self.scale) @ self.basis.T + self.mean, grid)

    @classmethod
    @torch.no_grad()
    def fit(cls, frames: Tensor, patch_size: int = 8, token_dim: int = 48) -> PCAPatchCodec:
        """Fit to frames ``(N, 3, H, W)`` in [0, 1] (H and W multiples of ``patch_size``)."""
        if frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(f"`frames` must be RGB images (N, 3, H, W), got shape {tuple(frames.shape)}.")
        if frames.shape[-2] % patch_size or frames.shape[-1] % patch_size:
            raise ValueError(f"Frames of {frames.shape[-2]}x{frames.shape[-1]} do not tile into {patch_size}-pixel patches.")
        codec = cls(patch_size, token_dim)
        patches = codec.patches.encode(frames.float()).reshape(-1, 3 * patch_size**2).double()
        if patches.shape[0] <= token_dim:
            raise ValueError(f"{patches.shape[0]} patches cannot determine {token_dim} components: record more frames.")
        mean = patches.mean(0)
        eigenvalues, eigenvectors = torch.linalg.eigh(torch.cov((patches - mean).T))
        order = eigenvalues.argsort(descending=True)[:token_dim]
        basis = eigenvectors[:, order]
        codec.basis.copy_(basis.float())
        codec.mean.copy_(mean.float())
        codec.scale.copy_(((patches - mean) @ basis).std().float())
        return codec


def load_pca_codec(path: str) -> PCAPatchCodec:
    """The codec saved by ``patchwam-fit-codec`` in a folder (or a Hub repository), frozen."""
    try:
        codec = PCAPatchCodec.from_pretrained(path)
    except (OSError, ValueError) as err:
        raise OSError(
            f"Could not load a PCA image codec from '{path}' ({type(err).__name__}). Fit one to the "
            f"training frames first: `patchwam-fit-codec --dataset-root DATA --output {path}`."
        ) from None
    return codec.eval().requires_grad_(False)


def dataset_frames(root: Path, image_key: str | None = None, max_frames: int = 4096) -> Tensor:
    """Up to ``max_frames`` frames, evenly spaced, of one camera of a local LeRobotDataset."""
    from .datasets import open_dataset

    dataset = open_dataset(root, "local/frames")
    cameras = dataset.meta.camera_keys
    if not cameras:
        raise ValueError(f"The dataset at {root} has no camera features to fit an image codec to.")
    key = image_key or cameras[0]
    if key not in cameras:
        raise ValueError(f"The dataset has no camera `{key}`; its cameras are {cameras}.")
    step = max(1, math.ceil(len(dataset) / max_frames))
    return torch.stack([dataset[i][key] for i in range(0, len(dataset), step)])


def fit_codec(root: Path, output: Path, patch_size: int = 8, token_dim: int = 48, image_key: str | None = None,
              overwrite: bool = False) -> dict:
    """Fit a :class:`PCAPatchCodec` to a dataset's frames and save it to ``output`` (atomically)."""
    frames = dataset_frames(Path(root), image_key)
    codec = PCAPatchCodec.fit(frames, patch_size, token_dim)
    grid = (frames.shape[-2] // patch_size, frames.shape[-1] // patch_size)
    mse = ((codec.decode(codec.encode(frames), grid) - frames) ** 2).mean().item()
    with atomic_folder(output, overwrite) as staging:
        codec.save_pretrained(staging)
    return {"frames": len(frames), "token_dim": token_dim, "reconstruction_psnr": -10 * math.log10(max(mse, 1e-12))}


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
        info = fit_codec(args.dataset_root, args.output, args.patch_size, args.token_dim, args.image_key, args.overwrite)
    except (FileExistsError, ValueError) as err:
        p.error(str(err))
    print(f"Fitted a {args.token_dim}-value PCA patch codec on {info['frames']} frames "
          f"(reconstruction {info['reconstruction_psnr']:.1f} dB); use it with "
          f"`--policy.image_codec=pca --policy.vae_path={args.output}`.")


if __name__ == "__main__":
    main()
