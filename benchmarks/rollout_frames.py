"""Evenly spaced frames of evaluation videos, one row per video, in one PNG: a quick look at how
policies fail (``lerobot-eval`` writes the videos under its output folder).

    .venv/bin/python -m benchmarks.rollout_frames --output rollouts.png --frames 10 \
        outputs/policy_comparison/runs/peg-insert-side-v3/PatchWAM_seed0/eval_*_1350/block0/videos/*/eval_episode_0.mp4
"""

from __future__ import annotations

import argparse
from pathlib import Path

import av
import numpy as np
from PIL import Image


def video_frames(path: Path, n: int) -> np.ndarray:
    """``n`` evenly spaced frames of a video, side by side (H, n * W, 3)."""
    with av.open(str(path)) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    if not frames:
        raise ValueError(f"{path} has no video frames.")
    return np.concatenate([frames[i] for i in np.linspace(0, len(frames) - 1, n).astype(int)], axis=1)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("videos", nargs="+", type=Path)
    p.add_argument("--output", type=Path, required=True)
    p.add_argument("--frames", type=int, default=10, help="frames per video")
    p.add_argument("--scale", type=int, default=2, help="pixels per video pixel (nearest neighbour)")
    args = p.parse_args(argv)
    rows = [video_frames(v, args.frames) for v in args.videos]
    if len({r.shape for r in rows}) > 1:
        raise ValueError("The videos have different frame sizes; pass videos of one evaluation setting.")
    grid = Image.fromarray(np.concatenate(rows, axis=0))
    grid.resize((grid.width * args.scale, grid.height * args.scale), Image.NEAREST).save(args.output)
    for i, v in enumerate(args.videos):
        print(f"row {i + 1}: {v}")


if __name__ == "__main__":
    main()
