"""Checks that turn silently wrong training into a clear error or a loud warning.

- :func:`check_training_data`: before the first update, the dataset's statistics must be finite
  (naming the feature and the episodes that are not), and episodes shorter than the window are
  reported.
- :func:`check_finite_loss`: a non-finite loss stops training, on every process, before anything
  is saved.
- :func:`check_finite_weights`: a policy whose weights are not finite is never saved.
- :func:`check_output_dir`: before the first update, the training's output folder can be written
  (LeRobot would otherwise train until its first save and fail there).

They need only what LeRobot hands the policy (its dataset metadata, the loss, the state dict), so
the model imports no dataset I/O.
"""

from __future__ import annotations

import json
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

# The statistics LeRobot's normalisers read; a NaN or inf value in a frame shows in these.
_STATS = ("min", "max", "mean", "std")


def _finite(stats: dict) -> bool:
    return all(np.isfinite(np.asarray(stats[s], dtype=np.float64)).all() for s in _STATS if s in stats)


def episodes_with_non_finite_values(root: str | Path, key: str) -> list[int]:
    """The episodes whose per-episode statistics of ``key`` are not finite (read from the dataset's
    ``meta/episodes`` files, where LeRobot keeps them; empty when they are not there)."""
    import pyarrow.parquet as pq

    bad = set()
    for path in sorted(Path(root, "meta", "episodes").glob("*/*.parquet")):
        columns = [f"stats/{key}/{s}" for s in _STATS]
        table = pq.read_table(path)
        present = [c for c in columns if c in table.column_names]
        if not present or "episode_index" not in table.column_names:
            continue
        episodes = table.column("episode_index").to_pylist()
        for column in present:
            for episode, value in zip(episodes, table.column(column).to_pylist()):
                if not np.isfinite(np.asarray(value, dtype=np.float64)).all():
                    bad.add(int(episode))
    return sorted(bad)


def listed(items: list, limit: int = 10, quote: bool = False) -> str:
    """The first ``limit`` items, comma-separated (in backticks with ``quote``), and how many more."""
    shown = ", ".join(f"`{i}`" if quote else str(i) for i in items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def check_training_data(dataset_meta, config) -> None:
    """Refuse a dataset whose state or action statistics are not finite; warn about short episodes.

    ``dataset_meta`` is the ``LeRobotDatasetMetadata`` that ``lerobot-train`` builds the policy from.
    """
    keys = [
        k
        for k, ft in {**config.input_features, **config.output_features}.items()
        if ft.type.name in ("STATE", "ACTION", "ENV")
    ]
    stats = dataset_meta.stats or {}
    for key in keys:
        if key in stats and not _finite(stats[key]):
            episodes = episodes_with_non_finite_values(dataset_meta.root, key)
            where = f"in episode(s) {listed(episodes)}" if episodes else "in some frames"
            raise ValueError(
                f"The dataset {dataset_meta.repo_id} has NaN or infinite values of `{key}` {where}: its "
                "statistics are not finite, so every normalised value and the loss would be NaN. Remove "
                "or repair those episodes (for example with `lerobot-edit-dataset --operation.type="
                "delete_episodes`) and train again."
            )
    window = config.chunk_size + 1
    lengths = dict(zip(dataset_meta.episodes["episode_index"], dataset_meta.episodes["length"]))
    short = sorted(int(ep) for ep, n in lengths.items() if n < window)
    if short:
        logging.warning(
            "%d of %d episodes of %s are shorter than PatchWAM's window of chunk_size + 1 = %d frames "
            "(episode(s) %s): none of their windows has a real frame %d steps ahead, so they train the "
            "actions only (the future-frame loss is masked where its target is padding). Record longer "
            "episodes or lower `--policy.chunk_size`.",
            len(short),
            len(lengths),
            dataset_meta.repo_id,
            window,
            listed(short),
            config.chunk_size,
        )


def check_finite_loss(
    loss: torch.Tensor, terms: dict[str, torch.Tensor], agree: bool = True
) -> dict[str, float]:
    """Stop training on a non-finite loss, on every process at once; returns the terms as floats.

    Called from ``forward`` in training, before the update and any save. The loss and its terms
    reach the host in one copy, the one LeRobot's log needs anyway (its metrics take floats), so the
    check adds no synchronisation of its own; under ``accelerate launch`` the processes agree on
    the flag first (:func:`~lerobot_patchwam.training.distributed.any_process`), so that all of them stop
    and none is left waiting for the others in the next collective.
    """
    from .distributed import any_process

    values = torch.stack([loss.detach().float(), *(t.detach().float() for t in terms.values())])
    local = ~torch.isfinite(values[0])
    stop = any_process(local) if agree else local  # `agree`: training (LeRobot's eval loss: local)
    host = values.tolist()
    info = dict(zip(terms, host[1:]))
    if bool(stop):
        described = ", ".join(f"{k}={v:.4g}" for k, v in info.items())
        where = (
            f"The training loss is {host[0]} ({described})"
            if bool(local)
            else "The training loss is not finite on another process"
        )
        raise FloatingPointError(
            f"{where}; training stops here, on every process, so that no checkpoint with "
            "non-finite weights is saved. Check the dataset for NaN or infinite states and actions, "
            "or lower the learning rate (`--policy.optimizer_lr`)."
        )
    return info


def check_finite_weights(state_dict: dict[str, torch.Tensor], where: str | Path) -> None:
    """Refuse to save weights that are not finite (a checkpoint that would predict NaN)."""
    bad = [k for k, t in state_dict.items() if t.is_floating_point() and not torch.isfinite(t).all()]
    if bad:
        raise FloatingPointError(
            f"Not saving {where}: {len(bad)} weight tensor(s) hold NaN or infinite values "
            f"({listed(bad, 3)}). Training diverged; resume from an earlier checkpoint with a lower "
            "learning rate, and check the dataset for non-finite values."
        )


TRAINING_COMMANDS = ("lerobot-train", "patchwam-train")


def training_argv() -> list[str] | None:
    """The command line of this process when it is ``lerobot-train`` or ``patchwam-train`` (by console
    script or ``python -m``), as ``[command, *arguments]``; else ``None``."""
    name = Path(sys.argv[0]).name.replace("_", "-").removesuffix(".py")
    return [name, *sys.argv[1:]] if name in TRAINING_COMMANDS else None


def training_output_dir(argv: list[str]) -> Path:
    """The ``--output_dir`` of a training command line, or of its ``--config_path`` file; LeRobot's
    default parent (``outputs/train``) when neither names one."""
    values: dict[str, str] = {}
    for i, arg in enumerate(argv):
        for flag in ("--output_dir", "--config_path"):
            if arg.startswith(flag + "="):
                values[flag] = arg.split("=", 1)[1]
            elif arg == flag and i + 1 < len(argv):
                values[flag] = argv[i + 1]
    if "--output_dir" in values:
        return Path(values["--output_dir"])
    config_path = values.get("--config_path")
    if config_path and Path(config_path).is_file():
        named = json.loads(Path(config_path).read_text()).get("output_dir")
        if named:
            return Path(named)
    return Path("outputs", "train")


def check_output_dir(output_dir: Path) -> None:
    """Refuse to train into a folder that cannot be created or written: a file is in the way, or the
    nearest existing folder takes no new file (read-only, no permission)."""
    parent = Path(output_dir).absolute()
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    try:
        if not parent.is_dir():
            raise NotADirectoryError(f"{parent} is a file")
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as err:
        raise PermissionError(
            f"The output folder {output_dir} cannot be written ({type(err).__name__}: {err}): training would "
            "run until its first checkpoint and fail there. Choose a folder you can write with "
            "`--output_dir=DIR`."
        ) from None
