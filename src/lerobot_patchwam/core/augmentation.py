"""Online image augmentation of training samples (paper Appendix E, "Image augmentation").

The three recipes, in the paper's words:

- ``standard`` (RoboTwin 2.0 and RoboDojo runs other than clean-to-random): "augment half of the
  training samples online. An augmented sample is cropped to between 95% and 100% of each image side
  and rotated by up to 5 degrees, and it additionally receives color changes, Gaussian noise with a
  standard deviation of 0.01, or both. The color changes scale brightness, contrast, and saturation
  by factors between 0.8 and 1.2, shift the hue by up to 11 degrees, and apply a gamma between 0.9
  and 1.1. All camera views and both frames of a sample share the same crop, rotation, and color
  parameters."
- ``libero``: "the same transforms with wider ranges, plus an exposure change, to 65% of the
  samples: crops to at least 92% of each side, rotations of up to 8 degrees, brightness and contrast
  factors between 0.7 and 1.3, saturation factors between 0.75 and 1.25, hue shifts of up to 14
  degrees, gammas between 0.8 and 1.25, exposure changes of up to 0.25 stops, and noise with a
  standard deviation of 0.015."
- ``clean_to_random``: "a stronger randomization, which is applied to 80% of the samples, with
  parameters drawn separately for each camera view and shared by both frames. It scales brightness,
  contrast, and saturation by factors between 0.6 and 1.4, shifts the hue by up to 36 degrees,
  applies a gamma between 0.7 and 1.4 and an exposure change of up to 0.5 stops, scales the red and
  blue channels by up to 15% to change the color temperature, blurs the image with probability 0.3,
  and adds Gaussian noise with a standard deviation of 0.03. With probability 0.5 each, it then
  applies an AdaIN transform, which moves the mean and standard deviation of each color channel
  toward random targets, and an FFT-based transform, which scales the amplitude spectrum of the image
  by random factors between 0.5 and 1.5 while keeping its phase. [...] the run uses no crops or
  rotations."

Where the paper is silent this module chooses, and says so here and in the config field's doc:

- "color changes, noise, or both": one of the three, equally likely.
- The Gaussian noise is drawn independently for every pixel of every frame (the paper lists the
  noise among the transforms but not among the parameters the frames share); everything else is
  one draw per sample (per view in ``clean_to_random``) applied alike to both frames.
- The order is crop, rotation, brightness, contrast, saturation, hue, gamma, exposure, colour
  temperature, blur, noise, AdaIN, FFT amplitude. Rotation fills the corners with black
  (torchvision's default).
- Colour temperature multiplies red by ``1 + t`` and blue by ``1 - t``, ``|t| <= 0.15``.
- Blur is Gaussian with a standard deviation between 0.1 and 2 pixels (torchvision's
  ``GaussianBlur`` default range).
- AdaIN's "random targets" are random numbers, not another image's statistics: per channel a
  target mean uniform in [0.2, 0.8] and a target standard deviation 0.5-1.5 times the current one,
  approached by a random fraction in [0, 1]. The statistics are the current frame's, and the same
  per-channel affine map is applied to both frames. (Another sample's statistics would barely move
  clean demonstrations, whose scenes look alike, which is what this recipe is meant to break.)
- The FFT factors vary smoothly with spatial frequency: per channel, linear in the radial
  frequency between 6 random values at evenly spaced radii (the lowest frequency included), so
  that the transform is a short random filter (independent factors per frequency would add a
  strong noise texture).

Images are float RGB in [0, 1]; each camera is augmented at the size of its cell in the composed
image, the resolution the image codec sees, so that a noise level or a blur radius in pixels means
the same for every camera resolution. Parameters are drawn on the CPU (no device synchronisation);
the images stay on their device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torchvision.transforms.v2.functional as TF
from torch import Tensor
from torchvision.transforms import InterpolationMode

FFT_CONTROL_POINTS = 6


@dataclass(frozen=True)
class Recipe:
    """One augmentation recipe. A ``(low, high)`` pair is a uniform range; a single number ``m`` of an
    angle, a hue, an exposure or a temperature is the range ``[-m, m]``; the defaults change nothing."""

    p: float  # fraction of samples augmented
    per_view: bool = False  # draw the parameters for each camera view (else one draw for all views)
    colour_or_noise: bool = False  # colour changes, noise, or both (one of three); else always both
    crop: float = 1.0  # the smallest fraction of each image side kept
    rotation: float = 0.0  # degrees
    brightness: tuple[float, float] = (1.0, 1.0)
    contrast: tuple[float, float] = (1.0, 1.0)
    saturation: tuple[float, float] = (1.0, 1.0)
    hue: float = 0.0  # degrees
    gamma: tuple[float, float] = (1.0, 1.0)
    exposure: float = 0.0  # stops: a factor 2**e
    temperature: float = 0.0  # red x (1 + t), blue x (1 - t)
    blur_p: float = 0.0
    blur_sigma: tuple[float, float] = (0.1, 2.0)  # pixels
    noise: float = 0.0  # standard deviation, in [0, 1] pixel units
    adain_p: float = 0.0
    adain_mean: tuple[float, float] = (0.2, 0.8)  # target channel mean
    adain_std: tuple[float, float] = (0.5, 1.5)  # target channel std over the current one
    fft_p: float = 0.0
    fft_factor: tuple[float, float] = (1.0, 1.0)


# fmt: off
RECIPES: dict[str, Recipe] = {
    "standard": Recipe(p=0.5, colour_or_noise=True, crop=0.95, rotation=5.0, brightness=(0.8, 1.2),
                       contrast=(0.8, 1.2), saturation=(0.8, 1.2), hue=11.0, gamma=(0.9, 1.1), noise=0.01),
    "libero": Recipe(p=0.65, colour_or_noise=True, crop=0.92, rotation=8.0, brightness=(0.7, 1.3),
                     contrast=(0.7, 1.3), saturation=(0.75, 1.25), hue=14.0, gamma=(0.8, 1.25), exposure=0.25,
                     noise=0.015),
    "clean_to_random": Recipe(p=0.8, per_view=True, brightness=(0.6, 1.4), contrast=(0.6, 1.4),
                              saturation=(0.6, 1.4), hue=36.0, gamma=(0.7, 1.4), exposure=0.5, temperature=0.15,
                              blur_p=0.3, noise=0.03, adain_p=0.5, fft_p=0.5, fft_factor=(0.5, 1.5)),
}
# fmt: on


def draw_parameters(
    recipe: Recipe, batch_size: int, num_views: int, generator: torch.Generator | None = None
) -> dict[str, Tensor]:
    """One draw of every parameter: CPU tensors of shape (B, V, ...), alike across views unless the
    recipe draws per view. ``augmented`` (B, V) says which samples are augmented at all; ``colour``,
    ``noise``, ``blur``, ``adain`` and ``fft`` which parts apply. The draws come from ``generator``
    (on its device), or from the global CPU generator."""
    B, V = batch_size, num_views
    n = V if recipe.per_view else 1
    device = generator.device if generator is not None else None

    def uniform(low: float, high: float, *shape: int) -> Tensor:
        u = torch.rand(B, n, *shape, generator=generator, device=device).cpu()
        return (low + (high - low) * u).expand(B, V, *shape)

    def chance(p: float) -> Tensor:
        return uniform(0.0, 1.0) < p

    augmented = (torch.rand(B, 1, generator=generator, device=device).cpu() < recipe.p).expand(B, V)
    if recipe.colour_or_noise:  # 0: colour, 1: noise, 2: both
        mode = torch.randint(0, 3, (B, n), generator=generator, device=device).cpu().expand(B, V)
        colour, noise = mode != 1, mode != 0
    else:
        colour = noise = torch.ones(B, V, dtype=torch.bool)
    return {
        "augmented": augmented,
        "crop_h": uniform(recipe.crop, 1.0),
        "crop_w": uniform(recipe.crop, 1.0),
        "crop_top": uniform(0.0, 1.0),  # where the crop sits, as a fraction of the room left
        "crop_left": uniform(0.0, 1.0),
        "angle": uniform(-recipe.rotation, recipe.rotation),
        "colour": colour,
        "brightness": uniform(*recipe.brightness),
        "contrast": uniform(*recipe.contrast),
        "saturation": uniform(*recipe.saturation),
        "hue": uniform(-recipe.hue, recipe.hue),
        "gamma": uniform(*recipe.gamma),
        "exposure": uniform(-recipe.exposure, recipe.exposure),
        "temperature": uniform(-recipe.temperature, recipe.temperature),
        "blur": chance(recipe.blur_p),
        "blur_sigma": uniform(*recipe.blur_sigma),
        "noise": noise & (recipe.noise > 0),
        "adain": chance(recipe.adain_p),
        "adain_mean": uniform(*recipe.adain_mean, 3),
        "adain_std": uniform(*recipe.adain_std, 3),
        "adain_strength": uniform(0.0, 1.0),
        "fft": chance(recipe.fft_p),
        "fft_profile": uniform(*recipe.fft_factor, 3, FFT_CONTROL_POINTS),
    }


def augment_cameras(
    images: dict[str, Tensor], recipe: Recipe, generator: torch.Generator | None = None
) -> dict[str, Tensor]:
    """Augment a batch of camera windows: ``images`` maps camera keys to (B, T, 3, h, w) float images
    in [0, 1] (T frames of one sample, here the current frame and the frame H steps ahead).

    The frames of a sample are transformed alike; all views share one draw unless the recipe
    draws per view. Samples that the draw leaves alone are returned unchanged.
    """
    keys = list(images)
    B = images[keys[0]].shape[0]
    params = draw_parameters(recipe, B, len(keys), generator)
    values = {name: value.tolist() for name, value in params.items()}
    out = {key: images[key].clone() for key in keys}
    for b in torch.nonzero(params["augmented"][:, 0]).flatten().tolist():
        for v, key in enumerate(keys):
            q = {n: values[n][b][v] for n in values}
            out[key][b] = augment_window(images[key][b], q, recipe, generator)
    return out


def augment_window(x: Tensor, q: dict, recipe: Recipe, generator: torch.Generator | None = None) -> Tensor:
    """Apply one parameter draw ``q`` (see :func:`draw_parameters`) to the frames ``x`` (T, 3, h, w);
    the pixel noise comes from ``generator`` (on ``x``'s device), or from the global generator."""
    h, w = x.shape[-2:]
    if q["crop_h"] < 1 or q["crop_w"] < 1:
        ch, cw = max(1, round(h * q["crop_h"])), max(1, round(w * q["crop_w"]))
        top, left = round(q["crop_top"] * (h - ch)), round(q["crop_left"] * (w - cw))
        x = TF.resized_crop(x, top, left, ch, cw, [h, w], antialias=True)
    if q["angle"]:
        x = TF.rotate(x, q["angle"], interpolation=InterpolationMode.BILINEAR)
    if q["colour"]:
        x = TF.adjust_brightness(x, q["brightness"])
        x = TF.adjust_contrast(x, q["contrast"])
        x = TF.adjust_saturation(x, q["saturation"])
        x = TF.adjust_hue(x, q["hue"] / 360)
        x = TF.adjust_gamma(x, q["gamma"])
        x = (x * 2 ** q["exposure"]).clamp(0, 1)
        x = colour_temperature(x, q["temperature"])
    if q["blur"]:
        sigma = q["blur_sigma"]
        k = min(2 * math.ceil(3 * sigma) + 1, (min(h, w) - 1) // 2 * 2 + 1)
        x = TF.gaussian_blur(x, [k, k], [sigma, sigma])
    if q["noise"]:
        noise = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        x = (x + recipe.noise * noise).clamp(0, 1)  # torchvision's gaussian_noise, from `generator`
    if q["adain"]:
        x = adain(x, q["adain_mean"], q["adain_std"], q["adain_strength"])
    if q["fft"]:
        x = fft_amplitude(x, torch.tensor(q["fft_profile"], device=x.device, dtype=x.dtype))
    return x.clamp(0, 1)


def colour_temperature(x: Tensor, t: float) -> Tensor:
    """Warmer (``t > 0``) or cooler: red times ``1 + t``, blue times ``1 - t`` (written by hand:
    torchvision has no colour temperature)."""
    gain = torch.tensor([1 + t, 1.0, 1 - t], device=x.device, dtype=x.dtype).view(3, 1, 1)
    return (x * gain).clamp(0, 1)


def adain(x: Tensor, target_mean: list[float], target_std: list[float], strength: float) -> Tensor:
    """Move each channel's mean and standard deviation, those of the first frame, toward random targets:
    mean to ``mu + s (m - mu)``, std to ``sd (1 + s (r - 1))``; one affine map per channel for all
    frames ``x`` (T, 3, h, w)."""
    mu = x[0].mean(dim=(-2, -1))
    sd = x[0].std(dim=(-2, -1)) + 1e-6
    m = torch.tensor(target_mean, device=x.device, dtype=x.dtype)
    r = torch.tensor(target_std, device=x.device, dtype=x.dtype)
    new_mu, new_sd = mu + strength * (m - mu), sd * (1 + strength * (r - 1))
    return (
        (x - mu[:, None, None]) / sd[:, None, None] * new_sd[:, None, None] + new_mu[:, None, None]
    ).clamp(0, 1)


def fft_amplitude(x: Tensor, profile: Tensor) -> Tensor:
    """Scale the amplitude spectrum of each channel by factors that vary linearly with the radial
    frequency between ``profile`` (3, K) values at K evenly spaced radii (from 0 to the highest);
    the phase is kept (the factors are real and positive)."""
    h, w = x.shape[-2:]
    K = profile.shape[-1]
    fy = torch.fft.fftfreq(h, device=x.device)[:, None]
    fx = torch.fft.rfftfreq(w, device=x.device)[None, :]
    radius = torch.sqrt(fy**2 + fx**2) / math.sqrt(0.5)  # in [0, 1]
    pos = radius * (K - 1)
    i0 = pos.floor().long().clamp(0, K - 2)
    frac = (pos - i0).to(x.dtype)
    factor = profile[:, i0] * (1 - frac) + profile[:, i0 + 1] * frac  # (3, h, w // 2 + 1)
    spectrum = torch.fft.rfft2(x.float()) * factor
    return torch.fft.irfft2(spectrum, s=(h, w)).to(x.dtype).clamp(0, 1)
