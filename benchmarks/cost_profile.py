"""Where the time of one ``lerobot-eval`` goes, for PatchWAM and the peers on the same task and machine.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.cost_profile \
        --output outputs/cost_profile --task button-press-topdown-v3 --episodes 10 \
        --checkpoint PatchWAM outputs/tuning_sweep/runs/button-press-topdown-v3/PatchWAM/base/train/checkpoints/last/pretrained_model \
        --checkpoint ACT outputs/tuning_sweep/runs/button-press-topdown-v3/ACT/base/train/checkpoints/last/pretrained_model

Each checkpoint is evaluated by LeRobot's own ``lerobot-eval`` run in this process (``--episodes``
episodes in one batch, seeds from ``--seed``, for ``--episode-length`` steps), with a timer around
each stage it calls: the policy's chunk (and, for PatchWAM, its parts: the prefix, i.e. the text
features, the state token and the frame's encoding, then the solver's network calls and the action
decoding), the rest of ``select_action`` (the action queue), the policy's preprocessor and
postprocessor, the env's step (physics and the observation's draw) and reset, the draws of the
frames filmed for the video, and the video writing (in LeRobot's threads, overlapping the rest).
What no timer holds is LeRobot's rollout loop itself (batching, conversions, bookkeeping). The
timers wrap the classes' methods, so nothing is changed but a clock read per call. Writes
``OUTPUT/results.json`` and ``results.md``: seconds and share of the evaluation per stage, per
checkpoint, and the environment steps it ran.

With ``--train-steps N`` it also runs ``N`` updates of ``lerobot-train`` with each checkpoint's own
training configuration (its ``train_config.json``) under timers: data waiting, preprocessor, forward,
backward, clipping, optimizer and schedule steps, set-up.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import shutil
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import lerobot_patchwam  # noqa: F401  (registers the policy and env types)
from lerobot_patchwam.commands.runner import own_process_tmp


class Timers:
    """Cumulative seconds and calls per stage; a stage entered inside itself counts once."""

    def __init__(self):
        self.seconds, self.calls, self._depth = defaultdict(float), defaultdict(int), defaultdict(int)
        self.durations: dict[str, list[float]] = defaultdict(list)

    def wrap(self, owner, name: str, stage: str, restore: list):
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            self._depth[stage] += 1
            t = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self._depth[stage] -= 1
                if not self._depth[stage]:
                    dt = time.perf_counter() - t
                    self.seconds[stage] += dt
                    self.calls[stage] += 1
                    self.durations[stage].append(dt)

        setattr(owner, name, timed)
        restore.append((owner, name, original))


@contextlib.contextmanager
def timed_stages(timers: Timers):
    """Timers around the stages of LeRobot's evaluation, removed on exit."""
    import gymnasium as gym
    import metaworld.sawyer_xyz_env as sawyer
    from lerobot.scripts import lerobot_eval

    from lerobot_patchwam.core.text_encoders import TextFeatureCache
    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMModel, PatchWAMPolicy
    from lerobot_patchwam.sim.metaworld import CheapMetaworldEnv

    wraps: list[tuple] = []
    w = lambda owner, name, stage: wraps.append((owner, name, stage))  # noqa: E731
    w(gym.vector.SyncVectorEnv, "step", "env: step (physics + observation draw)")
    w(gym.vector.SyncVectorEnv, "reset", "env: reset (the first builds each MuJoCo scene)")
    w(sawyer.SawyerXYZEnv, "render", "  of which MuJoCo draws")
    w(CheapMetaworldEnv, "render", "env: frames filmed for the video")
    w(lerobot_eval, "write_video", "video writing (threads, overlapping)")
    w(lerobot_eval, "make_policy", "set-up: loading the policy")
    w(lerobot_eval, "make_env", "set-up: making the envs")
    w(PatchWAMPolicy, "_prefix", "  chunk: prefix (text, state, frame encoding)")
    w(TextFeatureCache, "__call__", "    of which text features (cached)")
    w(PatchWAMPolicy, "_encode_frame", "    of which frame encoding")
    w(PatchWAMModel, "velocity", "  chunk: network calls (solver steps)")
    w(PatchWAMModel, "cached_velocity", "  chunk: network calls (solver steps)")
    w(PatchWAMModel, "cache_prefix", "  chunk: clean prefix, once")
    w(PatchWAMModel, "decode_actions", "  chunk: action decoding")
    with applied(timers, wraps):
        yield


@contextlib.contextmanager
def applied(timers: Timers, wraps: list[tuple]):
    """Timers around each ``(owner, method, stage)`` and LeRobot's processor pipelines, removed on exit."""
    restore: list = []
    for owner, name, stage in wraps:
        timers.wrap(owner, name, stage, restore)
    try:
        with pipelines_timed(timers):
            yield
    finally:
        for owner, name, original in reversed(restore):
            setattr(owner, name, original)


@contextlib.contextmanager
def pipelines_timed(timers: Timers):
    """Times LeRobot's processor pipelines by their name: the policy's preprocessor and
    postprocessor, and the env's processors."""
    from lerobot.processor import DataProcessorPipeline

    original_call = DataProcessorPipeline.__call__

    def pipeline_call(self, *args, **kwargs):
        stage = {"policy_preprocessor": "preprocessor", "policy_postprocessor": "postprocessor"}.get(
            getattr(self, "name", ""), "env processors"
        )
        t = time.perf_counter()
        try:
            return original_call(self, *args, **kwargs)
        finally:
            timers.seconds[stage] += time.perf_counter() - t
            timers.calls[stage] += 1

    DataProcessorPipeline.__call__ = pipeline_call
    try:
        yield
    finally:
        DataProcessorPipeline.__call__ = original_call


def time_policy(timers: Timers, policy_cls) -> list:
    restore: list = []
    timers.wrap(policy_cls, "select_action", "select_action", restore)
    timers.wrap(policy_cls, "predict_action_chunk", "chunk", restore)
    return restore


def profile(name: str, checkpoint: Path, out: Path, args) -> dict:
    """One in-process ``lerobot-eval`` of ``checkpoint`` under the timers -> its stage table."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.scripts.lerobot_eval import main as eval_cli

    from lerobot_patchwam.commands.runner import eval_command

    timers = Timers()
    policy_cls = get_policy_class(PreTrainedConfig.from_pretrained(checkpoint).type)
    restore = time_policy(timers, policy_cls)
    where = out / name.replace(" ", "_")
    argv = eval_command(
        checkpoint, args.task, args.image_size, args.episode_length, args.episodes, args.seed, where
    )
    saved = sys.argv
    sys.argv = argv
    t = time.perf_counter()
    try:
        with timed_stages(timers):
            eval_cli()
    finally:
        sys.argv = saved
        for owner, attr, original in reversed(restore):
            setattr(owner, attr, original)
    total = time.perf_counter() - t
    info = json.loads((where / "eval_info.json").read_text())
    s, c = dict(timers.seconds), dict(timers.calls)
    derived = ("chunk", "select_action, besides the chunk", LOOP)  # inside select_action, or the rest
    timed = [
        "select_action",
        *(k for k in ORDER if not k.startswith(" ") and k not in derived and "overlapping" not in k),
    ]
    loop = total - sum(s.get(k, 0.0) for k in timed)
    s["select_action, besides the chunk"] = s.pop("select_action", 0.0) - s.get("chunk", 0.0)
    s[LOOP] = loop
    return {
        "total_s": total,
        "env_steps": c.get("env: step (physics + observation draw)", 0) * args.episodes,
        "chunks": c.get("chunk", 0),
        "success": info["overall"]["pc_success"] / 100,
        "seconds": s,
        "calls": c,
    }


LOOP = "LeRobot's rollout loop and the rest (no timer)"
TRAIN_ORDER = (
    "update (LeRobot's update_policy)",
    "  forward (the policy's loss)",
    "  backward",
    "  gradient clipping",
    "  optimizer step",
    "  learning-rate schedule",
    "data: waiting for the next batch",
    "preprocessor",
    "set-up: dataset, policy, optimizer",
)


@contextlib.contextmanager
def timed_training(timers: Timers, policy_cls):
    """Timers around the stages of LeRobot's ``lerobot-train`` loop, removed on exit."""
    import accelerate
    import torch
    from lerobot.scripts import lerobot_train
    from torch.optim.lr_scheduler import LRScheduler
    from torch.utils.data.dataloader import _BaseDataLoaderIter

    wraps: list[tuple] = []
    w = lambda owner, name, stage: wraps.append((owner, name, stage))  # noqa: E731
    w(lerobot_train, "update_policy", "update (LeRobot's update_policy)")
    w(policy_cls, "forward", "  forward (the policy's loss)")
    w(accelerate.Accelerator, "backward", "  backward")
    w(accelerate.Accelerator, "clip_grad_norm_", "  gradient clipping")
    for opt in (torch.optim.Adam, torch.optim.AdamW):
        w(opt, "step", "  optimizer step")
    w(LRScheduler, "step", "  learning-rate schedule")
    w(_BaseDataLoaderIter, "__next__", "data: waiting for the next batch")
    for name in ("make_train_eval_datasets", "make_policy", "make_optimizer_and_scheduler"):
        w(lerobot_train, name, "set-up: dataset, policy, optimizer")
    with applied(timers, wraps):
        yield


def train_profile(name: str, checkpoint: Path, out: Path, args) -> dict:
    """``--train-steps`` updates of ``lerobot-train`` in this process with the checkpoint's own
    training configuration (its ``train_config.json``: the same policy, data and optimizer)."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class
    from lerobot.scripts.lerobot_train import main as train_cli

    timers = Timers()
    policy_cls = get_policy_class(PreTrainedConfig.from_pretrained(checkpoint).type)
    where = out / f"train_{name.replace(' ', '_')}"
    shutil.rmtree(where, ignore_errors=True)
    argv = [
        "lerobot-train",
        f"--config_path={checkpoint / 'train_config.json'}",
        f"--steps={args.train_steps}",
        f"--output_dir={where}",
        "--save_checkpoint=false",
        f"--log_freq={args.train_steps}",
    ]
    saved, sys.argv = sys.argv, argv
    t = time.perf_counter()
    try:
        with timed_training(timers, policy_cls):
            train_cli()
    finally:
        sys.argv = saved
    total = time.perf_counter() - t
    s, c = dict(timers.seconds), dict(timers.calls)
    timed = [
        "update (LeRobot's update_policy)",
        "data: waiting for the next batch",
        "preprocessor",
        "set-up: dataset, policy, optimizer",
    ]
    s[LOOP] = total - sum(s.get(k, 0.0) for k in timed)
    return {
        "total_s": total,
        "updates": c.get("update (LeRobot's update_policy)", 0),
        "seconds": s,
        "calls": c,
        "median_s": {k: statistics.median(v) for k, v in timers.durations.items() if v},
        "first_s": {k: v[0] for k, v in timers.durations.items() if v},
    }


ORDER = (
    "chunk",
    "  chunk: prefix (text, state, frame encoding)",
    "    of which text features (cached)",
    "    of which frame encoding",
    "  chunk: clean prefix, once",
    "  chunk: network calls (solver steps)",
    "  chunk: action decoding",
    "select_action, besides the chunk",
    "preprocessor",
    "postprocessor",
    "env processors",
    "env: step (physics + observation draw)",
    "env: reset (the first builds each MuJoCo scene)",
    "env: frames filmed for the video",
    "  of which MuJoCo draws",
    "video writing (threads, overlapping)",
    "set-up: loading the policy",
    "set-up: making the envs",
    LOOP,
)


def stage_table(title: str, results: dict, stages, cell, total: str) -> list[str]:
    """A markdown table: one row per stage that any model has, one column per model."""
    names = list(results)
    lines = [title, "", f"| stage | {' | '.join(names)} |", "|---|" + "---|" * len(names)]
    for stage in stages:
        cells = [cell(results[n], stage) for n in names]
        if any(c != "-" for c in cells):
            lines.append(f"| {stage} | {' | '.join(cells)} |")
    lines.append(f"| **{total}** | {' | '.join(f'{results[n]["total_s"]:.1f}' for n in names)} |")
    return lines


def report(results: dict, args) -> str:
    def cell(r, stage):
        v = r["seconds"].get(stage)
        return "-" if not v else f"{v:.1f} ({100 * v / r['total_s']:.0f}%)"

    title = (
        f"One `lerobot-eval` of {args.episodes} episodes in one batch on {args.task} ({args.image_size}x{args.image_size}, "
        f"{args.episode_length} steps at most, seeds {args.seed}+): seconds (share of the evaluation)"
    )
    lines = stage_table(title, results, ORDER, cell, "whole evaluation")
    steps = " | ".join(f"{r['env_steps'] // args.episodes} / {r['chunks']}" for r in results.values())
    lines.append(f"| batched env steps / chunks | {steps} |")
    lines.append(f"| success | {' | '.join(f'{100 * r["success"]:.0f}%' for r in results.values())} |")
    return "\n".join(lines) + "\n"


def train_report(results: dict, args) -> str:
    def cell(r, stage):
        m, first = r["median_s"].get(stage), r["first_s"].get(stage)
        return "-" if m is None else f"{m:.3f} ({first:.2f})"

    title = (
        f"`lerobot-train` for {args.train_steps} updates with each checkpoint's own training configuration: "
        "median seconds per call (the first call's, with start-up and warm-up, in brackets)"
    )
    return "\n".join(stage_table(title, results, TRAIN_ORDER, cell, "whole run (s)")) + "\n"


@own_process_tmp()
def main(argv: list[str] | None = None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/cost_profile"))
    p.add_argument(
        "--checkpoint",
        nargs=2,
        action="append",
        metavar=("NAME", "PATH"),
        required=True,
        help="a name and a saved policy (pretrained_model folder); repeat for each model",
    )
    p.add_argument("--task", default="button-press-topdown-v3")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--episode-length", type=int, default=150)
    p.add_argument("--seed", type=int, default=3000)
    p.add_argument(
        "--train-steps", type=int, default=0, help="also profile this many training updates of each (0: none)"
    )
    args = p.parse_args(argv)
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    results = {name: profile(name, Path(path), out, args) for name, path in args.checkpoint}
    training = (
        {n: train_profile(n, Path(p), out, args) for n, p in args.checkpoint} if args.train_steps else {}
    )
    (out / "results.json").write_text(
        json.dumps(
            {"args": vars(args) | {"output": str(out)}, "results": results, "training": training},
            indent=2,
            default=str,
        )
    )
    table = report(results, args) + ("\n" + train_report(training, args) if training else "")
    (out / "results.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
