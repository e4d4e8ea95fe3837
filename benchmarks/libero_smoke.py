"""LIBERO end to end at toy scale, offline: the scene assets hf-libero can ask for, a tiny-preset
PatchWAM with the paper's two-view composition (agent view beside wrist view) trained for a few
updates on random data of LIBERO's features, one bounded episode of `lerobot-eval --env.type=libero`
on the first task of each of the paper's four suites, and what a step costs at two image sizes.

LeRobot's `libero` extra (hf-libero, robosuite) pins MuJoCo 3.3.7, older than the 3.8 the
project's MetaWorld and Fetch envs use, so it lives in an environment of its own that sees the
project's one (`make libero`, `scripts/setup_libero.sh`; nothing of `.venv` changes):

    make libero
    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv-libero/bin/python -m benchmarks.libero_smoke --output outputs/libero_smoke

Writes `results.json`: the missing assets (none expected), the eval's per-suite summary, the wall
time of each part, and per image size the seconds of a reset and of a step (physics and the render
of both views).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from lerobot_patchwam.commands.runner import run_logged
from lerobot_patchwam.data.writing import atomic_dataset, write_episodes
from lerobot_patchwam.sim.libero import CAMERAS, SUITES, missing_assets, step_cost, used_objects

STATE_DIM, ACTION_DIM = 8, 7


def tiny_libero_dataset(
    root: Path, episodes: int = 2, length: int = 24, tasks: tuple[str, ...] = ("put the bowl on the plate",)
) -> Path:
    """Random frames with the features LeRobot's LIBERO env gives a policy: ``episodes`` episodes of
    ``length`` frames for each instruction of ``tasks``."""
    rng = np.random.default_rng(0)
    features = {
        k: {"dtype": "image", "shape": (64, 64, 3), "names": ["height", "width", "channel"]} for k in CAMERAS
    }
    features["observation.state"] = {"dtype": "float32", "shape": (STATE_DIM,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (ACTION_DIM,), "names": None}

    def episode(task: str):
        return [
            {
                **{k: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for k in CAMERAS},
                "observation.state": rng.standard_normal(STATE_DIM).astype(np.float32),
                "action": rng.uniform(-1, 1, ACTION_DIM).astype(np.float32),
                "task": task,
            }
            for _ in range(length)
        ]

    with atomic_dataset("local/libero_tiny", root, fps=20, features=features, overwrite=True) as ds:
        write_episodes(ds, (episode(task) for task in tasks for _ in range(episodes)))
    return root


def main(argv: list[str] | None = None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--output", type=Path, default=Path("outputs/libero_smoke"))
    p.add_argument("--suites", nargs="+", default=list(SUITES), choices=SUITES)
    p.add_argument("--episode-length", type=int, default=8)
    p.add_argument(
        "--cost-sizes", type=int, nargs="*", default=[128, 224], help="image sizes to time a step at"
    )
    p.add_argument("--cost-steps", type=int, default=20, help="steps timed per size")
    args = p.parse_args(argv)
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    for part in ("train", "eval"):  # a rerun starts afresh
        shutil.rmtree(out / part, ignore_errors=True)
    py, times = sys.executable, {}
    result = {
        "missing_assets": missing_assets(used_objects(args.suites)),
        "missing_registered": missing_assets(),
    }
    if result["missing_assets"]:
        raise SystemExit(
            f"LIBERO's assets lack what the suites use: {result['missing_assets']}. Rerun `make libero`."
        )
    t = time.time()
    data = tiny_libero_dataset(out / "data")
    run_logged(
        [
            py,
            "-m",
            "lerobot.scripts.lerobot_train",
            "--policy.type=patchwam",
            "--policy.preset=tiny",
            f"--policy.camera_layout=[{json.dumps(list(CAMERAS))}]",
            "--policy.image_size=[32,64]",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--dataset.repo_id=local/libero_tiny",
            f"--dataset.root={data}",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--save_freq=2",
            "--wandb.enable=false",
            f"--output_dir={out / 'train'}",
        ],
        out / "train.log",
    )
    times["train_s"] = time.time() - t
    t = time.time()
    ckpt = out / "train" / "checkpoints" / "last" / "pretrained_model"
    run_logged(
        [
            py,
            "-m",
            "lerobot.scripts.lerobot_eval",
            f"--policy.path={ckpt}",
            "--env.type=libero",
            f"--env.task={','.join(args.suites)}",
            "--env.task_ids=[0]",
            "--env.observation_height=64",
            "--env.observation_width=64",
            f"--env.episode_length={args.episode_length}",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={out / 'eval'}",
        ],
        out / "eval.log",
    )
    times["eval_s"] = time.time() - t
    info = json.loads((out / "eval" / "eval_info.json").read_text())
    result |= {"per_suite": info.get("per_group", {}), "overall": info["overall"], **times}
    result["step_cost"] = [step_cost("libero_object", size, args.cost_steps) for size in args.cost_sizes]
    (out / "results.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
