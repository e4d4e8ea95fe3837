"""Matched comparison: PatchWAM, the dual-expert control, the learned-linear and isolated-attention
controls, trained on the same data with the same seeds, batch size, optimizer and updates.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.compare_controls \
        --output outputs/compare --steps 600 --eval-every 300 --seeds 0 1 2 --eval-episodes 10

First, in one process, it counts trainable parameters and times one training step (batch 8) and
one-chunk inference (K=10 and K=20) of each model (``--timing-only`` stops there). Then, for every
model and seed, it runs ``lerobot-train`` and evaluates the intermediate and final checkpoints
with ``lerobot-eval`` (``--final-eval-episodes`` gives the final one more episodes; ``--jobs 2``
uses both cores). It writes ``results.json``, ``results.md`` (success with 95% intervals over
seeds, trainable parameters, times and ratios) and ``learning_curves.png``. Everything already
trained or evaluated in ``--output`` is reused: a stopped comparison resumes, and raising the
episode counts later runs only the new episodes.
"""

from __future__ import annotations

import argparse
import json
import statistics
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_patchwam.commands.runner import bin_path
from lerobot_patchwam.commands.runner import run_logged as run

from .harness.evaluation import evaluate
from .harness.plots import save_figure, success_axes
from .harness.stats import mean_ci
from .harness.timing import median_time

MODEL_FIELDS = {
    "PatchWAM": ("patchwam", {}),
    "PatchWAM clean": ("patchwam", {"prefix_conditioning": "clean"}),
    "dual expert": ("patchwam_dual", {}),
    "learned linear": ("patchwam", {"interface": "learned_linear"}),
    "isolated attention": ("patchwam", {"attention": "isolated"}),
}


def time_models(names: list[str], data: Path, preset: str, repeats: int = 5) -> dict:
    """Trainable parameters, training-step and one-chunk inference time of every model, built
    fresh for the dataset's features and measured in this one process (weights do not change
    the cost)."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_patchwam.data.reading import open_dataset

    meta = LeRobotDatasetMetadata("local/data", root=data)
    out = {}
    for name in names:
        policy_type, fields = MODEL_FIELDS[name]
        cfg = PreTrainedConfig.get_choice_class(policy_type)(
            preset=preset, device="cpu", n_action_steps=8, push_to_hub=False, **fields
        )
        torch.manual_seed(0)
        policy = make_policy(cfg, ds_meta=meta)
        pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        ds = open_dataset(data, policy_config=cfg)
        items = [ds[i] for i in range(8)]
        observed = (*cfg.image_features, OBS_STATE)
        keys = (*observed, ACTION, "action_is_pad")
        batch = pre(
            {**{k: torch.stack([it[k] for it in items]) for k in keys}, "task": [it["task"] for it in items]}
        )
        obs = pre({**{k: items[0][k][:1] for k in observed}, "task": [items[0]["task"]]})

        def step():
            policy.train()
            loss, _ = policy.forward(batch)
            loss.backward()
            policy.zero_grad()

        @torch.no_grad()
        def chunk():
            policy.eval()
            policy.predict_action_chunk(obs)

        res = {
            "trainable_parameters": sum(p.numel() for p in policy.parameters() if p.requires_grad),
            "train_step_s": median_time(step, repeats),
        }
        for K in (10, 20):
            policy.config.num_inference_steps = K
            res[f"chunk_K{K}_s"] = median_time(chunk, repeats)
        out[name] = res
    if "dual expert" in out:
        for res in out.values():
            for K in (10, 20):
                res[f"chunk_K{K}_over_dual"] = res[f"chunk_K{K}_s"] / out["dual expert"][f"chunk_K{K}_s"]
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/compare"))
    p.add_argument("--data", type=Path, default=None, help="an existing dataset (default: record one)")
    p.add_argument("--task", default="drawer-open-v3")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--preset", default="cpu-small")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--eval-every", type=int, default=300)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per intermediate checkpoint")
    p.add_argument(
        "--final-eval-episodes",
        type=int,
        default=None,
        help="episodes for the final checkpoint (default: --eval-episodes)",
    )
    p.add_argument("--jobs", type=int, default=1, help="training/evaluation runs at once (one core each)")
    p.add_argument("--episode-length", type=int, default=200)
    p.add_argument("--models", nargs="+", default=list(MODEL_FIELDS))
    p.add_argument("--timing-only", action="store_true", help="only measure parameters and times")
    args = p.parse_args()
    args.final_eval_episodes = args.final_eval_episodes or args.eval_episodes
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = args.data
    if data is None:
        from lerobot_patchwam.sim.record import record

        data = out / "data"
        if not data.exists():
            record(args.task, data, args.episodes, args.image_size, action_noise=0.1)
    timing = time_models(args.models, data, args.preset)
    if args.timing_only:
        print(json.dumps(timing, indent=2))
        (out / "timing.json").write_text(json.dumps(timing, indent=2))
        return

    def train_and_evaluate(seed: int, name: str) -> dict[int, float]:
        run_dir = out / "runs" / f"{name.replace(' ', '_')}_seed{seed}"
        ckpts = run_dir / "train" / "checkpoints"
        if not (ckpts / "last").exists():
            policy_type, fields = MODEL_FIELDS[name]
            run(
                [
                    bin_path("lerobot-train"),
                    f"--policy.type={policy_type}",
                    *(f"--policy.{k}={v}" for k, v in fields.items()),
                    f"--policy.preset={args.preset}",
                    "--policy.n_action_steps=8",
                    "--policy.device=cpu",
                    "--policy.push_to_hub=false",
                    f"--dataset.repo_id=local/{args.task}",
                    f"--dataset.root={data}",
                    f"--steps={args.steps}",
                    f"--batch_size={args.batch_size}",
                    f"--save_freq={args.eval_every}",
                    f"--seed={seed}",
                    "--num_workers=1",
                    "--log_freq=50",
                    "--wandb.enable=false",
                    f"--output_dir={run_dir / 'train'}",
                ],
                run_dir.with_suffix(".train.log"),
            )
        by_step = {}
        for step in range(args.eval_every, args.steps + 1, args.eval_every):
            episodes = args.final_eval_episodes if step == args.steps else args.eval_episodes
            by_step[step] = evaluate(
                ckpts / f"{step:06d}" / "pretrained_model", run_dir / f"eval_{step}", args, episodes
            )
            # one write per line: runs in other threads print too
            print(
                f"{name} seed {seed} step {step}: success {by_step[step]:.2f} over {episodes} episodes\n",
                end="",
                flush=True,
            )
        return by_step

    # Seed-major, so that an interrupted comparison still covers every model; --jobs runs at once.
    runs = [(seed, name) for seed in args.seeds for name in args.models]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(lambda r: train_and_evaluate(*r), runs))
    curves: dict[str, dict[int, list[float]]] = {m: {} for m in args.models}
    for (seed, name), by_step in zip(runs, results):
        for step, sr in by_step.items():
            curves[name].setdefault(step, []).append(sr)
    summary = {}
    for name in args.models:
        final = curves[name][args.steps]
        m, ci = mean_ci(final)
        summary[name] = {
            "success_mean": m,
            "success_ci95": ci,
            "per_seed": final,
            "curve": {s: statistics.fmean(v) for s, v in sorted(curves[name].items())},
            **timing.get(name, {}),
        }
        if "PatchWAM" in curves and name != "PatchWAM":
            # Paired over training seeds (same seed, same evaluation episodes): the seed-to-seed
            # spread that both models share drops out of the difference.
            diffs = [a - b for a, b in zip(final, curves["PatchWAM"][args.steps], strict=True)]
            summary[name]["minus_patchwam_mean"], summary[name]["minus_patchwam_ci95"] = mean_ci(diffs)
    (out / "results.json").write_text(
        json.dumps(
            {"args": vars(args) | {"output": str(out), "data": str(data)}, "models": summary},
            indent=2,
            default=str,
        )
    )
    write_markdown(out / "results.md", summary, args)
    plot(out / "learning_curves.png", curves)
    print((out / "results.md").read_text())


def write_markdown(path: Path, summary: dict, args) -> None:
    lines = [
        f"{args.task}, {args.preset}, {args.steps} updates of batch {args.batch_size}, seeds {args.seeds}, "
        f"{args.final_eval_episodes} evaluation episodes for the final checkpoint, {args.eval_episodes} for the others",
        "",
        "| model | success (mean ± 95% CI over seeds) | per seed | minus PatchWAM (paired over seeds) | trainable params | train step (s) | chunk K=10 (s) | chunk K=20 (s) | K=20 time / dual |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        paired = (
            f"{100 * s['minus_patchwam_mean']:+.1f} ± {100 * s['minus_patchwam_ci95']:.1f}"
            if "minus_patchwam_mean" in s
            else "-"
        )
        lines.append(
            f"| {name} | {100 * s['success_mean']:.0f}% ± {100 * s['success_ci95']:.0f} | "
            f"{', '.join(f'{100 * v:.0f}%' for v in s['per_seed'])} | {paired} | {s.get('trainable_parameters', '')} | "
            f"{s.get('train_step_s', float('nan')):.3f} | {s.get('chunk_K10_s', float('nan')):.3f} | "
            f"{s.get('chunk_K20_s', float('nan')):.3f} | {s.get('chunk_K20_over_dual', float('nan')):.2f} |"
        )
    path.write_text("\n".join(lines) + "\n")


def plot(path: Path, curves: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, by_step in curves.items():
        steps = sorted(by_step)
        means = [statistics.fmean(by_step[s]) for s in steps]
        cis = [mean_ci(by_step[s])[1] if len(by_step[s]) > 1 else 0 for s in steps]
        ax.errorbar(
            steps, [100 * m for m in means], yerr=[100 * c for c in cis], label=name, capsize=3, marker="o"
        )
    success_axes(ax, "update")
    save_figure(fig, path)


if __name__ == "__main__":
    main()
