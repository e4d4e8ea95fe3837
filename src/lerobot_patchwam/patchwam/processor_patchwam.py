"""Pre- and post-processing of PatchWAM: LeRobot's own steps, and one check.

Rename -> check the observation against the trained features -> batch dimension -> device ->
normalise (state and action by mean-std, or min-max via ``normalization_mapping``; images stay in
[0, 1]), and unnormalise -> CPU for the actions. The camera composition, the image and text codecs
run inside the policy, where their frozen weights live.

The check (:class:`PatchWAMFeatureCheckStep`) is saved by its import path, so LeRobot imports it
when a checkpoint's pipeline loads; pipelines saved before it existed load without it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import OBS_STATE

from .configuration_patchwam import PatchWAMConfig


@dataclass
class PatchWAMFeatureCheckStep(ObservationProcessorStep):
    """Before normalisation: the observation has the cameras and the state size the policy was
    trained with, or one error naming both (instead of a shape error deep in the normaliser)."""

    state_dim: int | None = None
    camera_keys: list[str] = field(default_factory=list)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        state = observation.get(OBS_STATE)
        if state is not None and self.state_dim is not None and state.shape[-1] != self.state_dim:
            raise ValueError(
                f"The observation's `{OBS_STATE}` has {state.shape[-1]} values, but this policy was trained "
                f"with {self.state_dim}: it runs only on the robot (and environment) it was trained on. To move "
                "it to this robot, fine-tune it on a dataset recorded there with `lerobot-train "
                "--policy.path=CKPT --policy.new_embodiment=true`."
            )
        missing = [k for k in self.camera_keys if k not in observation]
        if missing:
            given = sorted(k for k in observation if k.startswith("observation.image"))
            example = f'{{"{given[0]}": "{missing[0]}"}}' if given else None
            raise ValueError(
                f"The observation has cameras {given}, but this policy was trained with {self.camera_keys}"
                + (f": map them with `--rename_map='{example}'`." if example else ".")
            )
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"state_dim": self.state_dim, "camera_keys": list(self.camera_keys)}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def make_patchwam_pre_post_processors(
    config: PatchWAMConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    s = make_default_policy_processor_steps(config, dataset_stats, normalizer_device=config.device)
    state = config.robot_state_feature
    check = PatchWAMFeatureCheckStep(
        state_dim=state.shape[-1] if state is not None else None,
        camera_keys=[k for k, ft in config.input_features.items() if ft.type is FeatureType.VISUAL],
    )
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, check, s.add_batch_dim, s.to_device, s.normalize],
        output_steps=[s.unnormalize, s.to_cpu],
    )
