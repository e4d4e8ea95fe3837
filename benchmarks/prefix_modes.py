"""PatchWAM's two prefix modes on the demo task: success against the number of Euler steps K.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl .venv/bin/python -m benchmarks.prefix_modes \
        --output outputs/prefix_modes --steps-list 1 2 3 5 10 --episodes 20

Records the demo's data (`drawer-open-v3`, 50 expert episodes at 64x64, action noise 0.1) and fits
its PCA codec, trains `configs/demo_drawer_open.json` as it was before the tuning sweep chose the
demo's setting (``EARLIER_DEMO``: replanning every 2 actions; 1,300 updates, float32) twice with
`lerobot-train` — the paper's `prefix_conditioning=noisy` and `clean` (same data, seed, batch,
updates) — and evaluates each
final checkpoint with `lerobot-eval` at every K of `--steps-list` (`--policy.num_inference_steps=K`)
on the same seeds (`--eval-seed`, +1, ...). Writes
`results.json` and `results.md` (success with 95% Wilson intervals). Resumable: a trained
checkpoint or an evaluated block of 10 episodes is reused, so a stopped run goes on where it was.
"""

from __future__ import annotations

import argparse
import json
from argparse import Namespace
from pathlib import Path

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.commands.runner import bin_path
from lerobot_patchwam.commands.runner import run_logged as run
from lerobot_patchwam.sim.record import record

from .harness.evaluation import evaluate
from .harness.peers import EARLIER_DEMO, EARLIER_DEMO_STEPS, FLOAT32
from .harness.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
MODES = ("noisy", "clean")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/prefix_modes"))
    p.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    p.add_argument("--steps-list", type=int, nargs="+", default=[5, 10])
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes per (mode, K)")
    p.add_argument("--eval-seed", type=int, default=2000, help="first evaluation seed (never used to tune)")
    p.add_argument(
        "--train-steps", type=int, default=None, help="updates (default: the earlier demo's 1,300)"
    )
    args = p.parse_args()
    out = args.output.resolve()
    data, codec = out / "data", out / "codec"
    if not data.exists():
        record("drawer-open-v3", data, 50, 64, seed=0, action_noise=0.1)
    if not codec.exists():
        fit_codec(data, codec)
    steps = args.train_steps or EARLIER_DEMO_STEPS
    env = Namespace(task="drawer-open-v3", image_size=64, episode_length=150)
    results = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() else {}
    for mode in args.modes:
        run_dir = out / f"train_{mode}"
        ckpt = run_dir / "checkpoints" / "last" / "pretrained_model"
        if not ckpt.exists():
            run(
                [
                    bin_path("lerobot-train"),
                    f"--config_path={ROOT / 'configs' / 'demo_drawer_open.json'}",
                    f"--dataset.root={data}",
                    "--dataset.repo_id=local/drawer-open-v3",
                    f"--steps={steps}",
                    f"--save_freq={steps}",
                    f"--output_dir={run_dir}",
                    f"--policy.vae_path={codec}",
                    # what this benchmark ran on, the prefix mode its variable
                    *(
                        f"--{k}={v}"
                        for k, v in (EARLIER_DEMO | FLOAT32 | {"policy.prefix_conditioning": mode}).items()
                    ),
                ],
                out / f"train_{mode}.log",
            )
        for K in args.steps_list:
            rate = evaluate(
                ckpt,
                out / f"eval_{mode}_K{K}",
                env,
                args.episodes,
                extra=(f"--policy.num_inference_steps={K}",),
                first_seed=args.eval_seed,
            )
            lo, hi = wilson_interval(rate * args.episodes, args.episodes)
            results.setdefault(mode, {})[str(K)] = {
                "success": rate,
                "episodes": args.episodes,
                "ci95": [lo, hi],
            }
            print(f"{mode} K={K}: {100 * rate:.0f}% ({100 * lo:.0f}-{100 * hi:.0f}%)", flush=True)
            (out / "results.json").write_text(json.dumps(results, indent=2))
    lines = [
        f"Success on drawer-open-v3 ({args.episodes} episodes, seeds {args.eval_seed}+), 95% Wilson intervals",
        "",
        "| K | " + " | ".join(results) + " |",
        "|---|" + "---|" * len(results),
    ]
    for K in sorted({int(k) for r in results.values() for k in r}):
        cells = [
            f"{100 * r[str(K)]['success']:.0f}% ({100 * r[str(K)]['ci95'][0]:.0f}-{100 * r[str(K)]['ci95'][1]:.0f})"
            if str(K) in r
            else ""
            for r in results.values()
        ]
        lines.append(f"| {K} | " + " | ".join(cells) + " |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
