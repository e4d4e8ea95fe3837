"""Timing a call, counting its FLOPs against the machine's matmul rate, and the latency of a saved
checkpoint's chunk."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path


def median_time(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def chunk_call(policy, obs: dict) -> Callable[[], None]:
    """One chunk: an empty queue, then ``select_action`` (what a rollout calls every few steps)."""
    import torch

    def call():
        policy.reset()
        with torch.no_grad():
            policy.select_action(dict(obs))

    return call


def chunk_latency(ckpt: Path, repeats: int = 5) -> float:
    """Median seconds of one chunk of a checkpoint at batch 1 (an empty queue, then ``select_action``),
    on a random observation of its input shapes, in this process (one thread under the benchmark's
    ``OMP_NUM_THREADS=1``)."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class

    cfg = PreTrainedConfig.from_pretrained(ckpt)
    policy = get_policy_class(cfg.type).from_pretrained(ckpt).eval()
    obs = {k: torch.rand(1, *f.shape) for k, f in cfg.input_features.items()}
    obs["task"] = ["Pick up the object"]
    return median_time(chunk_call(policy, obs), repeats, warmup=1)


def matmul_rate(dtype, n: int = 1024, repeats: int = 20) -> float:
    """FLOP/s of an n x n x n matmul in ``dtype``, best of ``repeats``."""
    import torch

    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    for _ in range(3):
        a @ b
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best


def flops(call) -> int:
    """FLOPs of ``call()`` (forward and, where it runs one, backward), by torch's counter."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        call()
    return counter.get_total_flops()
