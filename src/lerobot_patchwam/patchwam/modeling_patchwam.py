"""PatchWAM as a LeRobot policy.

:class:`PatchWAMModel` holds the method (paper Section 3): the prefix ``c = [h_l ; h_s ; x_ref]``,
one FLUX.2 transformer that predicts the velocities of the future-frame tokens and the
Action-as-Patch tokens together, the flow-matching loss and the Euler solver.
:class:`PatchWAMPolicy` is the thin LeRobot adapter around it: it turns a batch into tokens with
the frozen encoders and turns action tokens back into a chunk of normalised actions.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
from collections import deque
from pathlib import Path

import torch
import torch.nn.functional as F
from diffusers import Flux2Transformer2DModel
from lerobot.configs import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.device_utils import resolve_safetensors_device
from torch import Tensor, nn

from ..checkpoint.contents import (
    CODEC_FOLDER,
    bundled_codec,
    check_model_fields,
    load_weights_strictly,
    save_codec,
)
from ..checkpoint.embodiment import SIZE_DEPENDENT, finish_new_embodiment, resolve_embodiment
from ..checkpoint.hub import check_push, failed_push
from ..checkpoint.model_card import model_card, training_command
from ..core.action_patch import ActionPatchCodec, LearnedLinearCodec, replication_factor
from ..core.attention import PrefixRecorder
from ..core.augmentation import RECIPES, augment_cameras
from ..core.backbone import PatchWAMBackbone, backbone_config, load_flux2_transformer
from ..core.cameras import check_camera_layout, compose_cameras, resize_to_cells
from ..core.flow import NoiseLevelWeight, add_noise, euler_solve, sample_sigma, token_mse
from ..core.image_codecs import CHECKPOINT_COPY_HINT, PCAPatchCodec, build_image_codec
from ..core.layout import SequenceLayout
from ..core.missing_actions import missing_actions
from ..core.precision import resolve_dtype
from ..core.realtime import ChunkGuidance, leftover_actions
from ..core.text_encoders import TextFeatureCache, build_text_encoder
from ..presets import TORCH_DTYPES
from ..training.adapters import check_peft_config, default_peft_targets, hold_frozen_base
from ..training.checks import (
    check_finite_loss,
    check_finite_weights,
    check_output_dir,
    check_training_data,
    training_argv,
    training_output_dir,
)
from ..training.distributed import reduce_gradients_in_fp32, step_generator
from ..training.windows import active_window_stride
from .configuration_patchwam import ConfigError, PatchWAMConfig

# Set while a saved policy is being loaded: its transformer weights come from model.safetensors,
# so the pretrained FLUX.2 weights are not fetched again.
_LOADING_CHECKPOINT = contextvars.ContextVar("patchwam_loading_checkpoint", default=False)
# Set while a saved policy is being loaded: the folder of the `pca` codec saved with it, if any.
_CHECKPOINT_CODEC = contextvars.ContextVar("patchwam_checkpoint_codec", default=None)
# Set while a checkpoint is loaded onto a new embodiment: the key prefixes that may change shape.
_REINITIALISE = contextvars.ContextVar("patchwam_reinitialise", default=())


def _hub_kwargs(kwargs: dict) -> dict:
    """The download options of ``from_pretrained`` that ``PreTrainedConfig.from_pretrained`` takes."""
    keys = (
        "force_download",
        "resume_download",
        "proxies",
        "token",
        "cache_dir",
        "local_files_only",
        "revision",
    )
    return {k: kwargs[k] for k in keys if k in kwargs}


def full_precision(t: Tensor):
    """Autocast off on ``t``'s device: codecs, noise and targets stay float32 under bf16 autocast."""
    return torch.autocast(t.device.type, enabled=False)


# ---------------------------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------------------------
def build_transformer(config: PatchWAMConfig, token_dim: int, text_dim: int) -> Flux2Transformer2DModel:
    """The backbone: pretrained weights when configured (and not loading a checkpoint), else random.

    Its weights are kept in float32 whatever ``config.dtype`` is: they are the master weights the
    optimizer updates (an AdamW step below bf16's resolution would otherwise be rounded away), and
    the policy computes in ``config.dtype`` under autocast."""
    if config.uses_pretrained_backbone and not _LOADING_CHECKPOINT.get():
        transformer = load_flux2_transformer(
            config.pretrained_backbone, config.pretrained_backbone_subfolder, torch.float32
        )
    else:
        cfg = backbone_config(config.backbone, token_dim, text_dim, **config.backbone_overrides)
        transformer = Flux2Transformer2DModel(**cfg)
    if transformer.config.in_channels != token_dim:
        raise ValueError(
            f"The backbone takes tokens of width {transformer.config.in_channels}, but the image codec "
            f"makes tokens of width {token_dim}. Use the matching codec (the FLUX.2 autoencoder for "
            "pretrained FLUX.2 weights) or `--policy.pretrained_backbone=random`."
        )
    if transformer.config.joint_attention_dim != text_dim:
        raise ValueError(
            f"The text encoder gives features of width {text_dim}, but the backbone expects "
            f"joint_attention_dim={transformer.config.joint_attention_dim}. Use the text encoder the "
            "backbone was trained with (Qwen3-4B layers 9, 18, 27 for FLUX.2 [klein] 4B), or a random "
            "backbone whose width follows the text encoder."
        )
    if config.gradient_checkpointing:
        transformer.enable_gradient_checkpointing()
    return transformer


# ---------------------------------------------------------------------------------------------
# The method
# ---------------------------------------------------------------------------------------------
class PatchWAMModel(nn.Module):
    """Prefix, joint velocity, flow-matching loss and Euler sampling (paper Eq. 3-12).

    The action path (how actions become tokens, how their velocity is predicted, how noise levels
    are drawn) is the part the dual-expert control replaces; everything else is shared.
    """

    def __init__(
        self,
        config: PatchWAMConfig,
        transformer: Flux2Transformer2DModel,
        layout: SequenceLayout,
        state_dim: int,
        action_dim: int,
    ):
        super().__init__()
        self.config = config
        self.layout = layout
        self.backbone = PatchWAMBackbone(transformer, layout)
        self.state_proj = nn.Linear(state_dim, self.backbone.text_dim)  # h_s = W_s s
        self.loss_weight = (
            NoiseLevelWeight(config.time_shift) if config.noise_level_weight == "paper" else torch.ones_like
        )
        self._build_action_path(config, action_dim)

    # ---- the action path (Action-as-Patch) ---------------------------------------------------
    def _build_action_path(self, config: PatchWAMConfig, action_dim: int) -> None:
        codec_cls = LearnedLinearCodec if config.interface == "learned_linear" else ActionPatchCodec
        self.codec = codec_cls(action_dim, self.backbone.token_dim, config.action_scale)

    def action_noise_shape(self, batch_size: int) -> tuple[int, ...]:
        return (batch_size, self.layout.horizon, self.backbone.token_dim)

    def encode_actions(self, actions: Tensor) -> Tensor:
        return self.codec.encode(actions)  # u0 = E(a)

    def decode_actions(self, u: Tensor) -> Tensor:
        return self.codec.decode(u)  # D_E(u)

    def noise_levels(self, batch_size: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """One sigma per sample, shared by the future frame and the actions (Eq. 8)."""
        sigma = sample_sigma(batch_size, self.config.time_shift, generator.device, generator)
        return sigma, sigma

    def velocity(
        self,
        text_block: Tensor,
        mask: Tensor,
        x_ref: Tensor,
        x: Tensor,
        u: Tensor,
        sigma_x: Tensor,
        sigma_u: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """``(v_x, v_u) = v_theta(x_sigma, u_sigma, sigma; c)`` (Eq. 3): one pass, one noise level."""
        stream = torch.cat([x_ref, x, u], dim=1)
        out = self.backbone(text_block, stream, sigma_x, mask, clean_prefix=self.clean_prefix).float()
        n = self.layout.num_frame_tokens
        return out[:, n : 2 * n], out[:, 2 * n :]

    @property
    def clean_prefix(self) -> bool:
        """``prefix_conditioning == "clean"``: the prefix is modulated with sigma = 0 (beyond the paper)."""
        return self.config.prefix_conditioning == "clean"

    def cache_prefix(self, text_block: Tensor, mask: Tensor, x_ref: Tensor) -> PrefixRecorder:
        """The backbone once on the prefix ``c`` at noise level 0, recording its keys and values per block."""
        P = self.layout.x_ref.stop
        return self.backbone.record_prefix(text_block, x_ref, mask[:, :, :P, :P])

    def cached_velocity(self, prefix: PrefixRecorder, mask: Tensor, x: Tensor, u: Tensor, sigma: Tensor):
        """:meth:`velocity` of the ``clean`` mode from the noisy tokens alone, against a recorded prefix."""
        rows = mask[:, :, self.layout.x_ref.stop :, :]
        out = self.backbone.forward_cached(prefix, torch.cat([x, u], dim=1), sigma, rows).float()
        n = self.layout.num_frame_tokens
        return out[:, :n], out[:, n:]

    # ---- shared ------------------------------------------------------------------------------
    def text_block(self, text_features: Tensor, text_lengths: Tensor, state: Tensor) -> Tensor:
        """``[h_l ; h_s]`` in T + 1 slots: the state token directly after the valid text tokens."""
        slot = self.layout.state_slot_onehot(text_lengths).to(text_features.dtype)  # (B, T + 1)
        padded = F.pad(text_features, (0, 0, 0, 1))
        h_s = self.state_proj(state.to(self.state_proj.weight.dtype)).to(padded.dtype)
        return padded * (1 - slot[..., None]) + slot[..., None] * h_s[:, None, :]

    def loss(
        self,
        text_block: Tensor,
        mask: Tensor,
        x_ref: Tensor,
        x0: Tensor,
        actions: Tensor,
        action_is_pad: Tensor,
        future_is_pad: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Eq. 10: ``E[w(sigma)(lambda_x MSE(v_x, eps_x - x0) + lambda_u MSE_valid(v_u, eps_u - u0))]``.

        ``future_is_pad`` (B,) marks windows whose future frame lies past the episode end (LeRobot
        repeats the last frame there): their future-frame term is dropped, as padded actions are.
        A window whose actions are all padding is action-free video (its first action, the current
        step's, is never padding otherwise; :mod:`lerobot_patchwam.core.missing_actions`): its action
        tokens enter as pure noise (noise level 1), so the future frame is learned from the
        observation alone and nothing from the placeholder actions (beyond the paper, which trains on
        labelled data only). The logged ``loss_u`` averages over the windows that have actions.
        The tokens, the noise and the regression targets are float32 whatever the autocast (Eq. 8,
        10); only the network runs in the compute dtype. ``generator`` draws sigma and the noise
        (the policy passes one that differs between processes). Returns the loss and its terms as
        0-d tensors.
        """
        generator = generator or step_generator(x0.device)
        with full_precision(x0):
            u0 = self.encode_actions(actions.float()).float()
        x0 = self.future_target(x0.float(), x_ref.float())
        sigma_x, sigma_u = self.noise_levels(x0.shape[0], generator)
        has_actions = ~action_is_pad.all(dim=1)
        regression = self.config.action_objective == "regression"
        if regression:  # the control: the actions always from pure noise, regressed whole
            sigma_u = torch.ones_like(sigma_u)
        sigma_u = torch.where(has_actions, sigma_u, torch.ones_like(sigma_u))
        eps_x, eps_u = (torch.randn(t.shape, device=t.device, generator=generator) for t in (x0, u0))
        v_x, v_u = self.velocity(
            text_block,
            mask,
            x_ref,
            add_noise(x0, eps_x, sigma_x),
            add_noise(u0, eps_u, sigma_u),
            sigma_x,
            sigma_u,
        )
        loss_x = token_mse(v_x, eps_x - x0)
        has_future = torch.ones_like(loss_x, dtype=torch.bool) if future_is_pad is None else ~future_is_pad
        loss_x = torch.where(has_future, loss_x, torch.zeros_like(loss_x))
        loss_u = token_mse(v_u, eps_u - u0, valid=~action_is_pad)
        c, w = self.config, self.loss_weight
        w_u = torch.ones_like(sigma_u) if regression else w(sigma_u)
        loss = (c.loss_weight_future * w(sigma_x) * loss_x + c.loss_weight_action * w_u * loss_u).mean()
        terms = {
            "loss_x": loss_x.sum() / has_future.sum().clamp(min=1),  # over real future frames
            "loss_u": loss_u.sum() / has_actions.sum().clamp(min=1),  # over windows with actions
        }
        if c.interface == "learned_linear":  # (the config, not the codec's class: PEFT may wrap it)
            # The flow loss lives in token space and never reaches a learned decoder; the paper does
            # not say how its decoder is trained, so it regresses D(E(a)) onto a (zero at init).
            with full_precision(u0):
                decoded = self.codec.decode(u0)
            loss_recon = token_mse(decoded, actions, valid=~action_is_pad).sum() / has_actions.sum().clamp(
                min=1
            )
            loss = loss + c.loss_weight_action * loss_recon
            terms["loss_recon"] = loss_recon
        return loss, terms

    def _initial_noise(
        self, x_ref: Tensor, noise: Tensor | None, shapes: list[tuple[int, ...]]
    ) -> list[Tensor]:
        total = (shapes[0][0], sum(s[1] for s in shapes), shapes[0][2])
        if noise is None:
            noise = torch.randn(total, device=x_ref.device)
        elif tuple(noise.shape) != total:
            raise ValueError(f"`noise` must have shape {total}, got {tuple(noise.shape)}.")
        return list(noise.float().split([s[1] for s in shapes], dim=1))

    @torch.no_grad()
    def sample(
        self,
        text_block: Tensor,
        mask: Tensor,
        x_ref: Tensor,
        num_steps: int,
        noise: Tensor | None = None,
        guidance: ChunkGuidance | None = None,
    ) -> tuple[Tensor, Tensor | None]:
        """Denoise ``[x_1 ; u_1] ~ N(0, I)`` jointly with K Euler steps; returns (actions, future tokens).

        ``guidance`` (real-time chunking, ``core/realtime.py``) steers each step's action velocity
        toward the previous chunk's leftover, given in token space."""
        x, u = self._initial_noise(
            x_ref, noise, [tuple(x_ref.shape), self.action_noise_shape(x_ref.shape[0])]
        )
        if self.clean_prefix:  # the prefix once; each step runs the future frame and the actions alone
            prefix = self.cache_prefix(text_block, mask, x_ref)
            velocity = lambda z, sigma: self.cached_velocity(prefix, mask, z[0], z[1], sigma)  # noqa: E731
        else:  # the paper's: all tokens at every step, the prefix modulated with the current sigma
            velocity = lambda z, sigma: self.velocity(text_block, mask, x_ref, z[0], z[1], sigma, sigma)  # noqa: E731
        if guidance is not None:
            velocity = guidance.guide(velocity)
        x, u = euler_solve(velocity, [x, u], num_steps, self.config.time_shift)
        with full_precision(u):
            actions = self.decode_actions(u.float())
        return actions, self.future_tokens(x, x_ref)

    def future_target(self, x0: Tensor, x_ref: Tensor) -> Tensor:
        """What is denoised for the future frame: its tokens, or their change (``future_residual``), scaled."""
        return (x0 - x_ref if self.config.future_residual else x0) * self.config.future_scale

    def future_tokens(self, x: Tensor, x_ref: Tensor) -> Tensor:
        """The inverse of :meth:`future_target`: future-frame tokens from a denoised sample."""
        x = x / self.config.future_scale
        return x + x_ref if self.config.future_residual else x


# ---------------------------------------------------------------------------------------------
# The LeRobot policy
# ---------------------------------------------------------------------------------------------
class PatchWAMPolicy(PreTrainedPolicy):
    """PatchWAM (``--policy.type=patchwam``)."""

    config_class = PatchWAMConfig
    name = "patchwam"
    model_class = PatchWAMModel

    def __init__(self, config: PatchWAMConfig, dataset_meta=None, **kwargs):
        super().__init__(config)
        if type(config) is not self.config_class:
            raise TypeError(
                f"{type(self).__name__} needs a `{self.name}` config, but this one is "
                f"`{config.type}`: load the checkpoint with the policy of its own type "
                f"(`--policy.type={config.type}`, or `{config.type}`'s policy class), which "
                "`--policy.path` picks by itself."
            )
        config.validate_features()
        if config.dtype == "auto":
            dtype, why = resolve_dtype(config.dtype, config.device)
            logging.info("%s computes in %s (%s).", type(self).__name__, dtype, why)
        training = dataset_meta is not None or not _LOADING_CHECKPOINT.get()  # not lerobot-eval
        if training and config.window_stride > 1 and active_window_stride() != config.window_stride:
            raise ConfigError(
                f"`--policy.window_stride={config.window_stride}` keeps one window start in "
                f"{config.window_stride}, which lerobot-train's sampler cannot do: train with `patchwam-train` "
                "(the same flags, `--resume` and `--policy.path` included; lerobot-train with a strided "
                "sampler), or set `--policy.window_stride=1`."
            )
        if dataset_meta is not None:  # lerobot-train builds the policy from its dataset's metadata
            check_training_data(dataset_meta, config)
            if (argv := training_argv()) is not None:
                check_output_dir(training_output_dir(argv[1:]))
            check_push(config)
            reduce_gradients_in_fp32()
        self._dataset_meta = dataset_meta  # for the model card
        action_dim = config.action_feature.shape[0]
        image_codec = build_image_codec(config, _CHECKPOINT_CODEC.get())
        if isinstance(image_codec, PCAPatchCodec) and not config.image_codec_fingerprint:
            config.image_codec_fingerprint = image_codec.fingerprint()
        check_camera_layout(
            config.resolved_camera_layout,
            config.image_size,
            image_codec.downsample,
            config.camera_row_heights,
        )
        replication_factor(action_dim, image_codec.token_dim)  # an action step fits in one token
        text_encoder = build_text_encoder(config)
        # Frozen encoders live outside the module tree: not trained, not in model.safetensors.
        # `_apply` moves them with the policy.
        self._frozen = {"image_codec": image_codec, "text_encoder": text_encoder}
        self.text_features = TextFeatureCache(text_encoder, config.max_text_tokens)
        if dataset_meta is not None:
            self.text_features.check_instructions(list(dataset_meta.tasks.index))
        H, W = config.image_size
        d = image_codec.downsample
        layout = SequenceLayout(config.max_text_tokens, (H // d, W // d), config.chunk_size, config.attention)
        transformer = build_transformer(config, image_codec.token_dim, text_encoder.width)
        self.model = self.model_class(
            config, transformer, layout, config.robot_state_feature.shape[0], action_dim
        )
        self._blocks_compiled = False
        self._warned_no_pad_flags = False
        self.init_rtc_processor()
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: PatchWAMConfig | None = None, **kwargs):
        saved = PreTrainedConfig.from_pretrained(pretrained_name_or_path, **_hub_kwargs(kwargs))
        source, changes = str(pretrained_name_or_path), {}
        if config is not None:  # lerobot-eval's env features, or lerobot-train's dataset features
            changes = resolve_embodiment(saved, config, kwargs.get("dataset_meta"), source)
            check_model_fields(saved, config, source)
        codec = None
        if (config or saved).image_codec == "pca":
            codec = bundled_codec(pretrained_name_or_path, **kwargs)
            if codec is None and saved.image_codec_fingerprint:  # saved with one, since they are bundled
                raise FileNotFoundError(
                    f"The checkpoint {pretrained_name_or_path} has no complete `{CODEC_FOLDER}/` folder "
                    f"(`config.json` and `diffusion_pytorch_model.safetensors`), the frame codec it was "
                    f"trained with (fingerprint {saved.image_codec_fingerprint}). {CHECKPOINT_COPY_HINT}"
                )
        reinitialise = tuple(SIZE_DEPENDENT) if changes else ()
        tokens = _LOADING_CHECKPOINT.set(True), _CHECKPOINT_CODEC.set(codec), _REINITIALISE.set(reinitialise)
        try:
            policy = super().from_pretrained(pretrained_name_or_path, config=config or saved, **kwargs)
        finally:
            for var, token in zip((_LOADING_CHECKPOINT, _CHECKPOINT_CODEC, _REINITIALISE), tokens):
                var.reset(token)
        policy._base_checkpoint, policy._embodiment_changes = source, changes
        if changes:
            finish_new_embodiment(policy, changes, policy._reinitialised, source)
        return policy

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        # Always strict (LeRobot's default is not): the frozen encoders are outside the state dict,
        # so a key that is missing or unexpected means config and weights are of different models;
        # only a new embodiment's size-dependent weights may differ in shape (they start afresh).
        device, reinitialise = resolve_safetensors_device(map_location), _REINITIALISE.get()
        model._reinitialised = load_weights_strictly(model, model_file, device, model.name, reinitialise)
        return model

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        check_finite_weights(self.state_dict() if state_dict is None else state_dict, save_directory)
        super()._save_pretrained(save_directory, state_dict=state_dict)
        if isinstance(self.image_codec, PCAPatchCodec):
            save_codec(self.image_codec, save_directory)
        card = model_card(self.config, self._dataset_meta, command=training_command())
        card.save(str(save_directory / "README.md"))

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """The card LeRobot pushes: its own, with the plugin's install line and the training command."""
        card = model_card(self.config, dataset_meta or self._dataset_meta, cfg, training_command())
        card.validate()  # as LeRobot's does (a request to the Hub)
        return card

    def push_model_to_hub(self, cfg, *args, **kwargs):
        try:
            return super().push_model_to_hub(cfg, *args, **kwargs)
        except Exception as err:
            raise failed_push(err, self, cfg) from err

    def _apply(self, fn, recurse=True):
        super()._apply(fn, recurse)
        for module in self._frozen.values():
            module._apply(fn, recurse)
        return self

    @property
    def image_codec(self) -> nn.Module:
        return self._frozen["image_codec"]

    @property
    def layout(self) -> SequenceLayout:
        return self.model.layout

    # ---- batch -> tokens ---------------------------------------------------------------------
    def _compose(self, batch: dict, index: int | None) -> Tensor:
        """The composed camera image at window index ``index`` (None: the batch has no time axis)."""
        images = {k: batch[k] if index is None else batch[k][:, index] for k in self.config.camera_keys}
        c = self.config
        return compose_cameras(images, c.resolved_camera_layout, c.image_size, c.camera_row_heights)

    def _augment(self, batch: dict, generator: torch.Generator) -> dict:
        """The batch with its camera windows augmented (paper Appendix E; ``core/augmentation.py``):
        each camera resized to its cell, both frames transformed alike."""
        c = self.config
        cells = resize_to_cells(
            {k: batch[k] for k in c.camera_keys}, c.resolved_camera_layout, c.image_size, c.camera_row_heights
        )
        return {**batch, **augment_cameras(cells, RECIPES[c.augmentation], generator)}

    def _encode_frame(self, images: Tensor) -> Tensor:
        """Frame tokens in float32 (the targets and ``x_ref``), whatever the autocast."""
        with torch.no_grad(), full_precision(images):
            return self.image_codec.encode(images).float()

    def _has_time_axis(self, batch: dict) -> bool:
        return batch[self.config.camera_keys[0]].ndim == 5

    def _prefix(self, batch: dict) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``c``: the text block with the state token, the attention mask and ``x_ref``, and the
        composed current image ``x_ref`` encodes."""
        timed = self._has_time_axis(batch)
        state = batch[OBS_STATE][:, 0] if timed else batch[OBS_STATE]
        B, device = state.shape[0], state.device
        tasks = batch.get("task")
        tasks = [tasks] * B if isinstance(tasks, str) else list(tasks) if tasks is not None else [""] * B
        if len(tasks) != B:
            raise ValueError(f"The batch has {B} samples but {len(tasks)} task strings.")
        feats, lengths = self.text_features(tasks, device)
        text_block = self.model.text_block(feats, lengths, state)
        mask = self.layout.attention_mask(lengths)
        current = self._compose(batch, 0 if timed else None)
        return text_block, mask, self._encode_frame(current), current

    # ---- LeRobot's PEFT fine-tuning (training/adapters.py) ------------------------------------
    _base_checkpoint: str | None = None  # the checkpoint the weights were loaded from
    _embodiment_changes: dict | None = None  # the sizes that differ from it (--policy.new_embodiment)
    _reinitialised: tuple[str, ...] | list[str] = ()  # the weights that did not come from it
    _base_held = False  # peft_base_dtype applied

    def _get_default_peft_targets(self) -> dict:
        return default_peft_targets(self.model)

    def _validate_peft_config(self, peft_config) -> None:
        # LeRobot's reads `config.pretrained_path`, which a new embodiment clears (its processors come
        # from the dataset): the checkpoint is the one the weights were read from.
        check_peft_config(peft_config, self._base_checkpoint, list(self._reinitialised))

    def wrap_with_peft(self, peft_config=None, peft_cli_overrides: dict | None = None):
        """LeRobot's, with the adapter's base named by the checkpoint the weights came from, and
        ``new_embodiment`` kept in the adapter's config where that base has other sizes, so that
        ``lerobot-eval`` and ``lerobot-rollout`` load the base as training did."""
        if self._base_checkpoint:
            self.name_or_path = self._base_checkpoint  # PEFT's `base_model_name_or_path`
        peft_model = super().wrap_with_peft(peft_config=peft_config, peft_cli_overrides=peft_cli_overrides)
        if self._embodiment_changes:
            self.config.new_embodiment = True
        return peft_model

    def _hold_frozen_base(self) -> None:
        """``peft_base_dtype``: at the first training step, the frozen FLUX.2 weights go to bf16. That
        step is the one point that both a fresh PEFT run (``wrap_with_peft``) and a resumed one
        (LeRobot's ``PeftModel.from_pretrained``, with no hook after it) pass once PEFT has marked
        what trains: before, what is frozen is not known (``--peft.full_training_modules`` may name a
        transformer module, whose trained copy must stay float32)."""
        dtype = self.config.peft_base_dtype
        if dtype is None or self._base_held or not self.training:
            return
        if not self.config.use_peft:
            raise ConfigError(
                f"`--policy.peft_base_dtype={dtype}` holds the frozen base of a PEFT fine-tune, but this "
                "policy trains in full (no `--peft.*`): its master weights stay float32. Add `--peft.r=16` "
                "(LoRA) or drop `--policy.peft_base_dtype`."
            )
        saved = hold_frozen_base(self.model.backbone.transformer, TORCH_DTYPES[dtype])
        self._base_held = True
        logging.info("The frozen FLUX.2 weights are held in %s: %.3g GB less memory.", dtype, saved / 1024**3)

    # ---- LeRobot interface -------------------------------------------------------------------
    def get_optim_params(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self):
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self.last_future_tokens: Tensor | None = None
        self._last_reference: tuple[Tensor, Tensor] | None = None

    def compute_precision(self):
        """Autocast to ``config.dtype`` (bf16 matmuls on fp32 master weights); a no-op for float32."""
        device = next(self.parameters()).device.type
        dtype = self.config.compute_dtype
        return torch.autocast(device_type=device, dtype=dtype, enabled=dtype != torch.float32)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        self._hold_frozen_base()
        with self.compute_precision():
            return self._forward(batch)

    def _forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        if not self._has_time_axis(batch):
            raise ValueError(
                "Training needs each camera at two times (the current frame and the frame H steps ahead): "
                "load the dataset with this config's `observation_delta_indices`, as lerobot-train does."
            )
        generator = step_generator(batch[OBS_STATE].device)  # differs between processes
        if self.training and self.config.augmentation:
            batch = self._augment(batch, generator)
        text_block, mask, x_ref, _ = self._prefix(batch)
        x0 = self._encode_frame(self._compose(batch, -1))
        actions = batch[ACTION]
        pad = batch.get("action_is_pad")
        if pad is None:
            pad = torch.zeros(actions.shape[:2], dtype=torch.bool, device=actions.device)
        missing = missing_actions(batch)  # action-free episodes: every action of the window is padding
        if missing is not None:
            pad = pad | missing.to(pad.device)[:, None]
        loss, terms = self.model.loss(
            text_block, mask, x_ref, x0, actions, pad, self._future_is_pad(batch), generator
        )
        return loss, check_finite_loss(loss, terms, agree=self.training)

    def _future_is_pad(self, batch: dict) -> Tensor | None:
        """(B,) True where the frame H steps ahead is padding (past the episode end).

        Every observation is loaded at the same deltas ``[0, H]``, so any observation's pad flag
        tells. All of them are read, not the cameras' under the policy's names: LeRobot's
        ``--rename_map`` renames the observations but not their ``*_is_pad`` flags. A batch without
        any flag (built by hand) trains every future frame, and says so once.
        """
        flags = [v[:, -1] for k, v in batch.items() if k.startswith("observation.") and k.endswith("_is_pad")]
        if flags:
            return torch.stack(flags).any(dim=0)
        if not self._warned_no_pad_flags:
            self._warned_no_pad_flags = True
            logging.warning(
                "The training batch has no `observation.*_is_pad` flags (LeRobot's dataset adds them): "
                "no future frame is masked as padding, so windows past an episode's end train on its "
                "repeated last frame."
            )
        return None

    def compiled_sampling(self):
        """``compile_sampler``: the backbone's blocks compiled in place (once), and a recompile limit
        that holds a graph per block for the sampling call (every block's attention processor has its
        own layer index, which the compiled code is specialised on)."""
        if not self.config.compile_sampler:
            return contextlib.nullcontext()
        transformer = self.model.backbone.transformer
        if not self._blocks_compiled:
            transformer.compile_repeated_blocks(dynamic=False)
            self._blocks_compiled = True
        blocks = len(transformer.transformer_blocks) + len(transformer.single_transformer_blocks)
        limit = max(torch._dynamo.config.recompile_limit, 8 * blocks)
        return torch._dynamo.config.patch(recompile_limit=limit)

    # ---- real-time chunking (LeRobot's RTC; core/realtime.py) ----------------------------------
    def supports_rtc(self) -> bool:
        return True

    def init_rtc_processor(self) -> None:
        """LeRobot's ``RTCProcessor`` for ``config.rtc_config`` (``lerobot-rollout --inference.type=rtc``
        sets the config on the loaded policy and calls this), or none."""
        rtc = self.config.rtc_config
        self.rtc_processor = RTCProcessor(rtc) if rtc is not None else None

    def _rtc_enabled(self) -> bool:
        return self.config.rtc_config is not None and self.config.rtc_config.enabled

    def _chunk_guidance(self, leftover, inference_delay, execution_horizon, x_ref: Tensor):
        """The guidance of one chunk, or None (no leftover yet, or RTC configured but disabled)."""
        if leftover is None:
            return None
        if self.config.rtc_config is None:
            raise ValueError(
                "`prev_chunk_left_over` was given but real-time chunking is not configured: set "
                "`policy.config.rtc_config = RTCConfig()` and call `policy.init_rtc_processor()` "
                "(`lerobot-rollout --inference.type=rtc` does both)."
            )
        if not self._rtc_enabled():
            return None  # LeRobot's semantics: the RTC engine without guidance
        c = self.config
        actions = leftover_actions(leftover, x_ref.shape[0], c.chunk_size, c.action_feature.shape[0])
        with full_precision(actions):
            tokens = self.model.encode_actions(actions.to(x_ref.device)).float()
        return ChunkGuidance(self.rtc_processor, tokens, int(inference_delay or 0), execution_horizon)

    @torch.no_grad()
    def predict_action_chunk(
        self,
        batch: dict[str, Tensor],
        noise: Tensor | None = None,
        *,
        inference_delay: int | None = None,
        prev_chunk_left_over: Tensor | None = None,
        execution_horizon: int | None = None,
    ) -> Tensor:
        """(B, H, A) normalised actions; the predicted future-frame tokens go to ``last_future_tokens``.

        With real-time chunking on (``config.rtc_config``), ``prev_chunk_left_over`` (the previous
        chunk's unexecuted normalised actions) guides the first ``inference_delay`` actions toward it
        and the next ones, up to ``execution_horizon``, with decaying weight, as LeRobot's RTC engine
        calls it."""
        with self.compute_precision(), self.compiled_sampling():
            text_block, mask, x_ref, current = self._prefix(batch)
            guidance = self._chunk_guidance(prev_chunk_left_over, inference_delay, execution_horizon, x_ref)
            actions, future = self.model.sample(
                text_block, mask, x_ref, self.config.num_inference_steps, noise, guidance
            )
        self.last_future_tokens = future
        self._last_reference = (x_ref, current)
        return actions

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        if self._rtc_enabled():
            raise ValueError(
                "Real-time chunking is on (`config.rtc_config`), and it needs the chunk-level interface: "
                "call `predict_action_chunk(batch, inference_delay=..., prev_chunk_left_over=...)`, as "
                "`lerobot-rollout --inference.type=rtc` does, or set `config.rtc_config = None` for "
                "`select_action`."
            )
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch, noise=noise)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    @torch.no_grad()
    def decode_future(self) -> Tensor:
        """RGB (B, 3, H, W) in [0, 1] of the last predicted future frame (for previews, not control).

        With ``future_residual`` the model predicts the change from the current frame: the decoded
        change is added to the real current frame, so a lossy codec's error on the current frame
        (for example the ``pca`` codec's) does not enter the prediction.
        """
        if self.last_future_tokens is None:
            raise ValueError(
                "No future frame to decode: call `predict_action_chunk` first (the dual-expert control "
                "generates no future frame at inference)."
            )
        future = self.image_codec.decode(self.last_future_tokens, self.layout.grid)
        if not self.config.future_residual:
            return future
        x_ref, current = self._last_reference
        return (current + future - self.image_codec.decode(x_ref, self.layout.grid)).clamp(0, 1)
