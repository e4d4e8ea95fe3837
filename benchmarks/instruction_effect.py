"""How far a multi-task checkpoint's actions move when it is told another task, on the same
observations and the same initial noise, measured against how far they move when only the noise
is drawn again, and against the recorded expert.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.instruction_effect \
        --checkpoint outputs/policy_comparison_mt10/runs/mt10/PatchWAM_seed0/train/checkpoints/last/pretrained_model \
        --data outputs/policy_comparison_mt10/data/mt10 --output benchmarks/results/mt10_instruction_effect.json

For each task of the dataset it takes ``--frames`` frames (evenly spaced over its episodes), predicts
one action chunk with the task's own instruction and one with the next task's instruction (the same
wrong instruction ``policy_comparison --multitask`` evaluates with), both from one initial noise,
and a third with its own instruction from another noise. All distances are mean absolute
differences of the normalised action chunk (units of the dataset's action standard deviation, over
the chunk's steps the policy executes): ``wrong`` (instruction swapped), ``resampled`` (noise
redrawn), and ``expert_own`` / ``expert_wrong`` (to the recorded actions). An instruction that
reaches the actions moves them more than redrawing the noise does, and away from the expert.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np
import torch

from lerobot_patchwam.commands.runner import own_process_tmp


def chunks(policy, batch: dict, instruction: str, seed: int) -> torch.Tensor:
    """(B, n_action_steps, A) normalised actions for a preprocessed ``batch`` told ``instruction``,
    from the initial noise of ``seed``."""
    torch.manual_seed(seed)  # the chunk's initial noise is the only random draw of eval-mode sampling
    with torch.no_grad():
        chunk = policy.predict_action_chunk({**batch, "task": [instruction] * len(batch["task"])})
    return chunk[:, : policy.config.n_action_steps].float()


def distance(a: torch.Tensor, b: torch.Tensor, keep: torch.Tensor) -> float:
    """Mean absolute difference over the kept (not padded) steps."""
    return ((a - b).abs().mean(-1) * keep).sum().item() / keep.sum().item()


def measure(checkpoint: Path, data: Path, frames: int, seed: int = 0) -> dict:
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.constants import ACTION, OBS_STATE

    from lerobot_patchwam.data.reading import open_dataset

    cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy = get_policy_class(cfg.type).from_pretrained(checkpoint).eval()
    pre, _ = make_pre_post_processors(cfg, pretrained_path=str(checkpoint))
    ds = open_dataset(data, policy_config=cfg)
    episodes = ds.meta.episodes
    by_task: dict[str, list[int]] = {}
    for ep in range(ds.meta.total_episodes):
        task = ds[int(episodes[ep]["dataset_from_index"])]["task"]
        by_task.setdefault(task, []).append(ep)
    tasks = list(by_task)
    if len(tasks) < 2:
        raise SystemExit(f"{data} holds one task ({tasks[0]!r}); the instruction effect needs at least two.")
    rows = {}
    for i, task in enumerate(tasks):
        eps = by_task[task]
        idx = []
        for k in range(frames):  # frame k: episode k (cycled), at fraction k/frames of its length
            ep = episodes[eps[k % len(eps)]]
            start, end = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
            idx.append(start + (end - start) * k // frames)
        items = [ds[j] for j in idx]
        keys = (*cfg.image_features, OBS_STATE, ACTION)
        batch = pre({**{k: torch.stack([it[k] for it in items]) for k in keys}, "task": [task] * len(items)})
        steps = policy.config.n_action_steps
        expert = batch[ACTION][:, :steps].float()
        keep = (~torch.stack([it[f"{ACTION}_is_pad"] for it in items])[:, :steps]).float()
        own = chunks(policy, batch, task, seed)
        if not torch.equal(own, chunks(policy, batch, task, seed)):
            raise RuntimeError(
                "Sampling is not deterministic for a fixed seed; the comparison would be noise."
            )
        wrong_instruction = tasks[(i + 1) % len(tasks)]
        wrong = chunks(policy, batch, wrong_instruction, seed)
        redrawn = chunks(policy, batch, task, seed + 1)
        rows[task] = {
            "wrong_instruction": wrong_instruction,
            "wrong": distance(wrong, own, keep),
            "resampled": distance(redrawn, own, keep),
            "expert_own": distance(own, expert, keep),
            "expert_wrong": distance(wrong, expert, keep),
        }
    means = {
        k: statistics.fmean(r[k] for r in rows.values())
        for k in ("wrong", "resampled", "expert_own", "expert_wrong")
    }
    ratios = [r["wrong"] / r["resampled"] for r in rows.values()]
    return {
        "checkpoint": str(checkpoint),
        "frames_per_task": frames,
        "tasks": rows,
        "mean": means,
        "median_wrong_over_resampled": float(np.median(ratios)),
    }


@own_process_tmp()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a pretrained_model folder")
    p.add_argument("--data", type=Path, required=True, help="the multi-task dataset it was trained on")
    p.add_argument("--frames", type=int, default=16, help="frames per task")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output", type=Path, default=None, help="write the figures as JSON here")
    args = p.parse_args(argv)
    res = measure(args.checkpoint, args.data, args.frames, args.seed)
    print(
        "| instruction | wrong instruction | own vs wrong | own vs redrawn noise | own to expert | wrong to expert |"
    )
    print("|---|---|---|---|---|---|")
    for task, r in res["tasks"].items():
        print(
            f"| {task} | {r['wrong_instruction']} | {r['wrong']:.3f} | {r['resampled']:.3f} | "
            f"{r['expert_own']:.3f} | {r['expert_wrong']:.3f} |"
        )
    m = res["mean"]
    print(
        f"| mean | | {m['wrong']:.3f} | {m['resampled']:.3f} | {m['expert_own']:.3f} | {m['expert_wrong']:.3f} |"
    )
    print(f"median ratio wrong / redrawn noise: {res['median_wrong_over_resampled']:.2f}")
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
