"""Parameter counts of every preset, and the CPU preset's training-step and one-chunk inference time.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_core [--batch-size 8] [--repeats 10]

Times are medians over ``--repeats`` runs after two warm-up runs, all in one process; the K=20 / K=10
inference ratio is measured in the same run. Paper-scale counts are taken on the meta device (no
weights are allocated or downloaded).
"""

from __future__ import annotations

import argparse
import json
import platform

import torch
from diffusers import AutoencoderKLFlux2, Flux2Transformer2DModel
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

from lerobot_patchwam.core.backbone import backbone_config
from lerobot_patchwam.core.image_codecs import Flux2AutoencoderCodec, build_image_codec
from lerobot_patchwam.core.text_encoders import build_text_encoder
from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
from lerobot_patchwam.presets import BACKBONES

from .harness.timing import median_time

CAM = OBS_IMAGE
QWEN3_4B_TEXT_WIDTH = 3 * 2560  # hidden states of 3 layers of Qwen3-4B


def count_parameters(preset: str, action_dim: int, state_dim: int) -> dict:
    """Trainable parameters (transformer + W_s) of a preset, built on the meta device."""
    cfg = PatchWAMConfig(preset=preset, device="cpu")
    with torch.device("meta"):  # the FLUX.2 autoencoder's architecture (diffusers' defaults), no weights
        codec = (
            Flux2AutoencoderCodec(AutoencoderKLFlux2())
            if cfg.image_codec == "flux2_vae"
            else build_image_codec(cfg)
        )
    token_dim = codec.token_dim
    text_dim = QWEN3_4B_TEXT_WIDTH if cfg.text_encoder == "qwen3" else build_text_encoder(cfg).width
    with torch.device("meta"):
        tr = Flux2Transformer2DModel(**backbone_config(cfg.backbone, token_dim, text_dim))
    transformer = sum(p.numel() for p in tr.parameters())
    state_proj = state_dim * text_dim + text_dim
    return {
        "preset": preset,
        "backbone": cfg.backbone,
        "transformer": transformer,
        "state_projection": state_proj,
        "trainable_total": transformer + state_proj,
        "action_codec": 0,
    }


def time_cpu_preset(
    batch_size: int, repeats: int, image: int = 64, action_dim: int = 4, state_dim: int = 4
) -> dict:
    inputs = {
        CAM: PolicyFeature(FeatureType.VISUAL, (3, image, image)),
        OBS_STATE: PolicyFeature(FeatureType.STATE, (state_dim,)),
    }
    outputs = {ACTION: PolicyFeature(FeatureType.ACTION, (action_dim,))}
    cfg = PatchWAMConfig(preset="cpu-small", input_features=inputs, output_features=outputs, device="cpu")
    torch.manual_seed(0)
    policy = PatchWAMPolicy(cfg)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    H = cfg.chunk_size
    batch = {
        CAM: torch.rand(batch_size, 2, 3, image, image),
        OBS_STATE: torch.randn(batch_size, 2, state_dim),
        ACTION: torch.randn(batch_size, H, action_dim),
        "action_is_pad": torch.zeros(batch_size, H, dtype=torch.bool),
        "task": ["Open a drawer"] * batch_size,
    }
    obs = {
        CAM: torch.rand(1, 3, image, image),
        OBS_STATE: torch.randn(1, state_dim),
        "task": ["Open a drawer"],
    }

    def train_step():
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        opt.zero_grad()

    policy.train()
    step = median_time(train_step, repeats)
    policy.eval()
    out = {"sequence_tokens": policy.layout.num_tokens, "train_batch_size": batch_size, "train_step_s": step}
    for K in (10, 20):
        policy.config.num_inference_steps = K
        out[f"chunk_K{K}_s"] = median_time(lambda: policy.predict_action_chunk(obs), repeats)
    out["chunk_K20_over_K10"] = out["chunk_K20_s"] / out["chunk_K10_s"]
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    counts = [count_parameters(p, action_dim=14, state_dim=14) for p in ("paper", "cpu-small", "tiny")]
    timing = time_cpu_preset(args.batch_size, args.repeats)
    result = {
        "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread",
        "parameters": counts,
        "cpu_small_timing": timing,
        "backbones": sorted(BACKBONES),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
