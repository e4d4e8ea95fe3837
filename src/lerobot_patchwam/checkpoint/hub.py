"""Pushing a trained policy to the Hugging Face Hub without surprises at the end of training.

``lerobot-train --policy.push_to_hub=true`` pushes only after the last update. :func:`check_push`
runs before the first one: no login is an error then, not hours later, and an unreachable Hub (or
``HF_HUB_OFFLINE``) is said plainly, with where the checkpoint will be kept. :func:`failed_push`
turns a push that fails at the end into one message naming the local checkpoint and the command
that pushes it later.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from huggingface_hub import HfApi, constants
from huggingface_hub.errors import HfHubHTTPError

LOGIN_HINT = "log in with `hf auth login` (or set HF_TOKEN), or train with `--policy.push_to_hub=false`"


def check_push(config) -> None:
    """Before training: is a push at the end possible? Raises when it cannot succeed (no repo id,
    no login); warns when the Hub cannot be reached now (the push is still attempted at the end)."""
    if not config.push_to_hub:
        return
    if not config.repo_id:
        raise ValueError(
            "`--policy.push_to_hub=true` needs `--policy.repo_id=USER/MODEL` (or pass `--policy.push_to_hub=false`)."
        )
    attempt = (
        f"training goes on; the push to {config.repo_id} will be attempted at the end, and the "
        "checkpoint is kept under the output folder whatever happens"
    )
    if constants.HF_HUB_OFFLINE:
        logging.warning("HF_HUB_OFFLINE is set, so the Hub cannot be checked now: %s.", attempt)
        return
    try:
        HfApi().whoami()
    except HfHubHTTPError as err:
        if err.response is not None and err.response.status_code == 401:
            raise ValueError(
                f"`--policy.push_to_hub=true` but the Hugging Face token is not valid: {LOGIN_HINT}."
            ) from None
        logging.warning("The Hub answered %s: %s.", err, attempt)
    except OSError as err:  # no token stored (LocalTokenNotFoundError is an OSError)
        if "token" in str(err).lower():
            raise ValueError(
                f"`--policy.push_to_hub=true` but you are not logged in to the Hub: {LOGIN_HINT}."
            ) from None
        logging.warning("Could not reach the Hub (%s): %s.", err, attempt)
    except Exception as err:  # the network: connection refused, DNS, timeout
        logging.warning("Could not reach the Hub (%s: %s): %s.", type(err).__name__, err, attempt)


def training_processors(cfg, dataset_stats):
    """The pre- and postprocessor ``lerobot-train`` trained with, rebuilt from its config as it builds
    them (``lerobot/scripts/lerobot_train.py``): from the dataset's statistics for a new policy, and
    from the checkpoint's pipelines with LeRobot's overrides for a fine-tuned or resumed one."""
    from lerobot.policies.factory import make_pre_post_processors

    policy = cfg.policy
    if not policy.pretrained_path:
        return make_pre_post_processors(policy_cfg=policy, dataset_stats=dataset_stats)
    features = {**policy.input_features, **policy.output_features}
    normalizer = {"features": features, "norm_map": policy.normalization_mapping}
    unnormalizer = {"features": policy.output_features, "norm_map": policy.normalization_mapping}
    if not cfg.resume:
        normalizer["stats"] = unnormalizer["stats"] = dataset_stats
    return make_pre_post_processors(
        policy_cfg=policy,
        pretrained_path=policy.pretrained_path,
        pretrained_revision=getattr(policy, "pretrained_revision", None),
        **({} if cfg.resume else {"dataset_stats": dataset_stats}),
        preprocessor_overrides={
            "device_processor": {"device": torch.device(policy.device or "cpu").type},
            "normalizer_processor": normalizer,
            "rename_observations_processor": {"rename_map": cfg.rename_map},
        },
        postprocessor_overrides={"unnormalizer_processor": unnormalizer},
    )


def failed_push(err: Exception, policy, cfg) -> RuntimeError:
    """The error to raise when the push at the end of training fails; if ``lerobot-train`` saved no
    checkpoint (``--save_checkpoint=false``) the trained policy is kept locally first, with
    everything a pushed model holds: weights, config, card and the pre- and postprocessors."""
    repo_id, output_dir = policy.config.repo_id, Path(cfg.output_dir)
    local = output_dir / "checkpoints" / "last" / "pretrained_model"
    if not local.is_dir():
        local = output_dir / "pretrained_model_not_pushed"
        policy.save_pretrained(local)
        cfg.save_pretrained(local)
        stats = policy._dataset_meta.stats if policy._dataset_meta is not None else None
        for processor in training_processors(cfg, stats):
            processor.save_pretrained(local)
    return RuntimeError(
        f"Could not push the policy to {repo_id}: {type(err).__name__}: {err}. The trained policy is safe "
        f"in {local}; push it once the Hub can be reached with `hf upload {repo_id} {local} .`"
    )
