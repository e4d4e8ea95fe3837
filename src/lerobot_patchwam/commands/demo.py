"""``patchwam-demo``: the whole loop on a CPU, with a report a person wants to look at.

1. record scripted-expert demonstrations of a MetaWorld task (and a few held-out episodes);
2. train the small CPU PatchWAM preset from ``configs/`` with ``lerobot-train``;
3. evaluate it with ``lerobot-eval`` and, in the same run and on the same seeds, a zero-action
   baseline;
4. measure the world-model half on the held-out episodes: PSNR and SSIM of the predicted frame
   16 steps ahead against the real one, next to the copy baseline "the future equals the present";
5. write ``report/``: ``report.md``, ``results.json``, the learning curve, a future-frame preview,
   the evaluation videos LeRobot wrote, and the exact commands that were run.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import sys
import time
from pathlib import Path

from ..checkpoint.model_card import add_evaluation
from ..core.precision import resolve_dtype
from ..sim.baselines import zero_action_success
from ..sim.record import record
from ..world_model.scoring import future_frame_metrics
from .fit_codec import fit_codec
from .record import add_recording_arguments
from .runner import bin_path, eval_command, run_logged


class CommandLog:
    """Runs commands, keeps their output, and writes them to ``commands.sh``."""

    def __init__(self, path: Path):
        self.path = path
        self.lines = ["#!/usr/bin/env bash", "# The commands patchwam-demo ran, in order.", "set -e"]

    def note(self, line: str) -> None:
        self.lines.append(line)
        self.path.write_text("\n".join(self.lines) + "\n")

    def run(self, args: list[str], log_file: Path, on_line=None) -> str:
        self.note(shlex.join(args))
        return run_logged(args, log_file, on_line)


class TrainingProgress:
    """One terminal line, rewritten in place, from lerobot-train's log lines: update, loss, time left.

    LeRobot prints the step as a rounded number (``step:1K``), so the update is counted from the
    log lines, one every ``log_freq`` updates, as :func:`parse_training_log` does.
    """

    def __init__(self, steps: int, log_freq: int, stream=None, clock=time.monotonic):
        self.steps, self.log_freq, self.clock = steps, log_freq, clock
        self.stream = stream or sys.stdout
        self.start, self.logged = clock(), 0

    def __call__(self, line: str) -> None:
        m = _LOG_RE.search(line)
        if not m:
            return
        self.logged += 1
        step = min(self.logged * self.log_freq, self.steps)
        elapsed = self.clock() - self.start
        left = elapsed / step * (self.steps - step)
        self.stream.write(
            f"\rtraining: update {step}/{self.steps}  loss {float(m[2]):.3f}  "
            f"{int(left // 60)} min {int(left % 60):02d} s left "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.logged:
            self.stream.write("\n")
            self.stream.flush()


# ---- training curve ----------------------------------------------------------------------------
_LOG_RE = re.compile(r"step:(\S+) .*? loss:([\d.]+).*?loss_x:([\d.]+) loss_u:([\d.]+)")


def parse_training_log(text: str, log_freq: int) -> list[dict]:
    """(step, loss, loss_x, loss_u) from lerobot-train's log lines, one per ``log_freq`` steps."""
    rows = []
    for i, m in enumerate(_LOG_RE.finditer(text)):
        rows.append(
            {"step": (i + 1) * log_freq, "loss": float(m[2]), "loss_x": float(m[3]), "loss_u": float(m[4])}
        )
    return rows


def plot_learning_curve(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = [r["step"] for r in rows]
    for key, label in (("loss", "weighted loss"), ("loss_x", "future-frame MSE"), ("loss_u", "action MSE")):
        ax.plot(steps, [r[key] for r in rows], label=label)
    ax.set_xlabel("update")
    ax.set_ylabel("training loss")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- the report --------------------------------------------------------------------------------
def write_report(report: Path, results: dict) -> None:
    r, wm = results, results["world_model"]
    lines = [
        f"# PatchWAM demo: {r['task']}",
        "",
        f"Trained the `{r['preset']}` preset for {r['steps']} updates (batch {r['batch_size']}) on "
        f"{r['episodes']} scripted-expert episodes ({r['frames']} frames, {r['image_size']}x{r['image_size']}), "
        f"computing in {r['dtype']} ({r['dtype_reason']}).",
        "",
        "## Control",
        "",
        "| policy | success | episodes |",
        "|---|---|---|",
        f"| PatchWAM | {100 * r['success_rate']:.0f}% | {r['eval_episodes']} |",
        f"| zero action | {100 * r['zero_action_success_rate']:.0f}% | {r['eval_episodes']} |",
        "",
        f"Evaluated with `lerobot-eval` on `--env.type=patchwam_metaworld`, seeds {r['eval_seed']}.."
        f"{r['eval_seed'] + r['eval_episodes'] - 1}; the policy replans every {r['n_action_steps']} actions "
        f"with {r['control_steps']} Euler steps; videos: `{r['videos']}`.",
        "",
        "## World model: the frame 16 steps ahead",
        "",
        f"On {wm['windows']} windows of {r['heldout_episodes']} held-out episodes ({r['preview_steps']} Euler steps):",
        "",
        "| prediction | PSNR (dB) | SSIM |",
        "|---|---|---|",
        f"| PatchWAM, sampled from noise (as the policy runs) | {wm['sampled_psnr']:.2f} | {wm['sampled_ssim']:.3f} |",
        f"| PatchWAM, mean path (zero initial noise) | {wm['mean_path_psnr']:.2f} | {wm['mean_path_ssim']:.3f} |",
        f"| copy of the current frame | {wm['copy_psnr']:.2f} | {wm['copy_ssim']:.3f} |",
        "",
        "![future frames](future_frames.png)",
        "",
        "## Learning curve",
        "",
        "![learning curve](learning_curve.png)",
        "",
        f"Wall time: record {r['time_record_s']:.0f} s, train {r['time_train_s']:.0f} s, "
        f"evaluate {r['time_eval_s']:.0f} s, total {r['time_total_s']:.0f} s.",
        "",
        "The exact commands are in `commands.sh`.",
    ]
    (report / "report.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="patchwam-demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/demo"))
    config_help = "lerobot-train config (policy preset, steps, batch size)"
    p.add_argument("--config", type=Path, default=Path("configs/demo_drawer_open.json"), help=config_help)
    add_recording_arguments(p, action_noise=0.1)
    p.add_argument("--heldout-episodes", type=int, default=5)
    p.add_argument("--steps", type=int, default=None, help="override the config's number of updates")
    p.add_argument("--batch-size", type=int, default=None, help="override the config's batch size")
    p.add_argument("--codec-token-dim", type=int, default=48, help="token width of a `pca` frame codec")
    p.add_argument("--preview-steps", type=int, default=10, help="Euler steps of the scored future frames")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--eval-batch-size", type=int, default=10)
    length_help = "steps before an episode counts as failed (the expert needs 84-98 on drawer-open-v3)"
    p.add_argument("--episode-length", type=int, default=150, help=length_help)
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder's data")
    args = p.parse_args(argv)

    t0 = time.time()
    out = args.output.resolve()
    report = out / "report"
    report.mkdir(parents=True, exist_ok=True)
    log = CommandLog(report / "commands.sh")
    train_cfg = json.loads(args.config.read_text())
    steps = args.steps or train_cfg["steps"]
    batch_size = args.batch_size or train_cfg["batch_size"]
    log_freq = train_cfg.get("log_freq", 25)

    def record_noted(root: Path, episodes: int, seed: int, action_noise: float = 0.0) -> dict:
        log.note(
            f"# record (python): patchwam-record --task {args.task} --episodes {episodes} --image-size "
            f"{args.image_size} --action-noise {action_noise} --seed {seed} --root {root}"
        )
        return record(
            args.task, root, episodes, args.image_size, seed, action_noise, overwrite=args.overwrite
        )

    data = record_noted(out / "data", args.episodes, seed=0, action_noise=args.action_noise)
    record_noted(out / "heldout", args.heldout_episodes, seed=100_000)
    codec_flags = []
    if train_cfg["policy"].get("image_codec") == "pca":
        # the frozen frame codec is fitted to the recorded frames before policy training
        codec_dir, patch = out / "codec", train_cfg["policy"].get("patch_size", 8)
        log.note(
            f"# fit the frame codec (python): patchwam-fit-codec --dataset-root {out / 'data'} --output {codec_dir} "
            f"--patch-size {patch} --token-dim {args.codec_token_dim}"
        )
        fit_codec(out / "data", codec_dir, patch, args.codec_token_dim, overwrite=args.overwrite)
        codec_flags = [f"--policy.vae_path={codec_dir}"]
    t_record = time.time()

    train_dir = out / "train"
    if train_dir.exists():
        shutil.rmtree(train_dir)
    progress = TrainingProgress(steps, log_freq)
    print(f"Training {steps} updates with lerobot-train (log: {report / 'train.log'})")
    train_log = log.run(
        [
            bin_path("lerobot-train"),
            f"--config_path={args.config.resolve()}",
            f"--dataset.root={out / 'data'}",
            f"--dataset.repo_id=local/{args.task}",
            f"--steps={steps}",
            f"--batch_size={batch_size}",
            f"--save_freq={steps}",
            f"--output_dir={train_dir}",
            "--policy.push_to_hub=false",
            *codec_flags,
        ],
        report / "train.log",
        progress,
    )
    progress.close()
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    rows = parse_training_log(train_log, log_freq)
    saved = json.loads((checkpoint / "config.json").read_text())
    dtype, dtype_reason = resolve_dtype(saved["dtype"], saved["device"])  # `auto` as training chose
    if rows:
        plot_learning_curve(rows, report / "learning_curve.png")
    t_train = time.time()

    eval_dir = out / "eval"
    eval_args = eval_command(
        checkpoint,
        args.task,
        args.image_size,
        args.episode_length,
        args.eval_episodes,
        args.eval_seed,
        eval_dir,
        batch_size=args.eval_batch_size,
    )
    log.run(eval_args, report / "eval.log")
    eval_info = json.loads((eval_dir / "eval_info.json").read_text())
    add_evaluation(
        checkpoint / "README.md",
        eval_info["overall"],
        f"`patchwam_metaworld` {args.task} (at most {args.episode_length} steps, seeds {args.eval_seed}+)",
        shlex.join(["lerobot-eval", *eval_args[1:]]),
    )
    log.note(f"# zero-action baseline (python): same env and seeds, {args.eval_episodes} episodes")
    zero = zero_action_success(
        args.task, args.image_size, args.eval_episodes, args.eval_seed, args.episode_length
    )
    t_eval = time.time()

    wm = future_frame_metrics(
        checkpoint,
        out / "heldout",
        preview_path=report / "future_frames.png",
        num_inference_steps=args.preview_steps,
    )
    results = {
        "preview_steps": args.preview_steps,
        "control_steps": train_cfg["policy"].get("num_inference_steps"),
        "n_action_steps": train_cfg["policy"].get("n_action_steps"),
        "task": args.task,
        "preset": train_cfg["policy"].get("preset"),
        "steps": steps,
        "batch_size": batch_size,
        "dtype": dtype,
        "dtype_reason": dtype_reason,
        "episodes": data["episodes"],
        "frames": data["frames"],
        "image_size": args.image_size,
        "heldout_episodes": args.heldout_episodes,
        "eval_episodes": args.eval_episodes,
        "eval_seed": args.eval_seed,
        "success_rate": eval_info["overall"]["pc_success"] / 100,
        "zero_action_success_rate": zero,
        "videos": str(eval_dir / "videos"),
        "world_model": wm,
        "learning_curve": rows,
        "time_record_s": t_record - t0,
        "time_train_s": t_train - t_record,
        "time_eval_s": t_eval - t_train,
        "time_total_s": time.time() - t0,
        "checkpoint": str(checkpoint),
    }
    (report / "results.json").write_text(json.dumps(results, indent=2))
    write_report(report, results)
    print(
        f"PatchWAM success {100 * results['success_rate']:.0f}% vs zero action {100 * zero:.0f}%; future frame "
        f"PSNR {wm['sampled_psnr']:.2f} dB (mean path {wm['mean_path_psnr']:.2f}) vs copy {wm['copy_psnr']:.2f} dB. "
        f"Report: {report}"
    )


if __name__ == "__main__":
    main()
