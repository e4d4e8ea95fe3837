"""Configuration of the dual-expert control (``--policy.type=patchwam_dual``).

Everything is PatchWAM's (presets, backbone, prefix, future frame, data, loss weights, solver)
except the action path: a separate action expert of its own blocks, one per backbone block, whose
tokens join the backbone's attention (ImageWAM-style; paper Appendix E). The noisy future frame and
the actions do not see each other, get independently drawn noise levels in training, and at
inference the backbone runs once on the prefix at noise level 0 while only the actions are denoised.
"""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from ..patchwam.configuration_patchwam import POSITIVE, POSITIVE_INT, ConfigError, PatchWAMConfig
from ..presets import PRESETS


@PreTrainedConfig.register_subclass("patchwam_dual")
@dataclass
class PatchWAMDualConfig(PatchWAMConfig):
    """PatchWAM's configuration plus the action expert.

    Args:
        expert_width: hidden width of the action expert (``None``: the preset's, see
            ``presets.PRESETS``). Its heads and head width are the backbone's, so that its queries,
            keys and values join the backbone's attention in every block.
        expert_mlp_ratio: MLP width of the expert's blocks over its width. 4 gives the paper's
            0.64 B added parameters at width 1024 (FLUX.2's own ratio, 3, would give 0.56 B).
        prefix_conditioning: always ``clean``: the backbone's prefix (text, state, current frame)
            is modulated with noise level 0 and the future frame with its own ``sigma_x``, in
            training as at inference, where the prefix's keys and values are computed once and
            cached (the paper: "could cache the prefix as the control does").
        legacy_noisy_prefix: ``True`` for a checkpoint saved before the control was trained that
            way (its ``config.json`` has no ``prefix_conditioning``): its backbone saw the prefix at
            the future frame's noise level ``sigma_x`` in training, while inference runs it at 0 (as
            it always did). Set when such a checkpoint loads (with a warning) and kept when it is
            saved again, so that it is never taken for a ``clean``-trained one; further training
            uses the clean prefix. Not a choice: leave it unset.
    """

    expert_width: int | None = None
    expert_mlp_ratio: float = 4.0
    attention: str = "isolated"
    prefix_conditioning: str = "clean"
    legacy_noisy_prefix: bool = False

    def __post_init__(self):
        super().__post_init__()
        if self.expert_width is None:
            self.expert_width = PRESETS[self.preset]["expert_width"]
        self._check_fields({"expert_width": POSITIVE_INT, "expert_mlp_ratio": POSITIVE})
        if self.attention != "isolated":
            raise ConfigError(
                "The dual-expert control keeps the future frame and the actions apart (ImageWAM's "
                f"visibility); `attention` must be 'isolated', got {self.attention!r}."
            )
        if self.prefix_conditioning != "clean":
            raise ConfigError(
                "The dual-expert control caches its prefix at noise level 0, so it is trained that way "
                f"too; `prefix_conditioning` must be 'clean', got {self.prefix_conditioning!r}."
            )
        if self.interface != "patch":
            raise ConfigError(
                "The dual-expert control embeds actions with its own linear layer; leave `interface` unset."
            )
        if self.gradient_checkpointing:
            raise ConfigError(
                "`gradient_checkpointing` is not available for the dual-expert control: its action expert "
                "advances inside the backbone's attention processors, and recomputing a block in the "
                "backward pass would advance it twice (wrong gradients). Leave it off."
            )
