"""The prepared GPU check (one script, under 5 minutes on one H100): random-weight FLUX.2 [klein] 4B
with the paper's 721-token layout.

    python -m benchmarks.gpu_check --output outputs/gpu_check            # on the GPU machine
    python -m benchmarks.gpu_check --backbone tiny --device cpu --repeats 2   # a smoke run anywhere

1. Training: one step (forward, backward, AdamW) at batch 4 with fp32 master weights under bf16
   autocast — the package's training path — without and with gradient checkpointing: step time
   and peak memory (an out-of-memory is reported, not raised).
2. Inference: one chunk (K = 10 and K = 20) of PatchWAM `noisy`, PatchWAM `clean` (cached prefix)
   and the dual expert, with bf16 weights, batch 1: p50 and p90 over ``--repeats`` calls after a
   warm-up, peak memory, and the ratio to the compute floor (FLOPs counted with
   ``torch.utils.flop_counter`` over the dense bf16 rate: ``--peak-tflops``, 790 for one H100 SXM,
   or measured with a large matmul when not given).
Writes ``results.json`` and prints it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from .harness.paper_model import build, inputs


def sync(device):
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def reset_peak(device):
    if torch.device(device).type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()


def peak_gb(device) -> float | None:
    return torch.cuda.max_memory_allocated() / 1024**3 if torch.device(device).type == "cuda" else None


def measured_tflops(device, dtype) -> float:
    n = 8192 if torch.device(device).type == "cuda" else 1024
    a, b = (torch.randn(n, n, device=device, dtype=dtype) for _ in range(2))
    for _ in range(3):
        a @ b
    sync(device)
    t = time.perf_counter()
    for _ in range(10):
        a @ b
    sync(device)
    return 2 * n**3 * 10 / (time.perf_counter() - t) / 1e12


def train_step(backbone: str, device, checkpointing: bool, batch: int) -> dict:
    reset_peak(device)
    try:
        model = build("patchwam", "noisy", backbone, torch.float32, device).train()
        if checkpointing:
            model.backbone.transformer.enable_gradient_checkpointing()
        optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
        batch_inputs = inputs(model, batch, device)

        def step():
            with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16):
                loss, _ = model.loss(**batch_inputs)
            loss.backward()
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
            sync(device)

        step()  # warm-up (allocates the optimizer states)
        t = time.perf_counter()
        step()
        out = {"step_s": time.perf_counter() - t, "peak_gb": peak_gb(device)}
    except torch.OutOfMemoryError as err:
        out = {"error": f"out of memory: {str(err).splitlines()[0]}", "peak_gb": peak_gb(device)}
    finally:
        model = optimizer = None
        reset_peak(device)
    return out


def chunk(kind: str, mode: str, backbone: str, device, repeats: int, tflops: float) -> dict:
    reset_peak(device)
    model = build(kind, mode, backbone, torch.bfloat16, device).eval()
    x = inputs(model, 1, device)
    rows = {}
    for K in (10, 20):

        def call():
            with torch.no_grad(), torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16):
                model.sample(x["text_block"], x["mask"], x["x_ref"], K)
            sync(device)

        call()
        with FlopCounterMode(display=False) as counter:
            call()
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            call()
            times.append(time.perf_counter() - t)
        flops = counter.get_total_flops()
        p50 = float(np.percentile(times, 50))
        rows[f"K{K}"] = {
            "p50_s": p50,
            "p90_s": float(np.percentile(times, 90)),
            "tflop": flops / 1e12,
            "floor_s": flops / (tflops * 1e12),
            "over_floor": p50 / (flops / (tflops * 1e12)),
        }
    rows["peak_gb"] = peak_gb(device)
    return rows


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/gpu_check"))
    p.add_argument("--backbone", default="flux2-klein-4b")
    p.add_argument("--device", default="cuda")
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--peak-tflops", type=float, default=None, help="dense bf16 TFLOP/s (H100 SXM: 790)")
    args = p.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    measured = measured_tflops(device, torch.bfloat16)
    tflops = args.peak_tflops or measured
    result = {
        "device": name,
        "torch": torch.__version__,
        "measured_bf16_tflops": measured,
        "floor_tflops": tflops,
    }
    for checkpointing in (False, True):
        result[f"train_step_batch{args.batch}_checkpointing_{checkpointing}"] = train_step(
            args.backbone, device, checkpointing, args.batch
        )
        print(json.dumps(result), flush=True)
    for kind, mode in (("patchwam", "noisy"), ("patchwam", "clean"), ("patchwam_dual", "clean")):
        result[f"chunk_{kind}_{mode}"] = chunk(kind, mode, args.backbone, device, args.repeats, tflops)
        print(json.dumps(result), flush=True)
    (args.output / "results.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
