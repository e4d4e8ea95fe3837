"""What the PCA frame codec keeps of small objects, against the number of components per patch.

    .venv/bin/python -m benchmarks.codec_detail --dataset-root outputs/policy_comparison/data/pick-place-v3 \
        --token-dims 48 96 192 --output outputs/codec_detail

Mean PSNR hides a one- or two-pixel object (a puck, a goal marker, a ball at 64x64): the tail of
the per-pixel error shows it. For each ``--token-dims`` it fits the codec to the dataset's frames
(as ``patchwam-fit-codec`` does, with its options for composing several cameras), reconstructs
held-out frames, and reports the mean PSNR and the 99th and 99.9th percentiles of the per-pixel
error (largest channel, 0-1 scale); ``frames.png`` shows a few frames (top row) above their
reconstructions, one row per width.

``--marker R G B`` measures one small object of a known colour besides, for instance pick-place's
goal, MetaWorld's ``goal`` site (rgba 0 0 0.8: ``--marker 0 0 0.8``), the only sign in the frame of
where the puck goes: the held-out pixels within ``--marker-tolerance`` of that colour (largest
channel), how many there are a frame, and the reconstruction's mean error on them (0: kept; about
the colour's distance to its surroundings: erased).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from lerobot_patchwam.commands.fit_codec import add_frame_arguments, dataset_frames
from lerobot_patchwam.core.image_codecs import PCAPatchCodec
from lerobot_patchwam.world_model.metrics import psnr


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset-root", type=Path, required=True)
    p.add_argument("--token-dims", type=int, nargs="+", default=[48, 96, 192])
    p.add_argument("--patch-size", type=int, default=8)
    p.add_argument("--output", type=Path, required=True)
    p.add_argument("--shown", type=int, default=4, help="frames in the picture")
    p.add_argument(
        "--marker",
        type=float,
        nargs=3,
        default=None,
        metavar=("R", "G", "B"),
        help="an object's colour (0-1) whose pixels are measured apart",
    )
    p.add_argument("--marker-tolerance", type=float, default=0.2)
    add_frame_arguments(p)
    args = p.parse_args(argv)
    frames = dataset_frames(
        args.dataset_root,
        args.image_key,
        image_size=args.image_size,
        row_heights=args.row_heights,
        camera_layout=args.camera_layout,
    )
    fit, held_out = frames[0::2], frames[1::2]  # alternate frames: fitted on one half, measured on the other
    grid = (frames.shape[-2] // args.patch_size, frames.shape[-1] // args.patch_size)
    shown = torch.linspace(0, len(held_out) - 1, args.shown).long()
    rows, results = [held_out[shown]], {}
    marker = marker_pixels = None
    if args.marker is not None:
        colour = torch.tensor(args.marker).view(1, 3, 1, 1)
        marker = (held_out - colour).abs().amax(1) <= args.marker_tolerance  # (N, H, W)
        if not marker.any():
            raise SystemExit(
                f"No held-out pixel lies within {args.marker_tolerance} of the colour {args.marker}: "
                "check the colour (0-1 RGB) or raise --marker-tolerance."
            )
        marker_pixels = marker.sum().item() / len(held_out)
    for d in args.token_dims:
        codec = PCAPatchCodec.fit(fit, args.patch_size, d)
        rec = codec.decode(codec.encode(held_out), grid).clamp(0, 1)
        error = (rec - held_out).abs().amax(1)  # per pixel, largest channel: (N, H, W)
        p99, p999 = np.percentile(error.numpy(), [99, 99.9])
        results[d] = {
            "psnr_db": psnr(rec, held_out).mean().item(),
            "pixel_error_p99": float(p99),
            "pixel_error_p999": float(p999),
        }
        if marker is not None:
            results[d] |= {
                "marker_pixels_per_frame": marker_pixels,
                "marker_error": error[marker].mean().item(),
            }
        rows.append(rec[shown])
        print(f"token_dim {d}: " + ", ".join(f"{k} {v:.3f}" for k, v in results[d].items()), flush=True)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "results.json").write_text(
        json.dumps(
            {"dataset": str(args.dataset_root), "marker": args.marker, "token_dims": results}, indent=2
        )
    )
    picture = torch.cat([torch.cat(list(r), dim=2) for r in rows], dim=1).permute(1, 2, 0).numpy()
    Image.fromarray((picture * 255).round().astype(np.uint8)).save(args.output / "frames.png")


if __name__ == "__main__":
    main()
