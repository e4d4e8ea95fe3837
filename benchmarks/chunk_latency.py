"""Chunk latency of PatchWAM's two prefix modes, the dual-expert control, and LeRobot's ACT and
Diffusion Policy, side by side in one process, against the machine's compute floor.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.chunk_latency --output outputs/latency

For each model and each number of solver steps K (5, 10, 20; ACT has no solver) it times one
chunk (``reset`` + ``select_action``: the call a rollout makes when its queue is empty) at batch 1
and at the evaluation batch (10): p50 and p90 over ``--repeats`` calls after two warm-up calls.
The calls are interleaved (one call of every configuration per round), so that the load of a
shared machine falls on all of them alike and the ratios between them hold.
It counts the FLOPs of one chunk (``torch.utils.flop_counter``), measures the dense matmul rate of
this machine (fp32 and bf16, the same thread count) in the same run, and reports each time as a
multiple of its floor (FLOPs / rate). Levers measured on PatchWAM: bf16 autocast (AMX),
``torch.compile`` (a model named with the suffix `` compiled``, e.g. ``"PatchWAM clean compiled"``:
``--policy.compile_sampler``, diffusers' regional compilation of the transformer's blocks, fixed
shapes, compiled in the warm-up calls), flex attention (`` flex`` before it, e.g. ``"PatchWAM flex
compiled"``: diffusers' ``set_attention_backend("flex")``, which turns the boolean layout mask into
flex attention's block mask at each call; without compiling, flex attention runs unfused), and the bound on what caching can give, ``K (P + N) / (P + K N)`` for P prefix and N noisy
tokens.
Models are the `cpu-small` presets at 64x64 with 4-d state and actions (MetaWorld's); ACT and
Diffusion Policy get the sizes a careful CPU user would pick for such images (the settings of
``benchmarks/policy_comparison.py``'s ``PEERS``; ResNet-18 from scratch, nothing pretrained can be
downloaded).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch
from diffusers.models.attention_dispatch import _AttentionBackendRegistry

import lerobot_patchwam  # noqa: F401  (registers the policy types)
from lerobot_patchwam.commands.runner import own_process_tmp

from .harness.peers import build, observation
from .harness.timing import chunk_call, flops, matmul_rate


def attention_backend_of(transformer, backend: str) -> None:
    """diffusers' ``set_attention_backend`` for this model only: it also makes the backend the
    process's default, which models built later would then inherit; that part is undone."""
    before = _AttentionBackendRegistry.get_active_backend()[0]
    transformer.set_attention_backend(backend)
    _AttentionBackendRegistry.set_active_backend(before)


def timed_interleaved(calls: list, repeats: int) -> list[tuple[float, float]]:
    """(p50, p90) of each call, timed round-robin after two warm-up rounds."""
    times = [[] for _ in calls]
    for r in range(repeats + 2):
        for i, (call, ctx) in enumerate(calls):
            with ctx():
                t = time.perf_counter()
                call()
                if r >= 2:
                    times[i].append(time.perf_counter() - t)
    return [(float(np.percentile(t, 50)), float(np.percentile(t, 90))) for t in times]


@own_process_tmp()
def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/latency"))
    p.add_argument(
        "--models",
        nargs="+",
        default=["PatchWAM", "PatchWAM clean", "dual expert", "ACT", "Diffusion Policy"],
    )
    p.add_argument("--steps", type=int, nargs="+", default=[5, 10, 20])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 10])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument(
        "--precisions",
        nargs="+",
        default=["float32", "bfloat16"],
        choices=["float32", "bfloat16"],
        help="PatchWAM's precisions to time (the peers run in float32)",
    )
    args = p.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    rates = {"float32": matmul_rate(torch.float32), "bfloat16": matmul_rate(torch.bfloat16)}
    print(
        f"matmul: fp32 {rates['float32'] / 1e9:.0f} GFLOP/s, bf16 {rates['bfloat16'] / 1e9:.0f} GFLOP/s",
        flush=True,
    )
    rows, calls = [], []
    for name in args.models:
        for K in [0] if name == "ACT" else args.steps:
            policy = build(name.replace(" flex", "").removesuffix(" compiled"), max(K, 1))
            params = sum(p.numel() for p in policy.parameters())
            for B in args.batches:
                call = chunk_call(policy, observation(B))
                precisions = args.precisions if name.startswith("PatchWAM") else ("float32",)
                for precision in precisions:
                    ctx = (
                        (lambda: torch.autocast("cpu", dtype=torch.bfloat16))
                        if precision == "bfloat16"
                        else contextlib.nullcontext
                    )
                    with ctx():
                        f = flops(call)
                    row = {
                        "model": name,
                        "K": K or None,
                        "batch": B,
                        "precision": precision,
                        "parameters": params,
                        "flops": f,
                    }
                    if name.startswith("PatchWAM"):
                        lay = policy.layout
                        P, N = lay.x_ref.stop, lay.num_tokens - lay.x_ref.stop
                        row["cache_bound"] = K * (P + N) / (P + K * N)
                    rows.append(row)
                    calls.append((call, ctx))
            # `--policy.compile_sampler`, switched on after counting FLOPs (the counter does not see
            # compiled code): the blocks compile at the next chunk, a warm-up call
            policy.config.compile_sampler = name.endswith(" compiled")
            if " flex" in name:  # flex attention for every block, the same way, after counting FLOPs
                attention_backend_of(policy.model.backbone.transformer, "flex")
    for row, (p50, p90) in zip(rows, timed_interleaved(calls, args.repeats)):
        floor = row["flops"] / rates[row["precision"]]
        row.update(p50_s=p50, p90_s=p90, floor_s=floor, over_floor=p50 / floor)
        print(json.dumps(row), flush=True)
    for row in rows:  # ratios within this run, to the same K and batch in fp32
        for ref in ("PatchWAM", "dual expert"):
            base = [
                r
                for r in rows
                if r["model"] == ref
                and r["K"] == row["K"]
                and r["batch"] == row["batch"]
                and r["precision"] == "float32"
            ]
            if base and row["K"]:
                row[f"over_{ref.replace(' ', '_')}"] = row["p50_s"] / base[0]["p50_s"]
    result = {
        "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}, {torch.get_num_threads()} thread(s)",
        "matmul_flops_per_s": rates,
        "rows": rows,
    }
    (args.output / "results.json").write_text(json.dumps(result, indent=2))
    lines = [
        "| model | K | batch | precision | p50 (s) | p90 (s) | GFLOP | x floor | / PatchWAM | / dual | cache bound |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        fmt = lambda k: f"{r[k]:.2f}" if k in r else ""  # noqa: E731
        lines.append(
            f"| {r['model']} | {r['K'] or '-'} | {r['batch']} | {r['precision']} | {r['p50_s']:.4f} | {r['p90_s']:.4f} | "
            f"{r['flops'] / 1e9:.2f} | {r['over_floor']:.1f} | {fmt('over_PatchWAM')} | {fmt('over_dual_expert')} | {fmt('cache_bound')} |"
        )
    (args.output / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
