"""Configuration of the PatchWAM policy (``--policy.type=patchwam``).

``--policy.type=patchwam`` alone builds the paper's model: the FLUX.2 [klein] 4B transformer
initialised from its released weights, the frozen FLUX.2 autoencoder and frozen Qwen3-4B features.
``--policy.preset=cpu-small`` selects a small randomly initialised model (patch image codec, hashed
word features, a width-256 backbone) that trains on a 2-core CPU. Every field a preset sets
defaults to ``None`` ("take it from the preset"), so any other ``--policy.*`` flag overrides one
field on top of the preset.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields

import torch
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from ..core.precision import resolve_dtype
from ..presets import (
    ACTION_INTERFACES,
    ACTION_OBJECTIVES,
    ATTENTION_MODES,
    AUGMENTATIONS,
    BACKBONES,
    IMAGE_CODECS,
    NOISE_LEVEL_WEIGHTS,
    PREFIX_CONDITIONINGS,
    PRESETS,
    RANDOM_INIT,
    TEXT_ENCODERS,
    TORCH_DTYPES,
    WORDLLAMA_WIDTHS,
)


def default_camera_layout(camera_keys: list[str]) -> list[list[str]]:
    """The paper's layout: the first camera on top, the others side by side below it."""
    keys = list(camera_keys)
    return [keys] if len(keys) <= 1 else [keys[:1], keys[1:]]


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# What each numeric field must be: (test, the words for it). A field left ``None`` is not checked
# here (the preset fills it, or the choice that needs it says so).
POSITIVE_INT = (lambda v: _is_int(v) and v >= 1, "a whole number >= 1")
NON_NEGATIVE_INT = (lambda v: _is_int(v) and v >= 0, "a whole number >= 0")
POSITIVE = (lambda v: _is_number(v) and v > 0, "a finite number > 0")
NON_NEGATIVE = (lambda v: _is_number(v) and v >= 0, "a finite number >= 0")
NUMERIC_FIELDS = {
    "num_layers": NON_NEGATIVE_INT,
    "num_single_layers": NON_NEGATIVE_INT,
    "num_attention_heads": POSITIVE_INT,
    "attention_head_dim": (lambda v: _is_int(v) and v >= 4 and v % 4 == 0, "a positive multiple of 4"),
    "patch_size": POSITIVE_INT,
    "text_width": POSITIVE_INT,
    "n_obs_steps": (lambda v: v == 1, "1 (PatchWAM conditions on the current frame only)"),
    "chunk_size": POSITIVE_INT,
    "n_action_steps": POSITIVE_INT,
    "max_text_tokens": POSITIVE_INT,
    "action_scale": POSITIVE,
    "time_shift": POSITIVE,
    "loss_weight_future": NON_NEGATIVE,
    "loss_weight_action": NON_NEGATIVE,
    "future_scale": POSITIVE,
    "num_inference_steps": POSITIVE_INT,
    "window_stride": POSITIVE_INT,
    "optimizer_lr": POSITIVE,
    "optimizer_weight_decay": NON_NEGATIVE,
    "optimizer_grad_clip_norm": POSITIVE,
    "scheduler_warmup_steps": NON_NEGATIVE_INT,
    "scheduler_decay_steps": POSITIVE_INT,
    "scheduler_decay_lr": NON_NEGATIVE,
}


# Fields that take a Hub id or a local folder: a relative folder is made absolute when the config is
# built, so that a checkpoint names the folder it was trained with, wherever it is loaded from.
LOCAL_PATH_FIELDS = ("pretrained_backbone", "vae_path", "text_encoder_path")


# The fields that may differ between a checkpoint's config and the config it is loaded with
# (``lerobot-eval --policy.path=CKPT --policy.X=...``, ``lerobot-train --policy.path=CKPT ...``): inference
# choices, training choices for fine-tuning, where the frozen parts are loaded from, and LeRobot's
# bookkeeping (the features are checked on their own). Every other field defines the trained model (its
# tokens, sequence, attention, normalisation, architecture) and is refused when it is changed.
RUN_FIELDS = frozenset(
    {
        # inference
        "n_action_steps", "num_inference_steps", "time_shift", "compile_sampler", "dtype", "device",
        "rtc_config",
        # training
        "augmentation", "gradient_checkpointing", "window_stride", "loss_weight_future", "noise_level_weight",
        "loss_weight_action", "optimizer_lr", "optimizer_betas", "optimizer_weight_decay",
        "optimizer_grad_clip_norm", "scheduler_warmup_steps", "scheduler_decay_steps",
        "scheduler_decay_lr", "use_amp", "use_peft", "new_embodiment", "peft_base_dtype",
        # where the frozen parts come from (the weights come from the checkpoint)
        "pretrained_backbone", "pretrained_backbone_subfolder", "vae_path", "vae_subfolder",
        "text_encoder_path", "text_encoder_subfolder", "tokenizer_subfolder",
        # bookkeeping
        "input_features", "output_features", "push_to_hub", "repo_id", "private", "tags", "license",
        "pretrained_path", "pretrained_revision", "image_codec_fingerprint", "legacy_noisy_prefix",
    }
)  # fmt: skip


class ConfigError(Exception):
    """An invalid combination of ``--policy.*`` fields.

    Not a ``ValueError`` on purpose: draccus (LeRobot's command-line parser) replaces a
    ``ValueError`` raised while a config is built by "Couldn't instantiate class ...", hiding which
    field is wrong; other exceptions reach the user with their message.
    """


@PreTrainedConfig.register_subclass("patchwam")
@dataclass
class PatchWAMConfig(PreTrainedConfig):
    """PatchWAM: one FLUX.2 transformer jointly denoises a future frame and 16 Action-as-Patch tokens.

    Preset and architecture (``None`` = take the preset's value):
        preset: ``paper`` (default), ``cpu-small`` or ``tiny``.
        backbone: transformer architecture, one of ``presets.BACKBONES``.
        num_layers, num_single_layers, num_attention_heads, attention_head_dim: override one
            dimension of the backbone preset (random initialisation only).
        pretrained_backbone: a Hub id or local folder of FLUX.2 transformer weights, or ``random``.
        pretrained_backbone_subfolder: subfolder of ``pretrained_backbone`` with the transformer.
        image_codec: ``flux2_vae`` (frozen FLUX.2 autoencoder), ``patch`` (parameter-free) or
            ``pca`` (a PCA patch codec fitted to recorded frames by ``patchwam-fit-codec``).
        vae_path, vae_subfolder: where the frozen image codec is loaded from: the FLUX.2
            autoencoder (Hub id or folder, and its subfolder), or the folder / Hub id of a ``pca``
            codec (no subfolder). A checkpoint carries its ``pca`` codec in ``image_codec/`` and loads
            it from there; ``vae_path`` is then only a record of where it was fitted. A relative
            folder (here and in ``pretrained_backbone`` and ``text_encoder_path``) is made absolute
            when the config is built: it means the training run's folder wherever the checkpoint loads.
        image_codec_fingerprint: set by the policy when it is first built with a ``pca`` codec (a
            hash of the fitted codec); a checkpoint refuses a codec with another fingerprint.
        patch_size: pixel patch side of the ``patch`` codec; the token width is ``3 p^2``.
        image_size: (height, width) of the composed camera image the codec sees.
        camera_layout: rows of camera keys composed into one image; default: the first camera on
            top, the others side by side below it (the paper's layout).
        camera_row_heights: the height in pixels of each row of ``camera_layout``, summing to the
            ``image_size`` height; default ``None``: the rows share the height equally. The paper's
            RoboTwin image (288 x 256, head camera above two wrist cameras) is ``[192, 96]``: every
            4:3 camera keeps its aspect ratio (192 x 256 and 96 x 128). Each row height and each
            camera's width must be a multiple of the image codec's tile (16 for the FLUX.2
            autoencoder), so that no latent token straddles two cameras.
        text_encoder: ``qwen3`` (the paper's), ``hashed`` (the laptop presets': a fixed random
            vector per word) or ``wordllama`` (beyond the paper: WordLlama's pretrained sub-word
            embeddings, which ship inside the ``wordllama`` package, ``[text]`` extra).
        text_encoder_path, text_encoder_subfolder, tokenizer_subfolder, text_layers: the Qwen3
            model and the hidden layers whose states are concatenated.
        text_width: feature width of the ``hashed`` text encoder, or of the ``wordllama`` one
            (64, 128 or 256: its nested widths).
        dtype: compute dtype. The frozen encoders are stored in it; the trainable weights stay in
            float32 (master weights, so that small AdamW updates are not rounded away) and every
            forward pass and sampling call runs under autocast to this dtype. The paper preset's
            bfloat16 is thus bf16 mixed precision (as accelerate's ``--mixed_precision=bf16``);
            the paper does not say how its weights were kept. ``auto`` (beyond the paper) computes in
            bfloat16 where the device multiplies it natively (a GPU with bf16, a CPU with AMX) and
            in float32 elsewhere, where bf16 runs slower; the model logs which it chose
            (``core/precision.py``; ``benchmarks/RESULTS.md``, "bf16 on a CPU with AMX"). The saved
            config keeps ``auto``, so a checkpoint chooses again on each machine. The CPU presets
            keep float32, the dtype their published results were measured in (the demo's config
            sets ``auto``). Paper: bfloat16.

    Every numeric field is checked when the config is built (at parse time), naming its flag.

    Method (paper Section 3 and Appendix D):
        chunk_size: H, actions per chunk; the future frame is the observation H steps ahead.
        n_action_steps: actions executed from each predicted chunk before replanning.
        max_text_tokens: T, text slots (the state token is added after the valid ones).
        action_scale: alpha of the Action-as-Patch codec.
        interface: ``patch`` (the fixed Action-as-Patch codec) or ``learned_linear`` (the paper's
            control: trainable A -> D -> A maps initialised to the codec; the decoder learns from a
            reconstruction term ``MSE(D(E(a)), a)`` weighted like the action loss).
        attention: ``joint`` (PatchWAM) or ``isolated`` (the paper's isolated-attention control).
        prefix_conditioning: the noise level the prefix ``[text ; state ; x_ref]`` is modulated with.
            ``noisy`` (default, the paper's): FLUX.2 modulates every token with the current sigma,
            so every solver step runs all tokens. ``clean`` (beyond the paper; its Section 5.1
            proposes it untested): the prefix is modulated with sigma = 0 in training and inference
            and the future frame and actions with their sigma; with the paper's mask the prefix's
            keys and values no longer depend on the step, so inference runs the prefix once per chunk
            and each Euler step runs only the future-frame and action tokens against them.
        time_shift: s of the noise-level shift, in training and inference.
        loss_weight_future, loss_weight_action: lambda_x and lambda_u (>= 0, not both 0). Where the
            future frame lies past the episode end (LeRobot's ``observation.*_is_pad``) the future
            term is dropped; the paper does not say (its Eq. 10 assumes a real frame H steps ahead).
        noise_level_weight: ``paper`` (default, Eq. 11: w(sigma) peaks at 1/2 and vanishes at 0 and
            1) or ``uniform`` (beyond the paper, a control: w = 1, so the high noise levels the shift
            samples most, where a few-step solver takes its first steps, count in full).
        action_objective: ``flow`` (default, the paper's: the actions are denoised with the future
            frame at the shared sigma) or ``regression`` (beyond the paper, a control that separates
            the backbone from the flow objective): the action tokens always enter as pure noise
            (sigma = 1), their term is unweighted, and the network regresses the chunk's mean from
            the observation as ACT regresses its chunk; the future frame is still denoised as in the
            paper. It needs ``num_inference_steps=1``: the one Euler step from sigma = 1 reads that
            mean (a second step would feed the actions back partly denoised, which this training
            never shows the network).
        future_residual: denoise the future frame as its change from the current frame
            (``x0 = V(o+) - V(o)``, added back after sampling) instead of the frame itself. Off in
            the paper; at laptop scale it lets a small model predict frames that beat copying.
        future_scale: multiplies the future-frame target (the frame, or its change) before noise is
            added and divides the sample after, as diffusers' autoencoders' ``scaling_factor`` does:
            it brings a small-variance target (a frame's change has a standard deviation of about
            0.2 in [-1, 1] pixel units) to unit variance, the scale the noise schedule assumes.
        num_inference_steps: K Euler steps.

    Training (paper Appendix E):
        augmentation: online image augmentation in training (``PatchWAMPolicy.forward`` in train mode
            only; never at evaluation or in ``select_action``): ``None`` / ``"none"`` (default),
            ``"standard"`` (RoboTwin 2.0: half the samples; crop to 95-100% of each side, rotation up
            to 5 degrees, colour changes (brightness, contrast, saturation 0.8-1.2, hue 11 degrees,
            gamma 0.9-1.1), noise of standard deviation 0.01, or both; one draw for all views and
            both frames), ``"libero"`` (65% of samples, the wider ranges and exposure of the paper's
            LIBERO runs) or ``"clean_to_random"`` (80% of samples; strong colour randomisation,
            colour temperature, blur, noise, AdaIN and FFT-amplitude transforms; one draw per view,
            shared by both frames; no crops or rotations). Each camera is augmented at its cell size
            in the composed image. Where the paper is silent the choices are listed in
            ``core/augmentation.py``: colour/noise/both equally likely; noise independent per frame;
            AdaIN moves the channel statistics toward random numbers (target mean 0.2-0.8, std
            0.5-1.5 times the current, by a random fraction), not toward another image's; the FFT
            factors vary smoothly with the radial frequency; blur sigma 0.1-2 pixels.
        gradient_checkpointing: recompute the backbone's block activations in the backward pass
            (diffusers' ``enable_gradient_checkpointing``) to save memory at about a third more
            compute; the loss and gradients are unchanged. Off in the paper (which does not say).
        window_stride: train on one window start in N of each episode (the paper's matched
            comparison keeps 1 in 20; 1 keeps all). LeRobot's ``lerobot-train`` has no sampler
            stride, so a stride above 1 needs ``patchwam-train`` (``lerobot-train`` with a strided
            sampler) and is refused under plain ``lerobot-train``. Evaluation ignores it.
        compile_sampler: compile the backbone's blocks with ``torch.compile`` at the first sampling
            call (diffusers' regional compilation, ``compile_repeated_blocks``, fixed shapes), for
            faster chunks (beyond the paper; an inference option: ``lerobot-eval
            --policy.compile_sampler=true``; default off). The first call compiles (each batch size
            once more); what it gains is in ``benchmarks/RESULTS.md``, "Chunk latency". The blocks
            stay compiled: a policy that samples during training (an in-training evaluation) trains
            through them as well, with the same loss.
        rtc_config: real-time chunking (LeRobot's ``RTCConfig``; beyond the paper): each solver
            step's action velocity is guided toward the previous chunk's unexecuted actions
            (``core/realtime.py``). ``lerobot-rollout --inference.type=rtc`` sets it on the loaded
            policy from its ``--inference.rtc.*`` flags; None (default) samples as the paper does.
        new_embodiment: fine-tune a checkpoint (``lerobot-train --policy.path=CKPT``) on a dataset
            whose state or action size differs from the checkpoint's (beyond the paper): every
            weight whose shape still fits is loaded, and what depends on the sizes starts afresh
            (the state projection; a ``learned_linear`` codec; the dual control's action embedding
            and readout), with the processors and normalisation statistics built from the new
            dataset. The cameras and the composed ``image_size`` stay the checkpoint's.
            Default off: a size mismatch is refused. See ``docs/fine_tuning.md``.
        peft_base_dtype: under LeRobot's PEFT fine-tuning (``--peft.*``), hold the frozen FLUX.2
            transformer weights in this dtype (``bfloat16``; needs ``dtype=bfloat16``), while the
            adapters and the modules trained in full stay float32. Default ``None``: the frozen base
            stays float32. Beyond the paper (which fine-tunes in full).
        optimizer_lr: AdamW's peak learning rate (the paper gives none; the preset's is ours).
        scheduler_warmup_steps, scheduler_decay_steps, scheduler_decay_lr: LeRobot's cosine decay
            with linear warm-up: the rate rises over the warm-up, falls to ``scheduler_decay_lr`` at
            update ``scheduler_decay_steps``, and stays there. Where ``--steps`` is shorter, LeRobot
            scales both to ``--steps``; where it is longer, every update past the decay runs at the
            floor (1e-6), so a run longer than the preset's decay (``cpu-small``: 2,000) should set
            ``--policy.scheduler_decay_steps`` to its length.
    """

    preset: str = "paper"

    backbone: str | None = None
    num_layers: int | None = None
    num_single_layers: int | None = None
    num_attention_heads: int | None = None
    attention_head_dim: int | None = None
    pretrained_backbone: str | None = None
    pretrained_backbone_subfolder: str = "transformer"

    image_codec: str | None = None
    vae_path: str | None = None
    vae_subfolder: str = "vae"
    image_codec_fingerprint: str | None = None
    patch_size: int | None = None
    image_size: tuple[int, int] | None = None
    camera_layout: list[list[str]] | None = None
    camera_row_heights: list[int] | None = None

    text_encoder: str | None = None
    text_encoder_path: str | None = None
    text_encoder_subfolder: str = "text_encoder"
    tokenizer_subfolder: str = "tokenizer"
    text_layers: tuple[int, ...] = (9, 18, 27)
    text_width: int | None = None

    dtype: str | None = None

    n_obs_steps: int = 1
    chunk_size: int = 16
    n_action_steps: int = 16
    max_text_tokens: int | None = None
    action_scale: float = 1.0
    interface: str = "patch"
    attention: str = "joint"
    prefix_conditioning: str = "noisy"
    time_shift: float = 5.0
    loss_weight_future: float = 0.5
    loss_weight_action: float = 1.0
    noise_level_weight: str = "paper"
    action_objective: str = "flow"
    future_residual: bool = False
    future_scale: float = 1.0
    num_inference_steps: int | None = None

    augmentation: str | None = None
    gradient_checkpointing: bool = False
    window_stride: int = 1
    compile_sampler: bool = False
    rtc_config: RTCConfig | None = None
    new_embodiment: bool = False
    peft_base_dtype: str | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # Optimizer and scheduler presets (AdamW, cosine decay with warm-up, gradient clip 1.0).
    optimizer_lr: float | None = None
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_weight_decay: float = 1e-2
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int | None = None
    scheduler_decay_steps: int | None = None
    scheduler_decay_lr: float = 1e-6

    def __post_init__(self):
        super().__post_init__()
        if self.preset not in PRESETS:
            raise ConfigError(f"Unknown preset {self.preset!r}; choose one of {sorted(PRESETS)}.")
        own_fields = {f.name for f in fields(self)}
        for name, value in PRESETS[self.preset].items():
            if name in own_fields and getattr(self, name) is None:
                setattr(self, name, value)
        self.image_size = tuple(self.image_size)
        self.text_layers = tuple(self.text_layers)
        for name in LOCAL_PATH_FIELDS:  # a relative folder means the training run's, wherever it loads
            value = getattr(self, name)
            if value and not os.path.isabs(value) and os.path.isdir(value):
                setattr(self, name, os.path.abspath(value))
        if self.augmentation in ("none", ""):
            self.augmentation = None
        self._check_numbers()
        self._check_choices()

    def _check_choices(self) -> None:
        choices = {
            "backbone": (self.backbone, tuple(BACKBONES)),
            "image_codec": (self.image_codec, IMAGE_CODECS),
            "text_encoder": (self.text_encoder, TEXT_ENCODERS),
            "attention": (self.attention, ATTENTION_MODES),
            "prefix_conditioning": (self.prefix_conditioning, PREFIX_CONDITIONINGS),
            "interface": (self.interface, ACTION_INTERFACES),
            "noise_level_weight": (self.noise_level_weight, NOISE_LEVEL_WEIGHTS),
            "action_objective": (self.action_objective, ACTION_OBJECTIVES),
            "dtype": (self.dtype, (*TORCH_DTYPES, "auto")),
        }
        for name, (value, allowed) in choices.items():
            if value not in allowed:
                raise ConfigError(f"`{name}` must be one of {list(allowed)}, got {value!r}.")
        if self.image_codec == "patch" and not self.patch_size:
            raise ConfigError(
                "The `patch` image codec needs `patch_size` (for example `--policy.patch_size=8`)."
            )
        if self.image_codec == "pca" and not self.vae_path:
            raise ConfigError(
                "The `pca` image codec is loaded from `vae_path`: fit one to your frames with "
                "`patchwam-fit-codec --dataset-root DATA --output DIR` and pass `--policy.vae_path=DIR`."
            )
        if self.text_encoder == "hashed" and not self.text_width:
            raise ConfigError(
                "The `hashed` text encoder needs `text_width` (for example `--policy.text_width=256`)."
            )
        if self.text_encoder == "wordllama" and self.text_width not in WORDLLAMA_WIDTHS:
            raise ConfigError(
                f"The `wordllama` text encoder is 256 wide and can be cut to {list(WORDLLAMA_WIDTHS)}; "
                f"got `text_width`={self.text_width} (for example `--policy.text_width=256`)."
            )
        if (
            self.peft_base_dtype is not None
            and not self.peft_base_dtype == self.compute_dtype_name == "bfloat16"
        ):
            raise ConfigError(
                f"`peft_base_dtype` holds the frozen base of a PEFT fine-tune in bfloat16, got "
                f"`peft_base_dtype`={self.peft_base_dtype!r} with `dtype`={self.dtype!r}: the frozen weights "
                "are then multiplied under bf16 autocast, so set `--policy.peft_base_dtype=bfloat16 "
                "--policy.dtype=bfloat16`, or leave `peft_base_dtype` unset (a float32 base)."
            )
        if self.action_objective == "regression" and self.num_inference_steps != 1:
            raise ConfigError(
                f"`action_objective=regression` reads the chunk from one step at sigma = 1, got "
                f"`num_inference_steps`={self.num_inference_steps}: add `--policy.num_inference_steps=1`."
            )
        if self.n_action_steps > self.chunk_size:
            raise ConfigError(
                f"`n_action_steps` ({self.n_action_steps}) must lie in [1, chunk_size={self.chunk_size}]."
            )
        if self.augmentation is not None and self.augmentation not in AUGMENTATIONS:
            raise ConfigError(
                f"Unknown `augmentation` recipe {self.augmentation!r}; choose one of "
                f"{list(AUGMENTATIONS)}, or 'none' to train without image augmentation."
            )
        if self.camera_row_heights is not None:
            heights = list(self.camera_row_heights)
            if not heights or any(int(h) != h or h < 1 for h in heights):
                raise ConfigError(
                    f"`camera_row_heights` must be positive pixel counts, one per camera row, got {heights}."
                )
            if sum(heights) != self.image_size[0]:
                raise ConfigError(
                    f"`camera_row_heights` {heights} sum to {sum(heights)}, but the composed image is "
                    f"{self.image_size[0]} pixels high (`image_size` {tuple(self.image_size)}): give row "
                    "heights that sum to the image height, or change `image_size`."
                )

    def _check_fields(self, rules: dict) -> None:
        """Each field named in ``rules`` against its rule, with the flag that sets it."""
        for name, (ok, words) in rules.items():
            value = getattr(self, name)
            if value is not None and not ok(value):
                raise ConfigError(f"`--policy.{name}` must be {words}, got {value!r}.")

    def _check_numbers(self) -> None:
        """Every numeric field, at parse time (before any dataset or model is loaded)."""
        self._check_fields(NUMERIC_FIELDS)
        if self.loss_weight_future == 0 and self.loss_weight_action == 0:
            raise ConfigError(
                "`--policy.loss_weight_future` and `--policy.loss_weight_action` are both 0: nothing would be "
                "trained. Set at least one above 0 (the paper: 0.5 and 1.0)."
            )
        size = self.image_size
        if len(size) != 2 or not all(_is_int(v) and v >= 1 for v in size):
            raise ConfigError(
                f"`--policy.image_size` must be two whole numbers >= 1 (height, width), got {size}."
            )
        if not self.text_layers or not all(_is_int(v) and v >= 0 for v in self.text_layers):
            raise ConfigError(
                f"`--policy.text_layers` must be one or more hidden-layer indices >= 0, got {self.text_layers}."
            )
        betas = self.optimizer_betas
        if len(betas) != 2 or not all(_is_number(b) and 0 <= b < 1 for b in betas):
            raise ConfigError(f"`--policy.optimizer_betas` must be two numbers in [0, 1), got {betas}.")

    # ---- derived quantities ------------------------------------------------------------------
    @property
    def uses_pretrained_backbone(self) -> bool:
        return self.pretrained_backbone not in (None, "", RANDOM_INIT)

    @property
    def backbone_overrides(self) -> dict[str, int | None]:
        return {
            "num_layers": self.num_layers,
            "num_single_layers": self.num_single_layers,
            "num_attention_heads": self.num_attention_heads,
            "attention_head_dim": self.attention_head_dim,
        }

    @property
    def camera_keys(self) -> list[str]:
        return list(self.image_features)

    @property
    def resolved_camera_layout(self) -> list[list[str]]:
        return self.camera_layout or default_camera_layout(self.camera_keys)

    # ---- LeRobot interface -------------------------------------------------------------------
    def validate_features(self) -> None:
        """Checks that need only the config; the policy checks the image size against its codec."""
        if not self.image_features:
            raise ValueError(
                "PatchWAM needs at least one camera (a VISUAL feature such as `observation.images.top`) "
                f"in its input features, got {sorted(self.input_features or {})}. LeRobot makes every image "
                "or video feature of a dataset a camera, whatever its name, so this dataset has none: "
                "train on a dataset recorded with a camera (for example `patchwam-record --task "
                "drawer-open-v3 --root DIR`, or `lerobot-record` with `--robot.cameras`)."
            )
        if self.robot_state_feature is None:
            raise ValueError(
                f"PatchWAM needs the robot state `{OBS_STATE}` for its state token, got input features "
                f"{sorted(self.input_features or {})}."
            )
        if self.action_feature is None:
            raise ValueError(
                f"PatchWAM needs an `{ACTION}` output feature, got {sorted(self.output_features or {})}."
            )
        layout = self.resolved_camera_layout
        unknown = sorted({k for row in layout for k in row} - set(self.camera_keys))
        if unknown:
            raise ValueError(
                f"`camera_layout` names cameras {unknown} that are not among the dataset's cameras "
                f"{self.camera_keys}: name those cameras in `--policy.camera_layout`, or map the "
                "dataset's keys to these names with `--rename_map`."
            )
        if self.camera_row_heights is not None and len(self.camera_row_heights) != len(layout):
            raise ValueError(
                f"`camera_row_heights` {list(self.camera_row_heights)} gives {len(self.camera_row_heights)} "
                f"heights, but the camera layout {layout} has {len(layout)} rows: give one height per row."
            )

    @property
    def observation_delta_indices(self) -> list[int]:
        # Every observation key is loaded at t and t + H: state and current frame at index 0,
        # the future frame o+ = o_{t+H} at index 1.
        return [0, self.chunk_size]

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None

    @property
    def compute_dtype_name(self) -> str:
        """``dtype`` with ``auto`` resolved for ``device`` (``core/precision.py``)."""
        return resolve_dtype(self.dtype, self.device)[0]

    @property
    def compute_dtype(self) -> torch.dtype:
        return TORCH_DTYPES[self.compute_dtype_name]

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
        )
