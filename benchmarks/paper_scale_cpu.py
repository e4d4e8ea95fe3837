"""The paper-size path on a CPU: FLUX.2 [klein] 4B with random bf16 weights and the paper's
721-token layout (text 128 + state, 288 + 288 frame tokens, 16 actions).

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.paper_scale_cpu --output outputs/paper_scale_cpu

Builds the `paper` preset's transformer on the meta device and materialises it in bf16 on the CPU
(7.75 GB; random weights of the released model's shapes, nothing downloaded; see
``benchmarks/harness/paper_model.py``), then times, with the peak resident memory of the process: one
forward pass of the whole sequence and one Euler step of the sampler in the paper's `noisy` mode,
and for `prefix_conditioning=clean` the prefix pass and one cached step. It is the proof that the
paper-size code path runs; one core of a shared 2-core machine makes the times rough.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import time
from pathlib import Path

import torch

from .harness.paper_model import build, inputs


def peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/paper_scale_cpu"))
    p.add_argument("--backbone", default="flux2-klein-4b")
    args = p.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    result = {
        "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s)"
    }
    t0 = time.perf_counter()
    model = build("patchwam", "noisy", args.backbone, torch.bfloat16, "cpu").eval()
    result.update(build_s=time.perf_counter() - t0, parameters=sum(p.numel() for p in model.parameters()))
    x = inputs(model, 1, "cpu")
    text, mask, x_ref = x["text_block"], x["mask"], x["x_ref"]
    lay = model.layout
    noisy_x, u = torch.randn_like(x_ref), torch.randn(1, lay.horizon, x_ref.shape[-1])
    sigma = torch.full((1,), 0.7)
    with torch.no_grad():
        for mode in ("noisy", "clean"):
            model.config.prefix_conditioning = mode  # the same weights in both modes
            row = {"sequence_tokens": lay.num_tokens}
            row["forward_s"] = timed(lambda: model.velocity(text, mask, x_ref, noisy_x, u, sigma, sigma))
            row["euler_step_s"] = timed(lambda: model.sample(text, mask, x_ref, num_steps=1))
            if mode == "clean":
                P = lay.x_ref.stop
                holder = {}
                row["prefix_pass_s"] = timed(
                    lambda: holder.setdefault(
                        "p", model.backbone.record_prefix(text, x_ref, mask[:, :, :P, :P])
                    )
                )
                row["cached_step_s"] = timed(
                    lambda: model.cached_velocity(holder["p"], mask, noisy_x, u, sigma)
                )
            row["peak_rss_gb"] = peak_rss_gb()
            result[mode] = row
            print(mode, json.dumps(row), flush=True)
    (args.output / "results.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
