"""The one preset table: what ``--policy.preset`` sets, the backbone architectures it names, the
dtypes and the choices the configuration fields take.

This module holds data only, so that the configurations import it without importing the model.
"""

from __future__ import annotations

from typing import Any

import torch

FLUX2_KLEIN_BASE_4B = "black-forest-labs/FLUX.2-klein-base-4B"
RANDOM_INIT = "random"

IMAGE_CODECS = ("flux2_vae", "patch", "pca")
TEXT_ENCODERS = ("qwen3", "hashed", "wordllama")
WORDLLAMA_WIDTHS = (64, 128, 256)  # WordLlama's nested widths, cut from its 256-wide table
ACTION_INTERFACES = ("patch", "learned_linear")
ATTENTION_MODES = ("joint", "isolated")
PREFIX_CONDITIONINGS = ("noisy", "clean")
ACTION_OBJECTIVES = ("flow", "regression")  # the paper's, and the one-level control
NOISE_LEVEL_WEIGHTS = ("paper", "uniform")  # Eq. 11, and w = 1
AUGMENTATIONS = ("standard", "libero", "clean_to_random")  # core/augmentation.py's recipes (Appendix E)
TORCH_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}

# Transformer architectures by name (the ``backbone`` field). Widths that follow the codecs
# (``in_channels``, ``joint_attention_dim``) are set from the image codec and the text encoder.
# name: double-stream blocks, single-stream blocks, heads, head width, MLP ratio.
_ARCHITECTURES = {
    "flux2-klein-4b": (5, 20, 24, 128, 3.0),  # FLUX.2 [klein] 4B: 3,875,544,576 parameters
    "cpu-small": (2, 4, 4, 64, 3.0),  # laptop scale: width 256, trains in minutes on a 2-core CPU
    "tiny": (1, 1, 2, 32, 2.0),  # for tests: one block of each kind, width 64
}
BACKBONES: dict[str, dict[str, Any]] = {
    name: dict(
        num_layers=double,
        num_single_layers=single,
        num_attention_heads=heads,
        attention_head_dim=head_dim,
        mlp_ratio=mlp_ratio,
        axes_dims_rope=(head_dim // 4,) * 4,  # FLUX.2's 4 rotary axes split the head width evenly
        rope_theta=2000,
        guidance_embeds=False,
    )
    for name, (double, single, heads, head_dim, mlp_ratio) in _ARCHITECTURES.items()
}

# What each preset sets. Configuration fields left ``None`` take these values; ``expert_width`` is
# read by the dual-expert control only (paper: 1024 beside the 3072-wide FLUX.2 [klein] 4B).
# The laptop presets share a random backbone, 8x8 pixel patches and hashed words.
_LAPTOP = dict(
    pretrained_backbone=RANDOM_INIT,
    image_codec="patch",
    patch_size=8,
    max_text_tokens=16,
    text_encoder="hashed",
    dtype="float32",
    optimizer_lr=3e-4,
)
# fmt: off
_CPU_SMALL = dict(_LAPTOP, backbone="cpu-small", image_size=(64, 64), text_width=256, num_inference_steps=10,
                  scheduler_warmup_steps=50, scheduler_decay_steps=2_000, expert_width=128)
_TINY = dict(_LAPTOP, backbone="tiny", image_size=(32, 32), text_width=64, num_inference_steps=4,  # tests, smoke runs
             scheduler_warmup_steps=10, scheduler_decay_steps=1_000, expert_width=32)
# fmt: on
PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(
        backbone="flux2-klein-4b",
        pretrained_backbone=FLUX2_KLEIN_BASE_4B,
        image_codec="flux2_vae",
        vae_path=FLUX2_KLEIN_BASE_4B,
        image_size=(288, 256),
        max_text_tokens=128,
        text_encoder="qwen3",
        text_encoder_path=FLUX2_KLEIN_BASE_4B,
        dtype="bfloat16",
        num_inference_steps=20,
        optimizer_lr=1e-4,
        scheduler_warmup_steps=1_000,
        scheduler_decay_steps=100_000,
        expert_width=1024,
    ),
    "cpu-small": _CPU_SMALL,
    "tiny": _TINY,
}
