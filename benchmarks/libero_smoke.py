"""LIBERO end to end at toy scale: a tiny-preset PatchWAM with the paper's two-view composition
(agent view and wrist view side by side) trained for a few updates on random data of LIBERO's
features, then one short episode of `lerobot-eval --env.type=libero`.

LeRobot's `libero` extra (hf-libero, robosuite) pins MuJoCo 3.3.7, older than the 3.8 the
project's MetaWorld and Fetch envs use, so it lives in an environment of its own that sees the
project's one through a .pth file (nothing of the main environment changes):

    python3.12 -m venv /tmp/libero_venv
    .venv/bin/python -c "import site; print(site.getsitepackages()[0])" > /tmp/libero_venv/lib/python3.12/site-packages/main.pth
    /tmp/libero_venv/bin/pip install "hf-libero>=0.1.4,<0.2"
    MUJOCO_GL=egl /tmp/libero_venv/bin/python -m benchmarks.libero_smoke --output /tmp/libero_smoke

Writes `results.json` (the eval's summary and the wall time of each part).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from lerobot_patchwam.commands.runner import run_logged
from lerobot_patchwam.data.writing import atomic_dataset, write_episodes

CAMERAS = ("observation.images.image", "observation.images.image2")  # LeRobot's LIBERO names
STATE_DIM, ACTION_DIM = 8, 7


def tiny_libero_dataset(root: Path, episodes: int = 2, length: int = 24) -> Path:
    """Random frames with the features LeRobot's LIBERO env gives a policy."""
    rng = np.random.default_rng(0)
    features = {
        k: {"dtype": "image", "shape": (64, 64, 3), "names": ["height", "width", "channel"]} for k in CAMERAS
    }
    features["observation.state"] = {"dtype": "float32", "shape": (STATE_DIM,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (ACTION_DIM,), "names": None}

    def episode():
        return [
            {
                **{k: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for k in CAMERAS},
                "observation.state": rng.standard_normal(STATE_DIM).astype(np.float32),
                "action": rng.uniform(-1, 1, ACTION_DIM).astype(np.float32),
                "task": "put the bowl on the plate",
            }
            for _ in range(length)
        ]

    with atomic_dataset("local/libero_tiny", root, fps=20, features=features, overwrite=True) as ds:
        write_episodes(ds, (episode() for _ in range(episodes)))
    return root


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--output", type=Path, default=Path("outputs/libero_smoke"))
    p.add_argument("--episode-length", type=int, default=8)
    args = p.parse_args()
    out = args.output.resolve()
    out.mkdir(parents=True, exist_ok=True)
    py, times = sys.executable, {}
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
            "--env.task=libero_spatial",
            "--env.task_ids=[0]",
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
    result = {"overall": info["overall"], **times}
    (out / "results.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
