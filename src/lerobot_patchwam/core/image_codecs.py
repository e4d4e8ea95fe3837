"""PatchWAM's frozen image codecs: a composed RGB frame in [0, 1] to a grid of latent tokens
``(B, h w, D)`` and back.

- :class:`Flux2AutoencoderCodec`: the FLUX.2 autoencoder as FLUX.2 [klein] uses it (latent mode,
  2x2 space-to-depth to 128 channels, normalised with the autoencoder's batch-norm running
  statistics; 16x downsampling, so 288x256 -> 18x16 tokens).
- :class:`PatchImageCodec`: parameter-free space-to-depth of ``p x p`` pixel patches
  (``D = 3 p^2``), exactly invertible, for laptop-scale runs.
- :class:`PCAPatchCodec`: a small linear autoencoder fitted to recorded frames (PCA of ``p x p``
  pixel patches), for laptop-scale runs that want fewer, denoised values a token.

All are frozen: the policy keeps them out of its state dict and optimizer and rebuilds them from
their own sources when a checkpoint loads. :func:`build_image_codec` picks one for a config.
"""

from __future__ import annotations

import hashlib

import torch
from diffusers import ConfigMixin, ModelMixin
from diffusers.configuration_utils import register_to_config
from einops import rearrange
from torch import Tensor, nn

from .loading import load_or_explain


def space_to_depth(x: Tensor, p: int) -> Tensor:
    """(B, C, h p, w p) -> (B, h w, C p p): one token per ``p x p`` patch, row-major over the grid."""
    return rearrange(x, "b c (h p) (w q) -> b (h w) (c p q)", p=p, q=p)


def depth_to_space(tokens: Tensor, grid: tuple[int, int], p: int) -> Tensor:
    """The inverse of :func:`space_to_depth` for a token grid ``(h, w)``."""
    return rearrange(tokens, "b (h w) (c p q) -> b c (h p) (w q)", h=grid[0], w=grid[1], p=p, q=p)


class PatchImageCodec(nn.Module):
    """Space-to-depth of ``p x p`` patches of the image mapped to [-1, 1]; ``D = 3 p^2``."""

    def __init__(self, patch_size: int):
        super().__init__()
        if patch_size < 1:
            raise ValueError(f"`patch_size` must be positive, got {patch_size}.")
        self.patch_size = patch_size

    @property
    def token_dim(self) -> int:
        return 3 * self.patch_size**2

    @property
    def downsample(self) -> int:
        return self.patch_size

    def encode(self, images: Tensor) -> Tensor:
        return space_to_depth(images * 2 - 1, self.patch_size)

    def decode(self, tokens: Tensor, grid: tuple[int, int]) -> Tensor:
        return ((depth_to_space(tokens, grid, self.patch_size) + 1) / 2).clamp(0, 1)


class Flux2AutoencoderCodec(nn.Module):
    """The frozen FLUX.2 autoencoder, used as FLUX.2 [klein] uses it.

    The latents' 2x2 space-to-depth and the row-major packing are those of diffusers'
    ``Flux2KleinPipeline`` (channel-major within a token: ``c * 4 + 2 i + j``).
    """

    def __init__(self, vae: nn.Module):
        super().__init__()
        self.vae = vae.requires_grad_(False).eval()

    @classmethod
    def from_pretrained(cls, path: str, subfolder: str | None, dtype: torch.dtype) -> Flux2AutoencoderCodec:
        from diffusers import AutoencoderKLFlux2

        vae = load_or_explain(
            lambda: AutoencoderKLFlux2.from_pretrained(path, subfolder=subfolder or None, torch_dtype=dtype),
            "the FLUX.2 autoencoder",
            path,
            "--policy.vae_path",
            subfolder,
        )
        return cls(vae)

    @property
    def token_dim(self) -> int:
        return self.vae.config.latent_channels * 4

    @property
    def downsample(self) -> int:
        return 2 ** (len(self.vae.config.block_out_channels) - 1) * 2

    def _bn_stats(self) -> tuple[Tensor, Tensor]:
        bn = self.vae.bn  # running statistics over the 4 C channels of the space-to-depth latents
        return bn.running_mean, torch.sqrt(bn.running_var + self.vae.config.batch_norm_eps)

    @torch.no_grad()
    def encode(self, images: Tensor) -> Tensor:
        latents = self.vae.encode((images * 2 - 1).to(self.vae.dtype)).latent_dist.mode()
        mean, std = self._bn_stats()
        return ((space_to_depth(latents, 2) - mean) / std).float()

    @torch.no_grad()
    def decode(self, tokens: Tensor, grid: tuple[int, int]) -> Tensor:
        mean, std = self._bn_stats()
        latents = depth_to_space(tokens.to(self.vae.dtype) * std + mean, grid, 2)
        images = self.vae.decode(latents, return_dict=False)[0]
        return ((images.float() + 1) / 2).clamp(0, 1)


class PCAPatchCodec(ModelMixin, ConfigMixin):
    """Tokens ``(B, h w, D)`` of ``p x p`` patches of an RGB image in [0, 1], by PCA.

    At laptop scale the FLUX.2 autoencoder is too slow and its 128-value tokens too wide for a tiny
    backbone, and raw pixel patches put every pixel's noise into the tokens. This codec keeps the
    ``D`` principal directions of the recorded patches (``D = 48`` keeps about 96% of the pixel
    variance of the demo's MetaWorld frames): a linear encoder ``z = P^T (x - m) / s`` and its exact
    least-squares inverse ``x = P s z + m`` (``P`` has orthonormal columns), with one scale ``s``
    that gives the tokens unit variance, as the FLUX.2 autoencoder's batch-norm statistics do.

    It is fitted once, before policy training (``patchwam-fit-codec``), and saved as a
    diffusers-style folder (``config.json`` + ``diffusion_pytorch_model.safetensors``) that
    ``--policy.image_codec=pca --policy.vae_path=DIR`` loads, frozen, like the FLUX.2 autoencoder.
    """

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

    def fingerprint(self) -> str:
        """A hash of the fitted codec (its size and its P, m, s): a refitted codec, whose components
        may come out flipped, has another fingerprint."""
        h = hashlib.sha256(f"{self.config.patch_size},{self.config.token_dim}".encode())
        for t in (self.basis, self.mean, self.scale):
            h.update(t.detach().float().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()[:16]

    @classmethod
    @torch.no_grad()
    def fit(cls, frames: Tensor, patch_size: int = 8, token_dim: int = 48) -> PCAPatchCodec:
        """Fit to frames ``(N, 3, H, W)`` in [0, 1] (H and W multiples of ``patch_size``)."""
        if frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(f"`frames` must be RGB images (N, 3, H, W), got shape {tuple(frames.shape)}.")
        if frames.shape[-2] % patch_size or frames.shape[-1] % patch_size:
            raise ValueError(
                f"Frames of {frames.shape[-2]}x{frames.shape[-1]} do not tile into {patch_size}-pixel patches."
            )
        codec = cls(patch_size, token_dim)
        patches = codec.patches.encode(frames.float()).reshape(-1, 3 * patch_size**2).double()
        if patches.shape[0] <= token_dim:
            raise ValueError(
                f"{patches.shape[0]} patches cannot determine {token_dim} components: record more frames."
            )
        mean = patches.mean(0)
        eigenvalues, eigenvectors = torch.linalg.eigh(torch.cov((patches - mean).T))
        order = eigenvalues.argsort(descending=True)[:token_dim]
        basis = eigenvectors[:, order]
        codec.basis.copy_(basis.float())
        codec.mean.copy_(mean.float())
        codec.scale.copy_(((patches - mean) @ basis).std().float())
        return codec


CHECKPOINT_COPY_HINT = (
    "The checkpoint folder is incomplete or damaged (an interrupted copy or download?): copy the whole "
    "folder again, or download it again with `hf download REPO_ID --force-download`."
)


def load_pca_codec(path: str, hint: str | None = None) -> PCAPatchCodec:
    """The codec saved by ``patchwam-fit-codec`` in a folder (or a Hub repository), frozen; ``hint``
    replaces the advice to fit one there."""
    codec = load_or_explain(
        lambda: PCAPatchCodec.from_pretrained(path),
        "a PCA image codec",
        path,
        "--policy.vae_path",
        hint=hint
        or f"Fit one to the training frames first: `patchwam-fit-codec --dataset-root DATA --output {path}`.",
    )
    return codec.eval().requires_grad_(False)


def build_image_codec(config, pca_folder: str | None = None) -> nn.Module:
    """The frozen image codec a PatchWAM config names; a ``pca`` codec from ``pca_folder`` (the one
    saved with a checkpoint) when given, else from ``vae_path``, and refused if its fingerprint is not
    the one recorded in ``image_codec_fingerprint``."""
    if config.image_codec == "patch":
        return PatchImageCodec(config.patch_size)
    if config.image_codec == "pca":
        path = pca_folder or config.vae_path
        codec = load_pca_codec(path, CHECKPOINT_COPY_HINT if pca_folder else None)
        expected = getattr(config, "image_codec_fingerprint", None)
        if expected and codec.fingerprint() != expected:
            where = "saved with the checkpoint, damaged" if pca_folder else "another codec"
            raise ValueError(
                f"The PCA image codec at {path} (fingerprint {codec.fingerprint()}; {where}) is not the "
                f"one this policy was trained with (fingerprint {expected}): another codec gives other "
                "tokens. Use the codec saved with the checkpoint (its `image_codec/` folder), or train "
                "again with this one."
            )
        return codec
    return Flux2AutoencoderCodec.from_pretrained(config.vae_path, config.vae_subfolder, config.compute_dtype)
