"""What makes the predicted future frame worth looking at, at CPU scale: train variants of the demo
config for the same number of updates and score their frames 16 steps ahead on held-out episodes.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.world_model_sweep \
        --data outputs/demo/data --heldout outputs/demo/heldout --output outputs/wm_sweep --steps 600

Every variant trains `configs/demo_drawer_open.json` as it was before the tuning sweep chose the
demo's setting (``EARLIER_DEMO``: `noisy` prefix, K = 5, replanning every 2) with `lerobot-train`
(same data, seed, batch and updates) and only the flags named below changed; a variant whose checkpoint exists is scored
again without retraining. Scores (PSNR / SSIM against the real frame, 45 windows of the held-out
episodes) come from `lerobot_patchwam.world_model.scoring.future_frame_metrics` (what `patchwam-demo` reports): sampled from noise as the policy
runs, the mean path (zero initial frame noise), and the copy baseline. Writes `results.md` and
`results.json`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.runner import bin_path, own_process_tmp
from lerobot_patchwam.commands.runner import run_logged as run
from lerobot_patchwam.world_model.scoring import future_frame_metrics

from .harness.peers import EARLIER_DEMO, FLOAT32

ROOT = Path(__file__).resolve().parents[1]

VARIANTS = {
    "patch codec (D = 192), residual": ["--policy.image_codec=patch", "--policy.future_scale=1"],
    "patch codec, residual x 5 (unit variance)": ["--policy.image_codec=patch", "--policy.future_scale=5"],
    "PCA codec (D = 48), residual x 1.7 (unit variance)": [
        "--policy.image_codec=pca",
        "--policy.future_scale=1.7",
    ],
}


@own_process_tmp()
def main():
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--heldout", type=Path, required=True)
    p.add_argument("--output", type=Path, default=Path("outputs/wm_sweep"))
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = p.parse_args()
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    codec = out / "codec"
    if not codec.exists():
        fit_codec(args.data, codec)
    results = {}
    for i, name in enumerate(args.variants):
        run_dir = out / f"variant{i}"
        ckpt = run_dir / "checkpoints" / "last" / "pretrained_model"
        if not ckpt.exists():
            cmd = [
                bin_path("lerobot-train"),
                f"--config_path={ROOT / 'configs' / 'demo_drawer_open.json'}",
                f"--dataset.root={args.data}",
                "--dataset.repo_id=local/drawer-open-v3",
                f"--steps={args.steps}",
                f"--save_freq={args.steps}",
                f"--output_dir={run_dir}",
                f"--policy.vae_path={codec}",
                *(f"--{k}={v}" for k, v in (EARLIER_DEMO | FLOAT32).items()),  # what this benchmark ran on
                *VARIANTS[name],
            ]
            run(cmd, out / f"variant{i}.log")
        results[name] = future_frame_metrics(ckpt, args.heldout)
        print(name, results[name], flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    lines = [
        f"{args.steps} updates each; PSNR (dB) / SSIM of the frame 16 steps ahead on held-out episodes",
        "",
        "| variant | sampled | mean path | copy |",
        "|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['sampled_psnr']:.2f} / {r['sampled_ssim']:.3f} | "
            f"{r['mean_path_psnr']:.2f} / {r['mean_path_ssim']:.3f} | {r['copy_psnr']:.2f} / {r['copy_ssim']:.3f} |"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
