"""Timing a call, and the latency of a saved checkpoint's chunk."""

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
