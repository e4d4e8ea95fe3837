"""PatchWAM's frozen encoders: image codecs, camera composition, and text encoders.

Image codecs map a composed RGB frame in [0, 1] to a grid of latent tokens ``(B, h w, D)`` and back:

- :class:`Flux2AutoencoderCodec`: the FLUX.2 autoencoder as FLUX.2 [klein] uses it (latent mode,
  2x2 patchify to 128 channels, normalised with the autoencoder's batch-norm running statistics;
  16x downsampling, so 288x256 -> 18x16 tokens).
- :class:`PatchImageCodec`: parameter-free space-to-depth of ``p x p`` pixel patches (``D = 3 p^2``),
  exactly invertible, for laptop-scale runs.

Text encoders map one instruction to ``(n, width)`` features:

- :class:`Qwen3TextEncoder`: Qwen3 through transformers as FLUX.2 [klein] does it (chat template,
  hidden states of layers 9, 18, 27 concatenated: 3 x 2560 = 7680 for Qwen3-4B).
- :class:`HashedWordTextEncoder`: a fixed random embedding per word, derived from the word itself;
  no download, no parameters, and different instructions get different features.

All of them are frozen: the policy keeps them out of its state dict and its optimizer, and they
are rebuilt from their own sources when a checkpoint loads.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


# ---------------------------------------------------------------------------------------------
# Camera composition
# ---------------------------------------------------------------------------------------------
def default_camera_layout(camera_keys: Sequence[str]) -> list[list[str]]:
    """The paper's layout: the first camera on top, the others side by side below it."""
    keys = list(camera_keys)
    return [keys] if len(keys) == 1 else [keys[:1], keys[1:]]


def check_camera_layout(layout: list[list[str]], image_size: tuple[int, int], multiple: int) -> None:
    """Raise if the composed image cannot be split into the layout's cells or tiled by the codec."""
    H, W = image_size
    if H % multiple or W % multiple:
        raise ValueError(
            f"The image codec tiles images in blocks of {multiple} pixels, but `image_size` is "
            f"{H}x{W}. Choose an `image_size` whose height and width are multiples of {multiple}."
        )
    if not layout or any(not row for row in layout):
        raise ValueError(f"The camera layout {layout} has an empty row.")
    if H % len(layout):
        raise ValueError(f"`image_size` height {H} does not divide into {len(layout)} camera rows.")
    for row in layout:
        if W % len(row):
            raise ValueError(f"`image_size` width {W} does not divide into the {len(row)} cameras of row {row}.")


def compose_cameras(images: dict[str, Tensor], layout: list[list[str]], image_size: tuple[int, int]) -> Tensor:
    """Resize each camera into its cell of the layout and paste the cells into one image.

    ``images`` maps camera keys to (B, 3, h, w) tensors of any size; returns (B, 3, H, W).
    """
    H, W = image_size
    rows = []
    for row in layout:
        cell = (H // len(layout), W // len(row))
        cells = []
        for key in row:
            img = images[key].float()
            if tuple(img.shape[-2:]) != cell:
                img = F.interpolate(img, size=cell, mode="bilinear", antialias=True, align_corners=False)
            cells.append(img)
        rows.append(torch.cat(cells, dim=-1))
    return torch.cat(rows, dim=-2)


# ---------------------------------------------------------------------------------------------
# Image codecs
# ---------------------------------------------------------------------------------------------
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
        x = F.pixel_unshuffle(images * 2 - 1, self.patch_size)  # (B, 3 p^2, h, w)
        return x.flatten(2).transpose(1, 2)

    def decode(self, tokens: Tensor, grid: tuple[int, int]) -> Tensor:
        x = tokens.transpose(1, 2).unflatten(2, grid)
        return ((F.pixel_shuffle(x, self.patch_size) + 1) / 2).clamp(0, 1)


class Flux2AutoencoderCodec(nn.Module):
    """The frozen FLUX.2 autoencoder, used as FLUX.2 [klein] uses it."""

    def __init__(self, vae: nn.Module):
        super().__init__()
        self.vae = vae.requires_grad_(False).eval()

    @classmethod
    def from_pretrained(cls, path: str, subfolder: str | None, dtype: torch.dtype) -> Flux2AutoencoderCodec:
        from diffusers import AutoencoderKLFlux2

        try:
            vae = AutoencoderKLFlux2.from_pretrained(path, subfolder=subfolder or None, torch_dtype=dtype)
        except (OSError, ValueError) as err:
            raise OSError(
                f"Could not load the FLUX.2 autoencoder '{path}' (subfolder '{subfolder}'): "
                f"{type(err).__name__}. Download it first (for example `hf download {path}`) or pass a "
                "local folder with `--policy.vae_path=DIR`; for a CPU run without downloads use "
                "`--policy.preset=cpu-small`, whose patch codec needs no weights."
            ) from None
        return cls(vae)

    @property
    def token_dim(self) -> int:
        return self.vae.config.latent_channels * 4

    @property
    def downsample(self) -> int:
        return 2 ** (len(self.vae.config.block_out_channels) - 1) * 2

    def _bn_stats(self, like: Tensor) -> tuple[Tensor, Tensor]:
        bn = self.vae.bn
        mean = bn.running_mean.view(1, -1, 1, 1).to(like)
        std = torch.sqrt(bn.running_var.view(1, -1, 1, 1) + self.vae.config.batch_norm_eps).to(like)
        return mean, std

    @torch.no_grad()
    def encode(self, images: Tensor) -> Tensor:
        from diffusers import Flux2KleinPipeline

        x = (images * 2 - 1).to(self.vae.dtype)
        latents = self.vae.encode(x).latent_dist.mode()
        latents = Flux2KleinPipeline._patchify_latents(latents)
        mean, std = self._bn_stats(latents)
        latents = (latents - mean) / std
        return Flux2KleinPipeline._pack_latents(latents).float()

    @torch.no_grad()
    def decode(self, tokens: Tensor, grid: tuple[int, int]) -> Tensor:
        from diffusers import Flux2KleinPipeline

        latents = tokens.transpose(1, 2).unflatten(2, grid).to(self.vae.dtype)
        mean, std = self._bn_stats(latents)
        latents = Flux2KleinPipeline._unpatchify_latents(latents * std + mean)
        images = self.vae.decode(latents, return_dict=False)[0]
        return ((images.float() + 1) / 2).clamp(0, 1)


# ---------------------------------------------------------------------------------------------
# Text encoders
# ---------------------------------------------------------------------------------------------
class HashedWordTextEncoder(nn.Module):
    """One fixed Gaussian vector per word, seeded by the word's CRC32: no weights to download.

    Word order reaches the backbone through the text tokens' rotary index, so "open the drawer" and
    "drawer the open" differ; distinct words give nearly orthogonal features.
    """

    def __init__(self, width: int, max_tokens: int, seed: int = 0):
        super().__init__()
        self.width, self.max_tokens, self.seed = width, max_tokens, seed

    def words(self, text: str) -> list[str]:
        return re.findall(r"\w+|[^\w\s]", text.lower())[: self.max_tokens]

    def forward(self, text: str) -> Tensor:
        rows = []
        for word in self.words(text):
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + zlib.crc32(word.encode()))
            rows.append(torch.randn(self.width, generator=g))
        return torch.stack(rows) if rows else torch.zeros(0, self.width)


class Qwen3TextEncoder(nn.Module):
    """Qwen3 features as FLUX.2 [klein] computes them, for one instruction without padding.

    The instruction is wrapped in the chat template (generation prompt on, thinking off),
    truncated to ``max_tokens``, and the hidden states of ``layers`` are concatenated per token.
    """

    def __init__(self, model: nn.Module, tokenizer, layers: Sequence[int], max_tokens: int):
        super().__init__()
        num_layers = model.config.num_hidden_layers
        if not layers or max(layers) > num_layers or min(layers) < 0:
            raise ValueError(f"Text layers {list(layers)} must lie in [0, {num_layers}] for this Qwen3 model.")
        self.model = model.requires_grad_(False).eval()
        self.tokenizer = tokenizer
        self.layers = tuple(layers)
        self.max_tokens = max_tokens
        self.width = len(self.layers) * model.config.hidden_size

    @classmethod
    def from_pretrained(
        cls, path: str, model_subfolder: str, tokenizer_subfolder: str, layers, max_tokens: int, dtype
    ) -> Qwen3TextEncoder:
        from transformers import AutoModelForCausalLM, AutoTokenizer

        try:
            tokenizer = AutoTokenizer.from_pretrained(path, subfolder=tokenizer_subfolder or "")
            model = AutoModelForCausalLM.from_pretrained(path, subfolder=model_subfolder or "", dtype=dtype)
        except (OSError, ValueError) as err:
            raise OSError(
                f"Could not load the Qwen3 text encoder '{path}' (subfolders '{model_subfolder}', "
                f"'{tokenizer_subfolder}'): {type(err).__name__}. Download it first (for example "
                f"`hf download {path}`) or pass a local folder with `--policy.text_encoder_path=DIR`; "
                "for a CPU run without downloads use `--policy.preset=cpu-small`."
            ) from None
        return cls(model, tokenizer, layers, max_tokens)

    @torch.no_grad()
    def forward(self, text: str) -> Tensor:
        prompt = self.tokenizer.apply_chat_template(
            [{"role": "user", "content": text}], tokenize=False, add_generation_prompt=True, enable_thinking=False
        )
        ids = self.tokenizer(prompt, return_tensors="pt", truncation=True, max_length=self.max_tokens)
        ids = {k: v.to(self.model.device) for k, v in ids.items()}
        out = self.model(**ids, output_hidden_states=True, use_cache=False)
        feats = torch.cat([out.hidden_states[k][0] for k in self.layers], dim=-1)
        return feats.float()


class TextFeatureCache:
    """Encodes each distinct instruction once and pads a batch of them to ``max_tokens``."""

    def __init__(self, encoder: nn.Module, max_tokens: int):
        self.encoder, self.max_tokens = encoder, max_tokens
        self._cache: dict[str, Tensor] = {}

    def __call__(self, texts: Sequence[str], device) -> tuple[Tensor, Tensor]:
        """Returns features (B, max_tokens, width), zero past each length, and lengths (B,)."""
        feats = []
        for text in texts:
            if text not in self._cache:
                self._cache[text] = self.encoder(text)[: self.max_tokens].detach().cpu()
            feats.append(self._cache[text])
        lengths = torch.tensor([f.shape[0] for f in feats], device=device)
        out = torch.zeros(len(feats), self.max_tokens, self.encoder.width, device=device)
        for i, f in enumerate(feats):
            out[i, : f.shape[0]] = f.to(device)
        return out, lengths

