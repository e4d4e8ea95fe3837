"""``patchwam-record``: scripted-expert demonstrations recorded into a LeRobotDataset v3.

    patchwam-record --task drawer-open-v3 --episodes 50 --image-size 64 --root data/drawer-open
    patchwam-record --task mt10 --episodes 20 --root data/mt10   # 20 episodes of each MT10 task
    .venv-libero/bin/python -m lerobot_patchwam.commands.record --task libero_object --episodes 20 \
        --image-size 128 --root data/libero_object   # LIBERO-Object, in LIBERO's environment (make libero)

Several tasks (comma-separated, or ``mt10`` for MetaWorld's MT10 set) go into one dataset, each
episode carrying its task's description as its ``task`` string.

``--action-free`` records video without action labels, for PatchWAM's future-frame term: each
frame's action is a placeholder marked missing (``missing_action_is_pad``, see
:mod:`lerobot_patchwam.data.action_free`); ``patchwam-mix`` puts it beside labelled data.

    patchwam-record --task hammer-v3 --episodes 20 --action-free --action-noise 0.3 --keep-failures \
        --root data/hammer-video

The clean expert action is recorded while a noisy one (``--action-noise``) may be executed, so the
data covers recoveries from small mistakes. Only successful episodes are kept unless
``--keep-failures`` is given. Images are stored as PNG frames (no video decoder needed). An
interrupted or failed recording leaves nothing behind, and an existing root is refused unless
``--overwrite`` is given.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from ..sim.record import record
from ..sim.tasks import task_names


def add_recording_arguments(
    parser: argparse.ArgumentParser, action_noise: float = 0.0, several_tasks: bool = False
) -> None:
    """The options of a recording that ``patchwam-demo`` shares with ``patchwam-record``
    (``several_tasks``: ``--task`` may name several)."""
    task_help = f"one of: {', '.join(task_names())}"
    if several_tasks:
        task_help = (
            "a task, several comma-separated, mt10 (MetaWorld's MT10 set), or libero_object[/N] (LIBERO-Object, "
            "in LIBERO's environment: make libero); " + task_help
        )
    parser.add_argument("--task", default="drawer-open-v3", help=task_help)
    per_task = " of each task" if several_tasks else ""
    parser.add_argument("--episodes", type=int, default=50, help=f"successful episodes to record{per_task}")
    parser.add_argument("--image-size", type=int, default=64, help="side of the square camera image")
    noise_help = "std of Gaussian noise on the executed (not the recorded) actions"
    parser.add_argument("--action-noise", type=float, default=action_noise, help=noise_help)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="patchwam-record", description=__doc__.split("\n\n")[0])
    add_recording_arguments(parser, several_tasks=True)
    parser.add_argument("--root", required=True, type=Path, help="folder of the new dataset")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None, help="episode step limit")
    parser.add_argument("--keep-failures", action="store_true", help="also keep unsuccessful episodes")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --root")
    parser.add_argument("--repo-id", default=None)
    parser.add_argument("--videos", action="store_true", help="store frames as videos instead of images")
    parser.add_argument(
        "--cameras",
        default="",
        help="comma-separated cameras, each as observation.images.NAME (MetaWorld: corner2,gripperPOV; "
        "Fetch: front,gripper_camera_rgb); default: the env's one camera as observation.image",
    )
    parser.add_argument(
        "--upsample",
        type=int,
        default=1,
        help="MetaWorld: render at --image-size divided by this and store each frame enlarged back "
        "(each pixel repeated), as --env.upsample shows them at evaluation",
    )
    parser.add_argument(
        "--action-free",
        action="store_true",
        help="video without action labels: each action stored as a placeholder marked missing "
        "(missing_action_is_pad); mix it with labelled data by patchwam-mix",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
        summary = record(
            args.task,
            args.root,
            args.episodes,
            args.image_size,
            args.seed,
            args.action_noise,
            successful_only=not args.keep_failures,
            overwrite=args.overwrite,
            max_steps=args.max_steps,
            repo_id=args.repo_id,
            use_videos=args.videos,
            action_free=args.action_free,
            cameras=args.cameras,
            upsample=args.upsample,
        )
    except (ValueError, FileExistsError, RuntimeError) as err:
        parser.exit(2, f"patchwam-record: error: {err}\n")
    print(summary)


if __name__ == "__main__":
    main()
