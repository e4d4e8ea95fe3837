"""The flag that marks a training window's actions as missing: action-free video.

LeRobot's processors carry every batch key whose name contains ``_is_pad`` to the policy (its own
``action_is_pad`` among them) and drop keys they do not know; a dataset of video without actions
stores ``missing_action_is_pad`` = 1 on each frame (``lerobot_patchwam.data.action_free`` writes
such datasets). The name starts with neither ``observation`` nor ``action``, so LeRobot does not
take it for a policy input or output and does not normalise it. The policy treats the flag as the
padding of every action of the window.
"""

from __future__ import annotations

import torch
from torch import Tensor

MISSING_ACTION = "missing_action_is_pad"


def missing_actions(batch: dict) -> Tensor | None:
    """(B,) True for the samples whose actions are missing; ``None`` for a batch without the flag."""
    flag = batch.get(MISSING_ACTION)
    if flag is None:
        return None
    flag = torch.as_tensor(flag)
    return flag.reshape(flag.shape[0], -1)[:, 0] > 0.5
