"""``patchwam-mix``: one LeRobotDataset from several, labelled and action-free, to train PatchWAM on.

    patchwam-record --task mt10 --episodes 50 --root data/mt10
    patchwam-record --task hammer-v3,lever-pull-v3 --episodes 20 --action-free --action-noise 0.3 \\
        --keep-failures --root data/video
    patchwam-mix --datasets data/mt10 data/video --root data/mt10-video
    lerobot-train --policy.type=patchwam --dataset.repo_id=local/mt10-video --dataset.root=data/mt10-video ...

``lerobot-train`` reads one dataset (LeRobot's multi-dataset loader is switched off in its
factory), so the datasets are written, episode by episode, into one new dataset. Every frame carries
``missing_action_is_pad`` (:mod:`lerobot_patchwam.data.action_free`): the action-free datasets'
flags as recorded, 0 for the frames of a dataset without the flag. The action statistics are those
of the labelled frames only; everything else is LeRobot's. Each episode keeps its own ``task``
string. The datasets must share frame rate and features (names, dtypes and shapes; the flag aside).

The mix is written whole or not at all, and an existing ``--root`` is refused unless
``--overwrite``. Frames are decoded and stored again: images losslessly, videos re-encoded.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, DEFAULT_FEATURES
from tqdm import tqdm

from ..data.action_free import MISSING_ACTION, MISSING_ACTION_FEATURE, write_labelled_action_stats
from ..data.reading import open_dataset
from ..data.writing import atomic_copy_of, stored_frame


def _signature(features: dict) -> dict:
    return {
        k: (v["dtype"], tuple(v["shape"]))
        for k, v in features.items()
        if k not in DEFAULT_FEATURES and k != MISSING_ACTION
    }


def mix(
    roots: list[str | Path],
    output: str | Path,
    overwrite: bool = False,
    repo_id: str | None = None,
    progress: bool = True,
) -> dict:
    """Write the datasets at ``roots`` into one new dataset at ``output``; a summary per source."""
    roots, output = [Path(r) for r in roots], Path(output)
    if len(roots) < 2:
        raise ValueError(f"Name at least two datasets to mix, got {len(roots)}.")
    if any(r.resolve() == output.resolve() for r in roots):
        raise ValueError(f"`--root` ({output}) is one of the datasets mixed; write the mix elsewhere.")
    for r in roots:
        if not (r / "meta" / "info.json").is_file():
            raise ValueError(f"{r} is not a LeRobotDataset (it has no meta/info.json): name local datasets.")
    sources = [open_dataset(r, f"local/{r.name}") for r in roots]
    first = sources[0].meta
    for root, ds in zip(roots[1:], sources[1:], strict=True):
        if ds.meta.fps != first.fps:
            raise ValueError(
                f"{root} is at {ds.meta.fps} fps but {roots[0]} at {first.fps}: mix datasets of one rate."
            )
        if _signature(ds.meta.features) != _signature(first.features):
            mine, theirs = _signature(ds.meta.features), _signature(first.features)
            differ = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
            raise ValueError(
                f"{root} and {roots[0]} differ in the features {', '.join(differ)} "
                f"({root}: {[mine.get(k) for k in differ]}, {roots[0]}: {[theirs.get(k) for k in differ]}): "
                "mix datasets of one robot and camera layout."
            )
    features = {k: v for k, v in first.features.items() if k not in DEFAULT_FEATURES}
    features[MISSING_ACTION] = MISSING_ACTION_FEATURE
    labelled: list[np.ndarray] = []
    summary = []
    total = sum(ds.meta.total_frames for ds in sources)
    with atomic_copy_of(first, output, features, repo_id, overwrite) as target:
        bar = tqdm(total=total, desc="Mixing", unit="frame", disable=not progress)
        for root, ds in zip(roots, sources, strict=True):
            has_flag = MISSING_ACTION in ds.meta.features
            counts = {"dataset": str(root), "episodes": 0, "frames": 0, "action_free_frames": 0}
            episodes = ds.meta.episodes
            for start, end in zip(episodes["dataset_from_index"], episodes["dataset_to_index"], strict=True):
                for i in range(int(start), int(end)):
                    item = ds[i]
                    frame = stored_frame(item, {k: v for k, v in features.items() if k != MISSING_ACTION})
                    missing = float(item[MISSING_ACTION].reshape(-1)[0]) > 0.5 if has_flag else False
                    frame[MISSING_ACTION] = np.full(1, float(missing), dtype=np.float32)
                    if not missing:
                        labelled.append(np.asarray(frame[ACTION], dtype=np.float32))
                    target.add_frame(frame)
                    counts["frames"] += 1
                    counts["action_free_frames"] += missing
                    bar.update(1)
                target.save_episode()
                counts["episodes"] += 1
            summary.append(counts)
        bar.close()
        write_labelled_action_stats(target, np.stack(labelled) if labelled else np.zeros((0, 1)))
    return {"root": str(output), "sources": summary}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="patchwam-mix", description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", type=Path, nargs="+", required=True, help="local LeRobotDatasets to mix")
    p.add_argument("--root", type=Path, required=True, help="folder of the new dataset")
    p.add_argument("--repo-id", default=None, help="repo id of the mix (default: local/NAME)")
    p.add_argument("--overwrite", action="store_true", help="replace ROOT once the mix is complete")
    args = p.parse_args(argv)
    try:
        summary = mix(args.datasets, args.root, args.overwrite, args.repo_id)
    except (FileExistsError, ValueError) as err:
        p.exit(2, f"patchwam-mix: error: {err}\n")
    for s in summary["sources"]:
        print(
            f"{s['dataset']}: {s['episodes']} episodes, {s['frames']} frames, "
            f"{s['action_free_frames']} of them action-free"
        )
    print(f"Wrote {summary['root']}.")


if __name__ == "__main__":
    main()
