"""``patchwam-fit-codec``: fit the PCA frame codec (``--policy.image_codec=pca``) to recorded frames.

    patchwam-fit-codec --dataset-root data/drawer-open --output data/drawer-open-codec

The codec itself (:class:`~lerobot_patchwam.core.image_codecs.PCAPatchCodec`) is a frozen part of
the model; this command reads a dataset's frames, fits it, and writes its folder atomically. A
dataset of several cameras is fitted on its frames composed as the policy composes them:

    patchwam-fit-codec --dataset-root data/pick-2cam --output data/pick-2cam-codec --image-size 96 64 --row-heights 64 32

or in another layout of the policy's (``--policy.camera_layout``), e.g. LIBERO's two views side by side:

    patchwam-fit-codec --dataset-root data/libero --output data/libero-codec --image-size 64 128 \
        --camera-layout '[["observation.images.image", "observation.images.image2"]]'
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch
from torch import Tensor

from ..core.cameras import compose_cameras
from ..core.image_codecs import PCAPatchCodec
from ..data.atomic import atomic_folder
from ..data.reading import open_dataset
from ..patchwam.configuration_patchwam import default_camera_layout
from ..world_model.metrics import psnr


def dataset_frames(
    root: Path,
    image_key: str | None = None,
    max_frames: int = 4096,
    image_size: tuple[int, int] | None = None,
    row_heights: list[int] | None = None,
    camera_layout: list[list[str]] | None = None,
) -> Tensor:
    """Up to ``max_frames`` frames, evenly spaced, of a local LeRobotDataset: of ``image_key``, or
    of its one camera, or, for several cameras, composed as the policy composes them (in
    ``camera_layout``, default the paper's: the first camera on top, the others side by side below;
    ``image_size``, the policy's, defaults to the first camera's size, and ``row_heights`` to equal
    rows). As in the policy, the layout may leave a dataset camera out, and names no other."""
    dataset = open_dataset(root, "local/frames")
    cameras = dataset.meta.camera_keys
    if not cameras:
        raise ValueError(f"The dataset at {root} has no camera features to fit an image codec to.")
    if image_key is not None and image_key not in cameras:
        raise ValueError(f"The dataset has no camera `{image_key}`; its cameras are {cameras}.")
    keys = [image_key] if image_key else cameras
    layout = camera_layout or default_camera_layout(keys)
    unknown = sorted({k for row in layout for k in row} - set(keys))
    if unknown:  # the policy's rule: the layout's cameras are the dataset's, the others are unused
        raise ValueError(
            f"The camera layout {layout} names cameras {unknown} that are not among the dataset's "
            f"cameras {keys}: name those in `--camera-layout`."
        )
    step = max(1, math.ceil(len(dataset) / max_frames))
    items = [dataset[i] for i in range(0, len(dataset), step)]
    used = list(dict.fromkeys(k for row in layout for k in row))
    frames = {k: torch.stack([it[k] for it in items]) for k in used}
    if layout == [[used[0]]]:
        return frames[used[0]]  # one camera, as it is stored
    size = tuple(image_size) if image_size else tuple(frames[used[0]].shape[-2:])
    return compose_cameras(frames, layout, size, row_heights)


def fit_codec(
    root: Path,
    output: Path,
    patch_size: int = 8,
    token_dim: int = 48,
    image_key: str | None = None,
    overwrite: bool = False,
    image_size: tuple[int, int] | None = None,
    row_heights: list[int] | None = None,
    camera_layout: list[list[str]] | None = None,
) -> dict:
    """Fit a :class:`PCAPatchCodec` to a dataset's frames (composed, for several cameras: see
    :func:`dataset_frames`) and save it to ``output`` (atomically)."""
    frames = dataset_frames(
        Path(root), image_key, image_size=image_size, row_heights=row_heights, camera_layout=camera_layout
    )
    codec = PCAPatchCodec.fit(frames, patch_size, token_dim)
    grid = (frames.shape[-2] // patch_size, frames.shape[-1] // patch_size)
    reconstruction_psnr = psnr(codec.decode(codec.encode(frames), grid), frames).mean().item()
    with atomic_folder(output, overwrite) as staging:
        codec.save_pretrained(staging)
    return {"frames": len(frames), "token_dim": token_dim, "reconstruction_psnr": reconstruction_psnr}


def camera_layout_arg(text: str) -> list[list[str]]:
    """``--camera-layout``'s JSON: a list of rows, each a list of camera keys."""
    try:
        layout = json.loads(text)
    except ValueError:
        layout = None
    rows_ok = isinstance(layout, list) and layout and all(isinstance(r, list) and r for r in layout)
    if not (rows_ok and all(isinstance(k, str) for r in layout for k in r)):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a camera layout: give rows of camera keys as JSON, for example "
            '\'[["observation.images.image", "observation.images.image2"]]\'.'
        )
    return layout


def add_frame_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that say which frames a codec is fitted to, as the policy composes them:
    ``--image-key``, ``--image-size``, ``--row-heights``, ``--camera-layout`` (the last three are
    the policy's ``image_size``, ``camera_row_heights`` and ``camera_layout``)."""
    parser.add_argument(
        "--image-key", default=None, help="one camera to fit (default: every camera, composed)"
    )
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=None,
        metavar=("H", "W"),
        help="size of the composed frame of several cameras: the policy's `image_size` (default: the first camera's)",
    )
    parser.add_argument(
        "--row-heights",
        type=int,
        nargs="+",
        default=None,
        help="height of each camera row of the composed frame: the policy's `camera_row_heights`",
    )
    parser.add_argument(
        "--camera-layout",
        type=camera_layout_arg,
        default=None,
        help="rows of camera keys, as JSON: the policy's `camera_layout` (default: the first camera over the others)",
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="patchwam-fit-codec", description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset-root", type=Path, required=True, help="a local LeRobotDataset")
    p.add_argument("--output", type=Path, required=True, help="folder to write the codec to")
    p.add_argument("--patch-size", type=int, default=8)
    p.add_argument("--token-dim", type=int, default=48)
    add_frame_arguments(p)
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    try:
        info = fit_codec(
            args.dataset_root,
            args.output,
            args.patch_size,
            args.token_dim,
            args.image_key,
            args.overwrite,
            args.image_size,
            args.row_heights,
            args.camera_layout,
        )
    except (FileExistsError, ValueError) as err:
        p.error(str(err))
    print(
        f"Fitted a {args.token_dim}-value PCA patch codec on {info['frames']} frames "
        f"(reconstruction {info['reconstruction_psnr']:.1f} dB); use it with "
        f"`--policy.image_codec=pca --policy.vae_path={args.output}`."
    )


if __name__ == "__main__":
    main()
