"""Fine-tuning a checkpoint onto a robot with another state or action size (``--policy.new_embodiment``).

A PatchWAM checkpoint depends on the state size S only through the state projection
(``model.state_proj``, S -> text width) and on the action size A only through the action path: the
Action-as-Patch codec has no weights and is rebuilt for the new A (its replication factor
``r = floor(D / A)`` changes with A), a ``learned_linear`` codec's maps are A x D and D x A, and the
dual control's action expert embeds and reads out A values. Every other weight (the FLUX.2
transformer, the expert's blocks) keeps its shape and loads from the checkpoint; a size-dependent
module whose shape changes starts afresh as a whole (its bias too), from its own initialisation (a
``learned_linear`` codec from the Action-as-Patch matrix of the new A).

``lerobot-train --policy.path=CKPT`` builds the policy from the checkpoint's ``config.json`` with the
dataset's output features, but keeps the checkpoint's input features (its state size), and then
loads the checkpoint's processors, whose saved steps hold the old sizes. Where the sizes change,
:func:`resolve_embodiment` takes the state feature from the dataset and :func:`finish_new_embodiment`
clears the config's ``pretrained_path`` after the weights are read, so that lerobot-train builds the
processors from the dataset, as it does for a new policy: the feature check and the normaliser then
hold the new sizes and the new dataset's statistics (LeRobot offers a policy no hook to reconcile a
loaded pipeline with its dataset; a departure from LeRobot's flow, said in the log).
"""

from __future__ import annotations

import logging

from lerobot.configs import FeatureType
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.feature_utils import dataset_to_policy_features

from ..core.action_patch import replication_factor

# The weights whose shape follows the state or action size, by key prefix in the policy's state dict.
SIZE_DEPENDENT = {
    "model.state_proj.": "the state projection",
    "model.codec.": "the learned-linear action codec",
    "model.expert.action_embedder.": "the action expert's action embedding",
    "model.expert.action_readout.": "the action expert's action readout",
}
FLAG = "--policy.new_embodiment=true"


def _shape(features: dict | None, key: str) -> tuple[int, ...] | None:
    feature = (features or {}).get(key)
    return tuple(feature.shape) if feature is not None else None


def dataset_state_feature(dataset_meta):
    """The ``observation.state`` feature of a dataset (LeRobot's own feature conversion), or None."""
    return dataset_to_policy_features(dataset_meta.features).get(OBS_STATE)


def dataset_cameras(dataset_meta) -> list[str]:
    features = dataset_to_policy_features(dataset_meta.features)
    return sorted(k for k, ft in features.items() if ft.type is FeatureType.VISUAL)


def embodiment_changes(saved, config, dataset_meta=None) -> dict[str, tuple[tuple, tuple]]:
    """``{key: (checkpoint's shape, new shape)}`` for the action and the state, where they differ.

    The action is the config's output feature (lerobot-eval sets the environment's, lerobot-train
    the dataset's); the state is the dataset's when training, else the config's input feature.
    """
    state = dataset_state_feature(dataset_meta) if dataset_meta is not None else None
    new = {
        ACTION: _shape(config.output_features, ACTION),
        OBS_STATE: tuple(state.shape) if state is not None else _shape(config.input_features, OBS_STATE),
    }
    old = {ACTION: _shape(saved.output_features, ACTION), OBS_STATE: _shape(saved.input_features, OBS_STATE)}
    return {
        k: (old[k], new[k]) for k in new if old[k] is not None and new[k] is not None and old[k] != new[k]
    }


def _described(changes: dict) -> str:
    return "; ".join(f"`{k}` of shape {old} -> {new}" for k, (old, new) in changes.items())


def resolve_embodiment(saved, config, dataset_meta, source: str) -> dict[str, tuple[tuple, tuple]]:
    """The sizes that change between the checkpoint ``source`` (config ``saved``) and ``config``.

    Without ``new_embodiment`` a change is refused; with it, the config takes the dataset's state
    feature (the action is the dataset's already). Returns the changes (empty: nothing to do).
    """
    changes = embodiment_changes(saved, config, dataset_meta)
    if not changes:
        return {}
    if not config.new_embodiment:
        key = next(iter(changes))
        old, new = changes[key]
        raise ValueError(
            f"The checkpoint {source} was trained with `{key}` of shape {old}, but the environment or "
            f"dataset it is being used with gives `{key}` of shape {new} ({_described(changes)}). A policy "
            "only runs on the state and action spaces it was trained on: evaluate it on that robot and task "
            f"(the training dataset's), or fine-tune it on a dataset of this robot with `lerobot-train "
            f"--policy.path={source} {FLAG}`, which loads every weight that still fits and starts the "
            "state projection and the action layers afresh."
        )
    if dataset_meta is None and not config.use_peft:
        raise ValueError(
            f"`{FLAG}` re-initialises the layers that depend on the state and action sizes "
            f"({_described(changes)}), so it applies to fine-tuning (`lerobot-train --policy.path={source} "
            f"{FLAG}` on a dataset of the new robot), not to running {source} untrained: evaluate the "
            "fine-tuned checkpoint instead."
        )
    if dataset_meta is not None:
        check_cameras(config, dataset_meta, source)
        if OBS_STATE in changes:
            config.input_features = {**config.input_features, OBS_STATE: dataset_state_feature(dataset_meta)}
    return changes


def check_cameras(config, dataset_meta, source: str) -> None:
    """A new embodiment keeps the checkpoint's cameras, by name, and its composed image."""
    missing = sorted(set(config.camera_keys) - set(dataset_cameras(dataset_meta)))
    if missing:
        raise ValueError(
            f"`{FLAG}` changes only the state and action sizes: the camera layout "
            f"{config.resolved_camera_layout} and the composed image size {tuple(config.image_size)} stay "
            f"those {source} was trained with, but the dataset has no camera {missing} (its cameras: "
            f"{dataset_cameras(dataset_meta)}). The processors of a new embodiment are built from the "
            "dataset, where `--rename_map` does not apply: give the dataset's cameras the checkpoint's "
            "names, or train a new policy for this camera set."
        )


def finish_new_embodiment(policy, changes: dict, reinitialised: list[str], source: str) -> None:
    """After the weights are read: say what was re-initialised; when fine-tuning (in full, or before
    LeRobot wraps the policy with PEFT), let lerobot-train build the processors from the dataset
    (``pretrained_path`` cleared) and record the flag as spent: the weights saved from here on fit
    the config saved with them (``wrap_with_peft`` sets it again: an adapter's base keeps the old
    sizes)."""
    config = policy.config
    codec = getattr(policy.model, "codec", None)
    notes = []
    if ACTION in changes and codec is not None:
        token_dim = policy.model.backbone.token_dim
        (old,), (new,) = changes[ACTION]
        notes.append(
            f"the action codec is rebuilt for A={new} (r = floor(D/A) = {replication_factor(old, token_dim)} "
            f"-> {replication_factor(new, token_dim)}, D={token_dim})"
        )
    modules = sorted(
        {desc for prefix, desc in SIZE_DEPENDENT.items() for k in reinitialised if k.startswith(prefix)}
    )
    detail = (
        f"{_described(changes)}: re-initialised {', '.join(modules) or 'no weight'} "
        f"({', '.join(f'`{k}`' for k in reinitialised) or '-'}){'; ' + '; '.join(notes) if notes else ''}"
    )
    if config.use_peft:  # the base of an adapter trained for the new sizes (eval, rollout, resume)
        logging.info(
            "%s is the base of an adapter for a new embodiment (%s); the adapter's trained "
            "copies replace the re-initialised modules.",
            source,
            detail,
        )
    else:
        logging.warning(
            "Fine-tuning %s onto a new embodiment (%s); every other weight is the checkpoint's. The pre- "
            "and post-processors and the normalisation statistics are built from the dataset.",
            source,
            detail,
        )
        config.pretrained_path = None  # (resolve_embodiment refused this case outside training)
        config.new_embodiment = False
