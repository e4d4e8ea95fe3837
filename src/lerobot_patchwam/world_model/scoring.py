"""Scoring the world-model half: the predicted frame H steps ahead against the real one.

PSNR and SSIM of PatchWAM's predicted future frame on held-out episodes, next to the copy baseline
"the future equals the present". Used by ``patchwam-demo`` and by the benchmarks.
"""

from __future__ import annotations

from pathlib import Path

import torch
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import OBS_IMAGE, OBS_STATE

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
    """
    policy = PatchWAMPolicy.from_pretrained(checkpoint)
    if num_inference_steps:  # more solver steps for the preview than for control, if asked
        policy.config.num_inference_steps = num_inference_steps
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    ds = open_dataset(heldout_root, "local/heldout", policy.config)
    H = policy.config.chunk_size
    # windows whose future frame lies inside the episode
    idx = [i for i in range(0, len(ds), stride) if not bool(ds[i][f"{OBS_IMAGE}_is_pad"][1])]
    g = torch.Generator().manual_seed(seed)
    scores = {name: ([], []) for name in ("sampled", "mean_path", "copy")}
    preview = []
    for start in range(0, len(idx), 16):
        items = [ds[i] for i in idx[start : start + 16]]
        images = torch.stack([it[OBS_IMAGE] for it in items])
        current, future = images[:, 0], images[:, 1]
        obs = pre(
            {
                OBS_STATE: torch.stack([it[OBS_STATE][0] for it in items]),
                OBS_IMAGE: current,
                "task": [it["task"] for it in items],
            }
        )
        B, n, D = len(items), policy.layout.num_frame_tokens, policy.image_codec.token_dim
        noise = torch.randn(B, n + H, D, generator=g)
        guesses = {"copy": current}
        for name, scale in (("sampled", 1.0), ("mean_path", 0.0)):
            policy.reset()
            policy.predict_action_chunk(obs, noise=torch.cat([scale * noise[:, :n], noise[:, n:]], dim=1))
            guesses[name] = torch.nn.functional.interpolate(
                policy.decode_future(), size=future.shape[-2:], mode="bilinear", antialias=True
            )
        for name, guess in guesses.items():
            scores[name][0].append(psnr(guess, future))
            scores[name][1].append(ssim(guess, future))
        if len(preview) < preview_count:
            preview.extend(zip(current, guesses["sampled"], guesses["mean_path"], future, strict=True))
    result = {"windows": len(idx), "horizon": H}
    for name, (p, s) in scores.items():
        result[f"{name}_psnr"] = torch.cat(p).mean().item()
        result[f"{name}_ssim"] = torch.cat(s).mean().item()
    if preview_path is not None:
        save_preview(preview[:preview_count], preview_path, H)
    return result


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
