"""One trained PatchWAM checkpoint scored at several numbers of sampler steps: is the grasp lost in
the sampling or in the learned velocity?

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.sampler_steps \\
        --run outputs/grasp_curves_2cam/runs/pick-place-v3/PatchWAM_seed0 --steps 1 2 10 \\
        --output outputs/sampler_steps_pick_place

``--run`` is a run folder of ``benchmarks.policy_comparison`` (its ``rows.json`` names the task and
the episode length; its checkpoint at ``--updates``, default the last, is the policy). Each ``K`` of
``--steps`` is one ``lerobot-eval`` of that checkpoint with ``--policy.num_inference_steps=K`` (the
Euler solver of the paper's Eq. 12 from sigma = 1; K = 1 is a single step, the model's estimate of
the chunk's mean given the observation) on ``--eval-episodes`` seeds from ``--eval-seed`` (default
the probes' range, 5000), the env's cameras those the policy was trained on. Nothing is trained.

It writes ``results.json`` (each K's per-episode results with grasps, the checkpoint, the host) and
prints its table (each K against the checkpoint's own K on the same seeds, with a paired bootstrap
interval); ``--report-only`` prints the table of an existing ``results.json``. Resumable: each
K's evaluation is kept in its own folder and read back.
"""

from __future__ import annotations

import argparse
import json
import statistics
from argparse import Namespace
from pathlib import Path

from lerobot.utils.constants import OBS_IMAGES

from .harness.evaluation import episode_results, evaluated, grasp_rates
from .harness.machine import machine
from .harness.stats import paired_difference


def checkpoint_of(run: Path, updates: int | None) -> tuple[Path, int]:
    """The saved policy of ``run`` at ``updates`` (default: its last checkpoint) and its update count,
    from the checkpoints its ``training.json`` records (each saved whole)."""
    record = run / "training.json"
    if not record.exists():
        raise SystemExit(f"{run} has no training.json: pass a run folder of benchmarks.policy_comparison.")
    saved = {c["step"]: Path(c["path"]) for c in json.loads(record.read_text())["checkpoints"]}
    if not saved:
        raise SystemExit(f"{record} records no checkpoint.")
    chosen = max(saved) if updates is None else updates
    if chosen not in saved:
        raise SystemExit(f"{run} has no checkpoint at {chosen} updates; it has {sorted(saved)}.")
    return saved[chosen] / "pretrained_model", chosen


def cameras_of(checkpoint: Path) -> list[str]:
    """The camera names the policy was trained on, in its input features' order."""
    features = json.loads((checkpoint / "config.json").read_text())["input_features"]
    prefix = OBS_IMAGES + "."
    return [k[len(prefix) :] for k in features if k.startswith(prefix)]


def summarize(episodes: list[dict]) -> dict:
    """Success, grasp and lift rates and the median highest reward of a list of episodes."""
    return {
        "success": statistics.fmean(e["success"] for e in episodes),
        **grasp_rates(episodes),
        "median_max_reward": statistics.median(e["max_reward"] for e in episodes),
    }


def table(results: dict) -> str:
    """The markdown table of a ``results.json``, recomputed from its episodes: each K's rates, and
    its success and grasps minus those of the K the checkpoint was trained with, on the same seeds."""
    n, ref = results["args"]["eval_episodes"], results["args"]["setting_steps"]
    lines = [
        f"| sampler steps K | success | grasped | lifted | median max reward | eval (min) "
        f"| success, K minus K = {ref} | grasped, K minus K = {ref} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    base = next(r["episodes"] for r in results["rows"] if r["steps"] == ref)
    for row in results["rows"]:
        s = summarize(row["episodes"])
        counts = [round(s[k] * n) for k in ("success", "grasped", "lifted")]
        diffs = [
            "{:+d} ({:+d} to {:+d})".format(
                *paired_difference([bool(e.get(f)) for e in row["episodes"]], [bool(e.get(f)) for e in base])
            )
            if row["steps"] != ref
            else "-"
            for f in ("success", "grasped")
        ]
        lines.append(
            f"| {row['steps']} | {counts[0]}/{n} | {counts[1]}/{n} | {counts[2]}/{n} "
            f"| {s['median_max_reward']:.2f} | {row['eval_s'] / 60:.1f} | {diffs[0]} | {diffs[1]} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, help="a run folder of benchmarks.policy_comparison")
    p.add_argument("--updates", type=int, default=None, help="its checkpoint (default: the last)")
    p.add_argument("--steps", type=int, nargs="+", default=[1, 2, 10])
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--eval-seed", type=int, default=5000)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--output", type=Path, required=True)
    p.add_argument("--report-only", action="store_true", help="print the table of OUTPUT/results.json")
    args = p.parse_args(argv)
    out = args.output / "results.json"
    if args.report_only:
        print(table(json.loads(out.read_text())))
        return
    if args.run is None:
        p.error("--run is required unless --report-only")
    if any(k < 1 for k in args.steps):
        p.error(f"--steps must be 1 or more, got {args.steps}")
    ckpt, updates = checkpoint_of(args.run, args.updates)
    setting = json.loads((ckpt / "config.json").read_text()).get("num_inference_steps")
    if setting not in args.steps:
        p.error(f"--steps must hold the checkpoint's own K ({setting}), the reference of the table")
    # the host as it was when the evaluations ran (kept when the file is rebuilt)
    host = json.loads(out.read_text())["machine"] if out.exists() else machine()
    made = json.loads((args.run / "rows.json").read_text())[0]
    env = Namespace(
        task=made["task"],
        image_size=args.image_size,
        episode_length=made["episode_length"],
        cameras=",".join(cameras_of(ckpt)),
    )
    rows = []
    for k in args.steps:
        folder = args.output / f"steps{k}"
        s = evaluated(ckpt, folder, env, args, args.eval_episodes, (f"--policy.num_inference_steps={k}",))
        episodes = episode_results(folder, args.eval_episodes, args.eval_seed)
        rows.append({"steps": k, "eval_s": s["eval_s"], "episodes": episodes})
    results = {
        "args": {
            "run": str(args.run),
            "updates": updates,
            "task": env.task,
            "cameras": env.cameras,
            "episode_length": env.episode_length,
            "eval_seed": args.eval_seed,
            "eval_episodes": args.eval_episodes,
            "setting_steps": setting,
        },
        "machine": host,
        "rows": rows,
    }
    args.output.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(table(results))


if __name__ == "__main__":
    main()
