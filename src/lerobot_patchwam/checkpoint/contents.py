"""What a PatchWAM checkpoint folder holds beyond LeRobot's files, and reading it back strictly.

A checkpoint (``save_pretrained``, a ``lerobot-train`` checkpoint, a Hub repository) holds
LeRobot's ``config.json``, ``model.safetensors`` and processor files, plus:

- ``image_codec/``: the fitted ``pca`` frame codec (a diffusers-style folder), so that the
  checkpoint rebuilds elsewhere; its fingerprint is in ``config.json`` (``image_codec_fingerprint``)
  and a different codec is refused;
- ``README.md``: the model card (:mod:`lerobot_patchwam.checkpoint.model_card`).

Loading is strict: the frozen encoders are outside the state dict, so every key of the file must be
a key of the policy and the reverse; a mismatch names the keys instead of leaving random weights.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from safetensors import SafetensorError
from safetensors.torch import load_file, load_model
from torch import nn

from ..training.checks import listed

CODEC_FOLDER = "image_codec"
_CODEC_FILES = ("config.json", "diffusion_pytorch_model.safetensors")


def _examples(keys: list[str]) -> str:
    return listed(sorted(keys), 5, quote=True)


def load_weights_strictly(
    policy: nn.Module,
    model_file: str | Path,
    device: str,
    policy_type: str,
    reinitialise: tuple[str, ...] = (),
) -> list[str]:
    """Load ``model_file`` into ``policy``; any missing, unexpected or reshaped key is an error, except
    under the ``reinitialise`` prefixes (a new embodiment: ``checkpoint/embodiment.py``): a prefix
    any of whose tensors changed shape keeps the policy's fresh initialisation as a whole (its bias
    too). Returns the keys so kept."""
    kept: list[str] = []
    try:
        if reinitialise:
            state, own = load_file(model_file, device=device), policy.state_dict()
            changed = {
                p
                for p in reinitialise
                for k, t in state.items()
                if k.startswith(p) and k in own and tuple(t.shape) != tuple(own[k].shape)
            }
            kept = sorted(k for k in own if k.startswith(tuple(changed)))
            fitting = {k: t for k, t in state.items() if k not in kept}
            missing, unexpected = policy.load_state_dict(fitting, strict=False)
            missing = [k for k in missing if k not in kept]
        else:
            missing, unexpected = load_model(policy, model_file, strict=False, device=device)
    except (SafetensorError, OSError) as err:
        raise OSError(
            f"Could not read the weights {model_file}: {type(err).__name__}: {err}. The file is empty, "
            "truncated or not a safetensors file (an interrupted copy or download?): copy the checkpoint "
            "folder again, or download it again with `hf download REPO_ID --force-download`."
        ) from None
    except RuntimeError as err:  # torch's load_state_dict: tensors of another shape
        detail = "; ".join(line.strip() for line in str(err).splitlines()[1:4])
        raise ValueError(
            f"The weights in {model_file} do not fit a `{policy_type}` policy built from its config.json "
            f"({detail}). An architecture field of the config (num_layers, attention_head_dim, "
            "patch_size, expert_width, ...) was changed after training: use the config.json saved with "
            "these weights."
        ) from None
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} key(s) of the policy are not in the file ({_examples(missing)})")
        if unexpected:
            parts.append(
                f"{len(unexpected)} key(s) of the file are not in the policy ({_examples(unexpected)})"
            )
        hint = ""
        if any(k.startswith("model.expert.") for k in missing):
            hint = " The config is `patchwam_dual` but the file has no action expert: these are `patchwam` weights."
        elif any(k.startswith("model.expert.") for k in unexpected):
            hint = f" The file has an action expert: these are `patchwam_dual` weights, not `{policy_type}`."
        raise ValueError(
            f"The weights in {model_file} do not match the `{policy_type}` policy its config.json "
            f"describes: {'; '.join(parts)}.{hint} The config and the weights come from different models "
            "(another policy type, or an edited field such as num_layers): use the config.json saved with "
            "these weights; the policy is not run with random weights."
        )
    return kept


def check_model_fields(saved, config, source: str) -> None:
    """Refuse a config that changes a field defining the trained model (anything outside
    ``RUN_FIELDS``: the chunk size, the attention, the image size, the architecture, ...)."""
    from dataclasses import fields

    from ..patchwam.configuration_patchwam import RUN_FIELDS

    def plain(value) -> str:
        return json.dumps(value, default=str, sort_keys=True)  # tuples as lists, enums by name

    changed = [
        f"`{f.name}` {plain(getattr(saved, f.name, None))} -> {plain(getattr(config, f.name, None))}"
        for f in fields(config)
        if f.name not in RUN_FIELDS and plain(getattr(saved, f.name, None)) != plain(getattr(config, f.name))
    ]
    if changed:
        raise ValueError(
            f"The checkpoint {source} was trained with other values of {listed(changed)}: these fields define "
            "the trained model, so a checkpoint runs only with its own. Drop those `--policy.*` overrides "
            "(inference choices such as `n_action_steps`, `num_inference_steps`, `time_shift`, `compile_sampler`, "
            "`dtype` and `device` may change), or train a model with them."
        )


def _checkpoint_file(pretrained: str | Path, name: str, **hub_kwargs) -> Path | None:
    """A file of a checkpoint (a local folder, or a Hub repository through its cache), or ``None``."""
    if os.path.isdir(pretrained):
        path = Path(pretrained) / name
        return path if path.is_file() else None
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import EntryNotFoundError, LocalEntryNotFoundError

    keys = ("revision", "cache_dir", "force_download", "proxies", "token", "local_files_only")
    kwargs = {k: hub_kwargs[k] for k in keys if hub_kwargs.get(k) is not None}
    try:
        return Path(hf_hub_download(str(pretrained), name, **kwargs))
    except (EntryNotFoundError, LocalEntryNotFoundError):
        return None


def saved_config_keys(pretrained: str | Path, **hub_kwargs) -> set[str]:
    """The fields written in a checkpoint's ``config.json`` (a field added later is absent there)."""
    path = _checkpoint_file(pretrained, "config.json", **hub_kwargs)
    return set(json.loads(path.read_text())) if path is not None else set()


def save_codec(codec, save_directory: Path) -> None:
    """The fitted frame codec beside the weights (pushed with them: ``*.json``, ``*.safetensors``)."""
    codec.save_pretrained(save_directory / CODEC_FOLDER)


def bundled_codec(pretrained: str | Path, **hub_kwargs) -> str | None:
    """The folder of the codec saved with a checkpoint (a local folder, or a Hub repository through
    its cache), or ``None`` where the checkpoint has none."""
    files = [_checkpoint_file(pretrained, f"{CODEC_FOLDER}/{name}", **hub_kwargs) for name in _CODEC_FILES]
    return str(files[0].parent) if all(files) else None
