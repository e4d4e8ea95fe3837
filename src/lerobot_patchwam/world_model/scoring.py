"""Scoring the world-model half: the predicted frame H steps ahead against the real one.

PSNR and SSIM of PatchWAM's predicted future frame on held-out episodes, next to the copy baseline
"the future equals the present". Used by ``patchwam-demo`` and by the benchmarks.
"""

from __future__ import annotations

from pathlib import Path

import torch
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import OBS_STATE
from torch import Tensor

from ..core.cameras import compose_cameras, resolve_row_heights
from ..data.reading import open_dataset
from ..patchwam.modeling_patchwam import PatchWAMPolicy
from .metrics import psnr, ssim


@torch.no_grad()
def future_frame_metrics(
    checkpoint: Path,
    heldout_root: Path,
    stride: int = 8,
    seed: int = 0,
    preview_path: Path | None = None,
    preview_count: int = 4,
    num_inference_steps: int | None = None,
) -> dict:
    """PSNR/SSIM of the predicted frame H steps ahead vs. the real one, and of the copy baseline.

    Two predictions are scored: ``sampled`` starts the future frame from Gaussian noise, as the
    policy does; ``mean_path`` starts it from zero noise (the centre of the noise distribution),
    which follows the deterministic flow to a less noisy, more averaged frame. Actions start from
    noise in both.

    With one camera the prediction is resized to the camera's own size and scored there. With
    several, the real frames are composed as the policy composes them and scored in that image,
    and each camera's cell on its own besides (``views``: camera -> the same scores).
    """
    policy = PatchWAMPolicy.from_pretrained(checkpoint)
    if num_inference_steps:  # more solver steps for the preview than for control, if asked
        policy.config.num_inference_steps = num_inference_steps
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    ds = open_dataset(heldout_root, "local/heldout", policy.config)
    c = policy.config
    cameras, H = list(c.camera_keys), c.chunk_size
    first = cameras[0]
    # windows whose future frame lies inside the episode
    idx = [i for i in range(0, len(ds), stride) if not bool(ds[i][f"{first}_is_pad"][1])]
    g = torch.Generator().manual_seed(seed)
    names = ("sampled", "mean_path", "copy")
    views = {"": None} if len(cameras) == 1 else {"": None, **dict.fromkeys(cameras)}
    scores = {(view, name): ([], []) for view in views for name in names}
    preview = []
    for start in range(0, len(idx), 16):
        items = [ds[i] for i in idx[start : start + 16]]
        images = {k: torch.stack([it[k] for it in items]) for k in cameras}
        current = {k: v[:, 0] for k, v in images.items()}
        obs = pre(
            {
                OBS_STATE: torch.stack([it[OBS_STATE][0] for it in items]),
                **current,
                "task": [it["task"] for it in items],
            }
        )
        B, n, D = len(items), policy.layout.num_frame_tokens, policy.image_codec.token_dim
        noise = torch.randn(B, n + H, D, generator=g)
        if len(cameras) == 1:
            now, future = current[first], images[first][:, 1]
        else:
            layout = (c.resolved_camera_layout, c.image_size, c.camera_row_heights)
            now = compose_cameras(current, *layout)
            future = compose_cameras({k: v[:, 1] for k, v in images.items()}, *layout)
        guesses = {"copy": now}
        for name, scale in (("sampled", 1.0), ("mean_path", 0.0)):
            policy.reset()
            policy.predict_action_chunk(obs, noise=torch.cat([scale * noise[:, :n], noise[:, n:]], dim=1))
            guesses[name] = torch.nn.functional.interpolate(
                policy.decode_future(), size=future.shape[-2:], mode="bilinear", antialias=True
            )
        for view in views:
            real = future if not view else _cell(future, view, c)
            for name, guess in guesses.items():
                guess = guess if not view else _cell(guess, view, c)
                scores[(view, name)][0].append(psnr(guess, real))
                scores[(view, name)][1].append(ssim(guess, real))
        if len(preview) < preview_count:
            preview.extend(zip(now, guesses["sampled"], guesses["mean_path"], future, strict=True))
    result = {"windows": len(idx), "horizon": H}
    for (view, name), (p, s) in scores.items():
        target = result if not view else result.setdefault("views", {}).setdefault(view, {})
        target[f"{name}_psnr"] = torch.cat(p).mean().item()
        target[f"{name}_ssim"] = torch.cat(s).mean().item()
    if preview_path is not None:
        save_preview(preview[:preview_count], preview_path, H)
    return result


def _cell(image: Tensor, camera: str, config) -> Tensor:
    """One camera's cell of a composed image (B, 3, H, W)."""
    layout, (_, width) = config.resolved_camera_layout, config.image_size
    heights = resolve_row_heights(layout, config.image_size, config.camera_row_heights)
    top = 0
    for row, h in zip(layout, heights, strict=True):
        if camera in row:
            w = width // len(row)
            left = row.index(camera) * w
            return image[..., top : top + h, left : left + w]
        top += h
    raise KeyError(camera)


def save_preview(triples, path: Path, H: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(triples), 4, figsize=(8.8, 2.2 * len(triples)), squeeze=False)
    titles = ("current frame", f"predicted +{H} (sampled)", f"predicted +{H} (mean path)", f"real +{H}")
    for r, images in enumerate(triples):
        for c, img in enumerate(images):
            ax = axes[r][c]
            ax.imshow(img.permute(1, 2, 0).clamp(0, 1).cpu().numpy(), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(titles[c], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
