"""PatchWAM and the dual expert at a named backbone size with random weights and random frozen-
encoder outputs of the released shapes, for the paper-scale benchmarks (no download needed).

The frozen encoders are not built: the text features (Qwen3-4B layers 9, 18, 27: 7680 wide) and
the frame tokens (FLUX.2 autoencoder: 128 wide, 18 x 16 for 288 x 256) are random tensors of their
shapes; everything the trainable model does with them is the package's real code.
"""

from __future__ import annotations

import torch
from diffusers import Flux2Transformer2DModel
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_patchwam.core.backbone import backbone_config
from lerobot_patchwam.core.layout import SequenceLayout
from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMModel
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualModel

TOKEN_DIM, TEXT_DIM, ACTION_DIM, STATE_DIM, GRID = 128, 3 * 2560, 14, 14, (18, 16)
SIZES = {  # backbone -> (text slots, token grid, expert width)
    "flux2-klein-4b": (128, GRID, 1024),
    "tiny": (16, (2, 2), 32),
}


def random_transformer(backbone: str, dtype: torch.dtype, device) -> Flux2Transformer2DModel:
    """The architecture on the meta device, materialised in ``dtype`` with N(0, 0.02) weights."""
    with torch.device("meta"):
        transformer = Flux2Transformer2DModel(**backbone_config(backbone, TOKEN_DIM, TEXT_DIM))
    transformer = transformer.to(dtype=dtype).to_empty(device=device)
    g = torch.Generator(device=device).manual_seed(0)
    with torch.no_grad():
        for p in transformer.parameters():
            p.normal_(0, 0.02, generator=g)
    return transformer


def build(kind: str, mode: str, backbone: str, dtype: torch.dtype, device) -> PatchWAMModel:
    """``kind``: ``patchwam`` or ``patchwam_dual``; ``mode``: its ``prefix_conditioning``."""
    cfg, model_cls, layout = _config(kind, mode, backbone, device)
    model = model_cls(cfg, random_transformer(backbone, dtype, device), layout, STATE_DIM, ACTION_DIM)
    return model.to(device=device, dtype=dtype)


def build_on_meta(kind: str, backbone: str, mode: str = "noisy") -> PatchWAMModel:
    """The model of :func:`build` with every parameter on the meta device (shapes, no memory, no
    values; accelerate's ``init_empty_weights``): for counting parameters and the bytes a training
    step saves, in seconds at paper size. Its parameters are float32, as the package keeps them."""
    from accelerate import init_empty_weights

    cfg, model_cls, layout = _config(kind, mode, backbone, "cpu")
    with init_empty_weights():
        transformer = Flux2Transformer2DModel(**backbone_config(backbone, TOKEN_DIM, TEXT_DIM))
        return model_cls(cfg, transformer, layout, STATE_DIM, ACTION_DIM)


def _config(kind: str, mode: str, backbone: str, device):
    slots, grid, expert_width = SIZES[backbone]
    features = {
        "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 16 * grid[0], 16 * grid[1])),
        "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))}
    config_cls, model_cls = (
        (PatchWAMDualConfig, PatchWAMDualModel)
        if kind == "patchwam_dual"
        else (PatchWAMConfig, PatchWAMModel)
    )
    extra = {"expert_width": expert_width} if kind == "patchwam_dual" else {"prefix_conditioning": mode}
    cfg = config_cls(
        input_features=features, output_features=outputs, device=str(device), max_text_tokens=slots, **extra
    )
    return cfg, model_cls, SequenceLayout(slots, grid, cfg.chunk_size, cfg.attention)


def inputs(model: PatchWAMModel, batch: int, device, text_length: int | None = None) -> dict:
    """Random prefix and targets of the model's layout: text block, mask, x_ref, x0, actions."""
    lay = model.layout
    g = torch.Generator(device=device).manual_seed(0)
    dtype = model.state_proj.weight.dtype
    lengths = torch.full((batch,), text_length or lay.max_text_tokens // 3, device=device)
    feats = torch.randn(batch, lay.max_text_tokens, TEXT_DIM, generator=g, device=device, dtype=dtype)
    state = torch.randn(batch, STATE_DIM, generator=g, device=device, dtype=dtype)

    def frame():
        return torch.randn(batch, lay.num_frame_tokens, TOKEN_DIM, generator=g, device=device)

    return {
        "text_block": model.text_block(
            feats, lengths, state
        ).detach(),  # reused across steps: no graph to W_s
        "mask": lay.attention_mask(lengths),
        "x_ref": frame(),
        "x0": frame(),
        "actions": torch.randn(batch, lay.horizon, ACTION_DIM, generator=g, device=device),
        "action_is_pad": torch.zeros(batch, lay.horizon, dtype=torch.bool, device=device),
    }
