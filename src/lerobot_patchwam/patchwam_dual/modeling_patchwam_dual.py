"""The dual-expert control as a LeRobot policy (``--policy.type=patchwam_dual``)."""

from __future__ import annotations

import logging

import torch
from torch import Tensor

from ..checkpoint.contents import saved_config_keys
from ..core.attention import CachedPrefix, PrefixRecorder
from ..core.flow import euler_solve, sample_sigma
from ..patchwam.modeling_patchwam import PatchWAMModel, PatchWAMPolicy
from .action_expert import ActionExpert, expert_step
from .configuration_patchwam_dual import PatchWAMDualConfig


class PatchWAMDualModel(PatchWAMModel):
    """PatchWAM's model with the action path replaced by an action expert (mixture of transformers)."""

    def _build_action_path(self, config: PatchWAMDualConfig, action_dim: int) -> None:
        t = self.backbone.transformer
        self.expert = ActionExpert(
            action_dim,
            config.expert_width,
            t.config.num_layers,
            t.config.num_single_layers,
            t.config.num_attention_heads,
            t.config.attention_head_dim,
            config.expert_mlp_ratio,
            t.config.eps,
        )
        self.register_buffer("action_ids", self.layout.position_ids()[self.layout.u_sigma], persistent=False)

    def action_noise_shape(self, batch_size: int) -> tuple[int, ...]:
        return (batch_size, self.layout.horizon, self.expert.action_embedder.in_features)

    def encode_actions(self, actions: Tensor) -> Tensor:
        return actions  # the expert embeds normalised actions itself

    def decode_actions(self, u: Tensor) -> Tensor:
        return u

    def noise_levels(self, batch_size: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """Independent noise levels for the future frame and the actions (same shifted law)."""
        s, device = self.config.time_shift, generator.device
        return sample_sigma(batch_size, s, device, generator), sample_sigma(batch_size, s, device, generator)

    def _action_rotary(self) -> tuple[Tensor, Tensor]:
        return self.backbone.transformer.pos_embed(self.action_ids)

    def velocity(self, text_block, mask, x_ref, x, u, sigma_x, sigma_u=None) -> tuple[Tensor, Tensor]:
        """One pass: the backbone (its prefix modulated at noise level 0, the future frame at sigma_x)
        and the expert (modulated by sigma_u) in lockstep."""
        state = self.expert.start(u, sigma_x if sigma_u is None else sigma_u, self._action_rotary())
        stream = torch.cat([x_ref, x], dim=1)
        out = self.backbone(
            text_block, stream, sigma_x, mask, joint=state, clean_prefix=self.clean_prefix
        ).float()
        return out[:, self.layout.num_frame_tokens :], self.expert.velocity(state).float()

    def expert_solver(self, prefix: PrefixRecorder, mask: Tensor):
        """``(u, sigma_u) -> v_u``: one Euler step's action velocity from the expert alone, against
        the cached prefix. The action rows of the mask and the rotary embedding are built once here."""
        P, act = self.layout.x_ref.stop, self.layout.u_sigma
        cached = CachedPrefix(prefix, torch.cat([mask[:, :, act, :P], mask[:, :, act, act]], dim=-1))
        rotary, backend = self._action_rotary(), self.backbone.attention_backend
        return lambda u, sigma_u: expert_step(self.expert, cached, u, sigma_u, rotary, backend).float()

    def cached_action_velocity(
        self, prefix: PrefixRecorder, mask: Tensor, u: Tensor, sigma_u: Tensor
    ) -> Tensor:
        """The action velocity from the expert alone, against the cached prefix (one Euler step)."""
        return self.expert_solver(prefix, mask)(u, sigma_u)

    @torch.no_grad()
    def sample(self, text_block, mask, x_ref, num_steps, noise=None, guidance=None) -> tuple[Tensor, None]:
        """The backbone once on the prefix at noise level 0, then K Euler steps of the expert alone
        (with ``guidance``, real-time chunking on the expert's actions)."""
        step = self.expert_solver(self.cache_prefix(text_block, mask, x_ref), mask)
        (u,) = self._initial_noise(x_ref, noise, [self.action_noise_shape(x_ref.shape[0])])
        velocity = lambda z, sigma: [step(z[0], sigma)]  # noqa: E731
        if guidance is not None:
            velocity = guidance.guide(velocity)
        (u,) = euler_solve(velocity, [u], num_steps, self.config.time_shift)
        return u, None


class PatchWAMDualPolicy(PatchWAMPolicy):
    """The dual-expert control (``--policy.type=patchwam_dual``)."""

    config_class = PatchWAMDualConfig
    name = "patchwam_dual"
    model_class = PatchWAMDualModel

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config=None, **kwargs):
        policy = super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)
        if "prefix_conditioning" not in saved_config_keys(pretrained_name_or_path, **kwargs):
            policy.config.legacy_noisy_prefix = True
        if policy.config.legacy_noisy_prefix:
            logging.warning(
                "%s was saved before the dual-expert control was trained with its prefix at noise level 0: "
                "its backbone saw the prefix at the future frame's noise level in training, and runs it at 0 "
                "here (as it always did), so its results are not those of a control trained the way it runs. "
                "It is marked `legacy_noisy_prefix=true`, and stays so when saved again; train a new one for "
                "comparisons.",
                pretrained_name_or_path,
            )
        return policy
