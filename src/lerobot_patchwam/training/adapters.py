"""What PatchWAM adapts under LeRobot's PEFT fine-tuning (``lerobot-train --policy.path=CKPT --peft.r=16``).

LeRobot wraps the loaded policy with ``PreTrainedPolicy.wrap_with_peft``, which takes the policy's
defaults from ``_get_default_peft_targets`` and the ``--peft.*`` flags on top, freezes every
parameter and hands the policy to ``peft.get_peft_model``; the adapter folder it saves is loaded by
``lerobot-eval`` and ``lerobot-rollout`` with ``PeftModel.from_pretrained`` on top of the base
checkpoint named in its ``adapter_config.json``. The defaults here:

- LoRA on the FLUX.2 transformer's attention projections (:data:`LORA_TARGETS`, a regular
  expression that PEFT matches against the whole module name): in each double-stream block the
  image stream's ``to_q``, ``to_k``, ``to_v``, ``to_out.0`` and the text stream's ``add_q_proj``,
  ``add_k_proj``, ``add_v_proj``, ``to_add_out``; in each single-stream block the fused
  ``to_qkv_mlp_proj`` (queries, keys, values and the MLP's input) and ``to_out`` (attention and MLP
  output). LoRA replaces those modules in place, and PatchWAM's attention processors
  (``core/attention.py``) call them by these names, so the adapters act in every mode (the paper's,
  the cached ``clean`` prefix, the dual control's joint attention). The expression names the
  backbone's path, so the dual control's expert (whose blocks use the same names) is not matched.
- trained in full (PEFT's ``modules_to_save``, LeRobot's ``--peft.full_training_modules``): the state
  projection (small, and new where the state size changes), a ``learned_linear`` codec's maps, and
  the dual control's action expert (the control's own network, randomly initialised: a low-rank
  update of random weights would train it only in a few directions).

The frozen image codec and text encoder live outside the module tree (``policy._frozen``), so PEFT
never sees them.
"""

from __future__ import annotations

import torch
from torch import nn

_BACKBONE = r"model\.backbone\.transformer"
LORA_TARGETS = (
    rf"{_BACKBONE}\.transformer_blocks\.\d+\.attn\."
    r"(to_q|to_k|to_v|to_out\.0|add_q_proj|add_k_proj|add_v_proj|to_add_out)"
    rf"|{_BACKBONE}\.single_transformer_blocks\.\d+\.attn\.(to_qkv_mlp_proj|to_out)"
)


def full_training_modules(model: nn.Module) -> list[str]:
    """The modules of ``model`` (a ``PatchWAMModel``) trained in full, named as in the policy."""
    names = ["model.state_proj"]
    if model.config.interface == "learned_linear":
        names.append("model.codec")
    if hasattr(model, "expert"):
        names.append("model.expert")
    return names


def default_peft_targets(model: nn.Module) -> dict:
    """``_get_default_peft_targets`` of the policy around ``model``: LoRA targets and modules to save."""
    return {"target_modules": LORA_TARGETS, "modules_to_save": full_training_modules(model)}


def trained_in_full(module: str, modules_to_save: list[str] | None) -> bool:
    """Whether PEFT trains ``module`` in full: it or a module above it is in ``modules_to_save``
    (which PEFT matches by the end of the name)."""
    parts = module.split(".")
    above = [".".join(parts[:i]) for i in range(1, len(parts) + 1)]
    return any(a == m or a.endswith("." + m) for a in above for m in modules_to_save or [])


def check_peft_config(peft_config, base_checkpoint: str | None, reinitialised: list[str]) -> None:
    """Before LeRobot wraps the policy: a checkpoint to adapt, and every re-initialised weight (a new
    embodiment) trained in full (a low-rank update on a frozen random layer cannot learn it)."""
    if not base_checkpoint:
        raise ValueError(
            "Training from scratch using PEFT is unlikely to yield good results. Supply a checkpoint to "
            "fine-tune with `--policy.path=CKPT`."
        )
    modules = sorted({k.rsplit(".", 1)[0] for k in reinitialised})
    untrained = [m for m in modules if not trained_in_full(m, getattr(peft_config, "modules_to_save", None))]
    if untrained:
        raise ValueError(
            f"`--policy.new_embodiment` re-initialised {', '.join(f'`{m}`' for m in untrained)}, which this "
            f"PEFT configuration leaves frozen (`modules_to_save`={getattr(peft_config, 'modules_to_save', None)}): "
            "they would stay random. Train them in full: leave `--peft.full_training_modules` unset (the "
            f"default trains them) or include {', '.join(f'`{m}`' for m in untrained)}."
        )


def hold_frozen_base(transformer: nn.Module, dtype: torch.dtype) -> int:
    """Cast the frozen parameters of ``transformer`` to ``dtype`` in place (LoRA's and other trainable
    parameters stay as they are); returns the bytes saved. Idempotent."""
    saved = 0
    for p in transformer.parameters():
        if not p.requires_grad and p.is_floating_point() and p.dtype != dtype:
            saved += p.numel() * (p.element_size() - torch.finfo(dtype).bits // 8)
            p.data = p.data.to(dtype)
    return saved
