"""``patchwam-filter-idle``: a copy of a LeRobotDataset without its idle steps (paper Appendix E).

    patchwam-filter-idle --dataset-root data/robotwin --output data/robotwin-active --tolerance 1e-3

The paper's "Training data": "On RoboTwin 2.0, idle segments, in which the commanded action matches
the current robot state, are removed from each demonstration before the windows are formed. Idle
steps at the end of a demonstration are kept, because they often contain the release of the
object." A step is idle here when ``|action - state| <= tolerance`` in every dimension, which only
means something when the action is a target state of the same dimension (RoboTwin's joint targets);
the paper gives no tolerance, so the command asks for one. Each episode keeps its final run of idle
steps; the remaining steps are written, in order, into a new dataset (timestamps renumbered at the
dataset's fps, statistics recomputed), so that training windows are formed on the filtered episodes.

The copy is written whole or not at all (:func:`~lerobot_patchwam.data.writing.atomic_copy_of`);
a report of the steps each episode lost is printed and written beside it as
``OUTPUT.idle_report.json``. Frames are decoded and stored again: images losslessly, videos
re-encoded with LeRobot's defaults.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, DEFAULT_FEATURES, OBS_STATE
from tqdm import tqdm

from ..data.reading import open_dataset
from ..data.writing import atomic_copy_of, stored_frame


def idle_steps(action: np.ndarray, state: np.ndarray, tolerance: float) -> np.ndarray:
    """(T,) True where the commanded action matches the current state in every dimension."""
    return np.all(np.abs(action - state) <= tolerance, axis=-1)


def steps_to_remove(idle: np.ndarray) -> np.ndarray:
    """The idle steps of one episode except its final run of idle steps, which is kept."""
    remove = idle.copy()
    end = len(idle)
    while end > 0 and idle[end - 1]:
        end -= 1
    remove[end:] = False
    return remove


def report_path(output: Path) -> Path:
    return output.parent / f"{output.name}.idle_report.json"


def filter_idle(
    root: str | Path,
    output: str | Path,
    tolerance: float,
    overwrite: bool = False,
    repo_id: str | None = None,
    progress: bool = True,
) -> dict:
    """Write the dataset at ``root`` without its idle steps to ``output``; return the report."""
    root, output = Path(root), Path(output)
    if not tolerance >= 0:
        raise ValueError(f"`tolerance` must be zero or positive, got {tolerance}.")
    if output.resolve() == root.resolve():
        raise ValueError(f"`--output` is the dataset itself ({root}); write the filtered copy elsewhere.")
    source = open_dataset(root, repo_id or f"local/{root.name}")
    meta = source.meta
    for key in (ACTION, OBS_STATE):
        if key not in meta.features:
            raise ValueError(
                f"The dataset at {root} has no `{key}` feature; idle steps compare it with the other."
            )
    a_shape, s_shape = tuple(meta.features[ACTION]["shape"]), tuple(meta.features[OBS_STATE]["shape"])
    if a_shape != s_shape:
        raise ValueError(
            f"Idle steps are those whose action equals the current state, but here `{ACTION}` has shape "
            f"{a_shape} and `{OBS_STATE}` {s_shape}: the action is not a target state (for example "
            "LIBERO's end-effector deltas), so this filter does not apply to this dataset."
        )
    columns = source.hf_dataset.select_columns([ACTION, OBS_STATE]).with_format("numpy")[:]
    action, state = np.asarray(columns[ACTION]), np.asarray(columns[OBS_STATE])
    starts, ends = meta.episodes["dataset_from_index"], meta.episodes["dataset_to_index"]
    features = {k: v for k, v in meta.features.items() if k not in DEFAULT_FEATURES}

    episodes, kept = [], []
    for episode, (start, end) in enumerate(zip(starts, ends)):
        remove = steps_to_remove(idle_steps(action[start:end], state[start:end], tolerance))
        n = int(end - start)
        episodes.append({"episode_index": episode, "length": n, "removed": int(remove.sum())})
        kept.append(start + np.flatnonzero(~remove))

    with atomic_copy_of(meta, output, features, repo_id, overwrite) as target:
        bar = tqdm(
            total=sum(len(k) for k in kept), desc="Copying active steps", unit="frame", disable=not progress
        )
        for indices in kept:
            for i in indices.tolist():
                target.add_frame(stored_frame(source[i], features))
                bar.update(1)
            target.save_episode()
        bar.close()

    report = {
        "source": str(root),
        "output": str(output),
        "tolerance": tolerance,
        "frames": int(sum(e["length"] for e in episodes)),
        "removed": int(sum(e["removed"] for e in episodes)),
        "episodes": episodes,
    }
    path = report_path(output)
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, path)
    return report


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="patchwam-filter-idle", description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset-root", type=Path, required=True, help="a local LeRobotDataset")
    p.add_argument("--output", type=Path, required=True, help="folder to write the filtered copy to")
    p.add_argument(
        "--tolerance",
        type=float,
        required=True,
        help="a step is idle when |action - state| <= TOLERANCE in every dimension (units of the data)",
    )
    p.add_argument("--repo-id", default=None, help="repo id of the source and the copy (default: local/NAME)")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT once the new copy is complete")
    args = p.parse_args(argv)
    try:
        report = filter_idle(args.dataset_root, args.output, args.tolerance, args.overwrite, args.repo_id)
    except (FileExistsError, ValueError) as err:
        p.error(str(err))
    for e in report["episodes"]:
        print(f"episode {e['episode_index']}: {e['length']} steps, {e['removed']} idle steps removed")
    print(
        f"Removed {report['removed']} of {report['frames']} steps; wrote {args.output} and "
        f"{report_path(args.output)}."
    )


if __name__ == "__main__":
    main()
