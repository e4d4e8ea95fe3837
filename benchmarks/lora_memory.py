"""What a LoRA fine-tune of the paper-size model trains and needs in memory, against full fine-tuning.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.lora_memory

The model is the paper preset's (FLUX.2 [klein] 4B, and the dual control's 1024-wide expert), built on
the meta device (``harness/paper_model.build_on_meta``: shapes only, so the script runs in seconds)
and wrapped by PEFT with the policy's default targets (``training/adapters.py``: LoRA on the
transformer's attention projections, the state projection and the dual's expert trained in full), as
``lerobot-train --policy.path=CKPT --peft.r=R`` wraps it. For r = 16 and r = 64 it gives the trainable
parameters and, per GPU at the paper's per-GPU batch of 8, by ``benchmarks/memory_table.py``'s method:

- weights: the frozen base in float32 (or bf16 with ``--policy.peft_base_dtype=bfloat16``: the FLUX.2
  transformer's frozen weights; the frozen originals PEFT keeps of the modules trained in full stay
  float32), the trainable parameters in float32; full fine-tuning: every parameter in float32;
- gradients (float32) and AdamW's two float32 states, of the trainable parameters only;
- activations: the bytes of every tensor autograd saves in one training pass at batch 1, block by
  block, times the batch; with gradient checkpointing ``sum(block inputs) + max(block) + the rest``.
  A frozen linear layer saves no input (it needs none for the gradient of its input), so LoRA saves
  less than full fine-tuning. The pass runs in bf16 (the saved tensors of bf16 autocast) on the meta
  device, where PyTorch would pick the math attention, which saves the S x S probabilities: the
  attention is routed to the memory-efficient kernel that takes PatchWAM's boolean mask on a GPU
  (``aten._scaled_dot_product_efficient_attention``: it saves queries, keys, values, output, log-sum-exp
  and the mask as a bias). The full fine-tuning rows reproduce the memory table's measured activations;
  the pass is the network's (``velocity``): the loss adds a few (B, 304, 128) tensors, under 1 MB;
- the frozen encoders, resident on the GPU in bf16: Qwen3-4B (its released dimensions) and the FLUX.2
  autoencoder (``AutoencoderKLFlux2``'s default configuration), which the memory table leaves out.

Whether a step fits one 24 GB or one 80 GB GPU uses the checkpointed total for PatchWAM and the
total without checkpointing for the dual control (its checkpointing is refused); CUDA's own context
and the allocator's fragmentation (a few hundred MB to a few GB) are not counted. Writes
``benchmarks/results/lora_memory.json`` (``--output``).
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import torch
import torch.nn.functional as F
from peft import LoraConfig, get_peft_model
from torch import nn
from torch.autograd.graph import saved_tensors_hooks

from lerobot_patchwam.commands.runner import own_process_tmp
from lerobot_patchwam.training.adapters import default_peft_targets

from . import memory_table
from .harness.paper_model import TEXT_DIM, TOKEN_DIM, build_on_meta

GB = 1024**3
GPUS_GB = (24, 80)
QWEN3_4B = dict(  # Qwen3-4B's config.json (the paper's text encoder, FLUX.2 [klein]'s)
    vocab_size=151936,
    hidden_size=2560,
    intermediate_size=9728,
    num_hidden_layers=36,
    num_attention_heads=32,
    num_key_value_heads=8,
    head_dim=128,
    tie_word_embeddings=True,
)


class Policy(nn.Module):
    """The model under the policy's attribute name, so that PEFT sees the policy's module names."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model


def numel(params) -> int:
    return sum(p.numel() for p in params)


def frozen_encoder_parameters() -> dict[str, int]:
    from accelerate import init_empty_weights
    from diffusers import AutoencoderKLFlux2
    from transformers import Qwen3Config, Qwen3ForCausalLM

    with init_empty_weights():
        qwen = Qwen3ForCausalLM(Qwen3Config(**QWEN3_4B))
        vae = AutoencoderKLFlux2()
    qwen.tie_weights()  # Qwen3-4B's output layer is its input embedding, as from_pretrained ties it
    return {"qwen3_4b": numel(qwen.parameters()), "flux2_autoencoder": numel(vae.parameters())}


def efficient_attention(query, key, value, attn_mask=None, dropout_p=0.0, is_causal=False, scale=None, **_):
    """SDPA as the GPU runs PatchWAM's masked attention: the boolean mask as an additive bias."""
    bias = None
    if attn_mask is not None:
        bias = torch.zeros(attn_mask.shape, dtype=query.dtype, device=query.device)
        bias = bias.expand(query.shape[0], query.shape[1], query.shape[2], key.shape[2])
    out = torch.ops.aten._scaled_dot_product_efficient_attention(
        query, key, value, bias, True, dropout_p, is_causal, scale=scale
    )
    return out[0]


class SavedBytes(memory_table.SavedBytes):
    """memory_table.py's counter of the bytes autograd saves, per block, for meta tensors: weights are
    told by identity (meta tensors share no address), an expanded tensor by its storage."""

    def __init__(self, parameters):
        super().__init__([])
        self.weights = {id(p) for p in parameters}

    def pack(self, t: torch.Tensor):
        if id(t) in self.weights or (t._base is not None and id(t._base) in self.weights):
            return None
        n = min(t.numel() * t.element_size(), t.untyped_storage().nbytes())  # an expanded bias: its storage
        if self.current is None:
            self.outside += n
        else:
            self.per_block[self.current] += n
        return None

    @contextmanager
    def watching(self, blocks):
        hooks = self.watch(blocks)
        try:
            with (
                saved_tensors_hooks(self.pack, lambda _: None),
                mock.patch.object(F, "scaled_dot_product_attention", efficient_attention),
            ):
                yield self
        finally:
            for h in hooks:
                h.remove()


def activation_bytes(policy: nn.Module, model: nn.Module) -> tuple[int, int]:
    """(without, with gradient checkpointing) bytes one training pass of ``model`` (inside ``policy``,
    wrapped by PEFT or not) saves at batch 1."""
    policy.to(device="meta", dtype=torch.bfloat16)  # bf16 autocast's saved tensors; requires_grad kept
    t = model.backbone.transformer
    lay, B = model.layout, 1
    meta = {"device": "meta", "dtype": torch.bfloat16}
    lengths = torch.full((B,), lay.max_text_tokens // 3)
    text_block = torch.empty(B, lay.num_text_slots, TEXT_DIM, **meta)
    mask = lay.attention_mask(lengths).to("meta")
    x_ref, x = (torch.empty(B, lay.num_frame_tokens, TOKEN_DIM, **meta) for _ in range(2))
    u = torch.empty(model.action_noise_shape(B), **meta)
    sigma = torch.empty(B, device="meta")
    counter = SavedBytes(policy.parameters())
    with counter.watching([*t.transformer_blocks, *t.single_transformer_blocks]):
        model.velocity(text_block, mask, x_ref, x, u, sigma, sigma)
    full = sum(counter.per_block) + counter.outside
    return full, sum(counter.inputs) + max(counter.per_block) + counter.outside


def row(kind: str, method: str, params: dict, act: tuple[int, int], encoders: int, batch: int) -> dict:
    """One method's memory per GPU, in GB (1024^3 bytes)."""
    P, T = params["total"], params["trainable"]
    if method == "full":
        weights = 4 * P
    elif method.endswith("bf16 base"):
        weights = 2 * params["frozen_transformer"] + 4 * (P - params["frozen_transformer"])
    else:
        weights = 4 * P
    r = {
        "model": kind,
        "method": method,
        "parameters": P,
        "trainable_parameters": T,
        "weights_gb": weights / GB,
        "gradients_gb": 4 * T / GB,
        "adamw_states_gb": 8 * T / GB,
        "batch": batch,
        "activations_gb": act[0] * batch / GB,
        "activations_checkpointed_gb": act[1] * batch / GB,
        "frozen_encoders_bf16_gb": encoders * 2 / GB,
    }
    states = r["weights_gb"] + r["gradients_gb"] + r["adamw_states_gb"] + r["frozen_encoders_bf16_gb"]
    r["total_gb"] = states + r["activations_gb"]
    r["total_checkpointed_gb"] = states + r["activations_checkpointed_gb"]
    # the dual control's checkpointing is refused: its step is the total without it
    r["step_gb"] = r["total_gb"] if kind == "patchwam_dual" else r["total_checkpointed_gb"]
    for gpu in GPUS_GB:
        r[f"fits_{gpu}gb"] = r["step_gb"] <= gpu
    return r


def lora_parameters(policy: nn.Module, model: nn.Module) -> dict:
    lora = numel(p for n, p in policy.named_parameters() if "lora_" in n)
    in_full = numel(p for n, p in policy.named_parameters() if ".modules_to_save." in n)
    transformer = model.backbone.transformer
    return {
        "total": numel(policy.parameters()),  # PEFT keeps the originals of the modules trained in full
        "trainable": numel(p for p in policy.parameters() if p.requires_grad),
        "lora": lora,
        "trained_in_full": in_full,
        "frozen_transformer": numel(p for p in transformer.parameters() if not p.requires_grad),
    }


@own_process_tmp()
def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("benchmarks/results/lora_memory.json"))
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--ranks", type=int, nargs="+", default=[16, 64])
    p.add_argument("--backbone", default="flux2-klein-4b")
    args = p.parse_args()
    start = time.perf_counter()
    encoders = frozen_encoder_parameters()
    rows = []
    for kind in ("patchwam", "patchwam_dual"):
        full = Policy(build_on_meta(kind, args.backbone))
        P = numel(full.parameters())
        params = {"total": P, "trainable": P, "frozen_transformer": 0}
        act = activation_bytes(full, full.model)
        rows.append(row(kind, "full", params, act, sum(encoders.values()), args.batch))
        for r in args.ranks:
            model = build_on_meta(kind, args.backbone)
            policy = get_peft_model(Policy(model), LoraConfig(r=r, **default_peft_targets(model)))
            params = lora_parameters(policy, model)
            act = activation_bytes(policy, model)
            for method in (f"lora r={r}", f"lora r={r}, bf16 base"):
                extra = {k: params[k] for k in ("lora", "trained_in_full")}
                rows.append({**row(kind, method, params, act, sum(encoders.values()), args.batch), **extra})
    for r in rows:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}), flush=True)
    result = {
        "backbone": args.backbone,
        "frozen_encoder_parameters": encoders,
        "seconds": time.perf_counter() - start,
        "rows": rows,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
