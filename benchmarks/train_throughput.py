"""Training throughput at laptop scale: what bf16 autocast and the batch size buy per second of CPU.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.train_throughput --output outputs/train_throughput

With a wall-clock budget (``benchmarks/policy_comparison.py``) the cost of an update matters as much
as its value. For PatchWAM (``cpu-small``, 64x64, 4-d state and actions: MetaWorld's) and LeRobot's
ACT and Diffusion Policy (the comparison's ``PEERS`` settings) it times one training update (forward,
backward, gradient clipping, AdamW step) in fp32 and under bf16 autocast, at each ``--batches``
size, interleaved round-robin in one process so that a shared machine's load falls on all alike:
p50 over ``--repeats`` updates after two warm-ups, samples per second, each configuration's rate
as a multiple of its model's fp32 rate at the first batch size, and what bounds it: the update's
FLOPs (torch's counter) and its time over those FLOPs at the matmul rate measured in the same run. PatchWAM's bf16 is
``--policy.dtype=bfloat16`` (fp32 master weights, autocast forward); the peers' is what LeRobot's
``--policy.use_amp=true`` does on this machine (accelerate's bf16 autocast).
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
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

from .harness import peers
from .harness.peers import ACT_DIM, IMAGE, STATE
from .harness.timing import flops, matmul_rate

MODELS = ("PatchWAM", "ACT", "Diffusion Policy")


def build(name: str, precision: str):
    """The model in training mode and the autocast its forward runs under."""
    if name == "PatchWAM":  # its own autocast, from its dtype
        return peers.build(name, K=10, dtype=precision).train(), contextlib.nullcontext
    policy = peers.build(name, K=10).train()  # K: inference only
    if precision == "bfloat16":
        return policy, lambda: torch.autocast("cpu", dtype=torch.bfloat16)
    return policy, contextlib.nullcontext


def training_batch(name: str, policy, batch: int) -> dict:
    """A batch shaped as ``lerobot-train`` hands it to each policy (its own time axes)."""
    g = torch.Generator().manual_seed(0)
    cfg = policy.config
    if name == "PatchWAM":  # the current frame and the future one; an action chunk
        frames, horizon = 2, cfg.chunk_size
    elif name == "ACT":
        frames, horizon = None, cfg.chunk_size
    else:  # Diffusion Policy: n_obs_steps frames, a horizon of actions
        frames, horizon = cfg.n_obs_steps, cfg.horizon
    lead = (batch, frames) if frames else (batch,)
    out = {
        OBS_IMAGE: torch.rand(*lead, 3, IMAGE, IMAGE, generator=g),
        OBS_STATE: torch.randn(*lead, STATE, generator=g),
        ACTION: torch.randn(batch, horizon, ACT_DIM, generator=g),
        "action_is_pad": torch.zeros(batch, horizon, dtype=torch.bool),
        "task": ["Open the drawer"] * batch,
    }
    return out


def update_call(policy, batch: dict, ctx):
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)

    def call():
        with ctx():
            loss, _ = policy.forward(dict(batch))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)

    return call


def main(argv: list[str] | None = None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/train_throughput"))
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    p.add_argument("--batches", type=int, nargs="+", default=[8, 16, 32])
    p.add_argument("--precisions", nargs="+", default=["float32", "bfloat16"])
    p.add_argument("--repeats", type=int, default=10)
    args = p.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    rows, calls = [], []
    for name in args.models:
        for precision in args.precisions:
            policy, ctx = build(name, precision)
            for B in args.batches:
                calls.append(update_call(policy, training_batch(name, policy, B), ctx))
                rows.append({"model": name, "precision": precision, "batch": B})
    times = [[] for _ in calls]
    for r in range(args.repeats + 2):
        for i, call in enumerate(calls):
            t = time.perf_counter()
            call()
            if r >= 2:
                times[i].append(time.perf_counter() - t)
    rate = {p: matmul_rate(getattr(torch, p)) for p in args.precisions}  # in the same run
    for row, t, call in zip(rows, times, calls):
        row["p50_s"] = float(np.percentile(t, 50))
        row["samples_per_s"] = row["batch"] / row["p50_s"]
        row["gflop"] = flops(call) / 1e9  # forward and backward of one update
        row["x_floor"] = row["p50_s"] / (row["gflop"] * 1e9 / rate[row["precision"]])
    for row in rows:
        base = next(r for r in rows if r["model"] == row["model"])
        row["rate_over_fp32_first_batch"] = row["samples_per_s"] / base["samples_per_s"]
    result = {
        "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s)",
        "matmul_gflop_per_s": {p: r / 1e9 for p, r in rate.items()},
        "rows": rows,
    }
    (args.output / "results.json").write_text(json.dumps(result, indent=2))
    lines = [
        "| model | precision | batch | update p50 (s) | samples/s | rate / fp32 first batch | GFLOP / update | x floor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['model']} | {r['precision']} | {r['batch']} | {r['p50_s']:.3f} | {r['samples_per_s']:.1f} | "
        f"{r['rate_over_fp32_first_batch']:.2f} | {r['gflop']:.1f} | {r['x_floor']:.1f} |"
        for r in rows
    ]
    rates = ", ".join(f"{p} {r / 1e9:.0f}" for p, r in rate.items())
    lines += [
        "",
        f"Matmul rate in the same run (1024 x 1024, GFLOP/s): {rates}. x floor: the update's time over its FLOPs at that rate.",
    ]
    (args.output / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
