"""What a full fine-tune needs in memory, per preset: parameters, weights, gradients, AdamW states,
and activations with and without gradient checkpointing, at the paper's per-GPU batch.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.memory_table --output outputs/memory

Weights and gradients are fp32 (the package keeps fp32 master weights and computes under bf16
autocast), AdamW keeps two fp32 states. Activations are measured, not estimated: one forward pass
of the real model at batch 1 with random bf16 weights (7.75 GB for the paper preset, so that it fits
this machine; activations are bf16 under autocast either way), counting the bytes of every tensor autograd saves for the backward pass, block by
block (saved-tensor hooks that keep only the size, so nothing is held). Without checkpointing the
backward pass holds all of them; with it, each block keeps only its inputs and one block's
activations are rebuilt at a time: ``sum(block inputs) + max(block activations) + the rest``.
Activations grow linearly with the batch, so the batch-1 figure is multiplied by ``--batch``
(8 per GPU in all of the paper's runs: 128 on 16 GPUs, 256 on 32, 64 on 8).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from torch.autograd.graph import saved_tensors_hooks

from .harness.paper_model import build, inputs

GB = 1024**3


class SavedBytes:
    """Bytes of the tensors autograd saves, attributed to the block being run."""

    def __init__(self, parameters):
        self.weights = {
            p.untyped_storage().data_ptr() for p in parameters
        }  # saved weights are not activations
        self.per_block: list[int] = []
        self.inputs: list[int] = []
        self.outside = 0
        self.current: int | None = None

    def pack(self, t: torch.Tensor):
        if t.untyped_storage().data_ptr() in self.weights:
            return None
        n = t.numel() * t.element_size()
        if self.current is None:
            self.outside += n
        else:
            self.per_block[self.current] += n
        return None  # keep the size only: nothing is held for a backward pass that never runs

    def watch(self, blocks) -> list:
        """Attribute what each block saves to it; returns the hooks' handles."""
        handles = []
        for block in blocks:

            def pre(module, args, kwargs):
                self.current = len(self.per_block)
                self.per_block.append(0)
                tensors = [a for a in (*args, *kwargs.values()) if isinstance(a, torch.Tensor)]
                self.inputs.append(sum(a.numel() * a.element_size() for a in tensors[:2]))

            def post(module, args, kwargs, output):
                self.current = None

            handles.append(block.register_forward_pre_hook(pre, with_kwargs=True))
            handles.append(block.register_forward_hook(post, with_kwargs=True))
        return handles


def activations(backbone: str, kind: str) -> dict:
    model = build(kind, "noisy", backbone, torch.bfloat16, "cpu").train()
    t = model.backbone.transformer
    counter = SavedBytes(model.parameters())
    counter.watch([*t.transformer_blocks, *t.single_transformer_blocks])
    x = inputs(model, 1, "cpu")
    with saved_tensors_hooks(counter.pack, lambda _: None), torch.autocast("cpu", dtype=torch.bfloat16):
        model.loss(**x)
    full = sum(counter.per_block) + counter.outside
    checkpointed = sum(counter.inputs) + max(counter.per_block) + counter.outside
    params = sum(p.numel() for p in model.parameters())
    return {
        "parameters": params,
        "activations_batch1_gb": full / GB,
        "activations_checkpointed_batch1_gb": checkpointed / GB,
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/memory"))
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--backbones", nargs="+", default=["flux2-klein-4b", "tiny"])
    args = p.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    rows = []
    for backbone in args.backbones:
        for kind in ("patchwam", "patchwam_dual"):
            a = activations(backbone, kind)
            P = a["parameters"]
            row = {
                "backbone": backbone,
                "model": kind,
                "parameters": P,
                "weights_fp32_gb": 4 * P / GB,
                "gradients_fp32_gb": 4 * P / GB,
                "adamw_states_gb": 8 * P / GB,
                "batch": args.batch,
                "activations_gb": a["activations_batch1_gb"] * args.batch,
                "activations_checkpointed_gb": a["activations_checkpointed_batch1_gb"] * args.batch,
            }
            states = row["weights_fp32_gb"] + row["gradients_fp32_gb"] + row["adamw_states_gb"]
            row["total_gb"] = states + row["activations_gb"]
            row["total_checkpointed_gb"] = states + row["activations_checkpointed_gb"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    (args.output / "results.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
