"""Action-free episodes: video with no action labels, marked so that PatchWAM learns its future frame
from them and nothing from their actions.

LeRobot has no notion of a missing action: its dataset pads the actions that fall past an episode's
end (``action_is_pad``), and its processors carry every batch key whose name contains ``_is_pad``
to the policy while dropping keys they do not know. An action-free frame is therefore stored with a
placeholder action (zeros of the action's shape) and a per-frame flag ``missing_action_is_pad``
(1.0 where the action is missing; :mod:`lerobot_patchwam.core.missing_actions`): a LeRobot padding
flag for the whole window.

PatchWAM treats a window whose actions are all padding as action-free (``PatchWAMModel.loss``): the
action term is dropped and the action tokens enter the backbone as pure noise (noise level 1), so
the future frame is learned as the video's own continuation, with no fake action to lean on. ACT and
Diffusion Policy know nothing of the flag: trained on a dataset with action-free episodes they
would learn the placeholder, so give them the labelled episodes only.

LeRobot computes a dataset's statistics over all its frames, placeholders included; a dataset that
mixes labelled and action-free episodes keeps action statistics computed over its labelled frames
only (:func:`write_labelled_action_stats`, which ``patchwam-mix`` applies). The per-episode
statistics in the episode metadata stay LeRobot's, so a dataset re-merged by another tool needs its
action statistics written again.
"""

from __future__ import annotations

import numpy as np
from lerobot.utils.constants import ACTION

from ..core.missing_actions import MISSING_ACTION

MISSING_ACTION_FEATURE = {"dtype": "float32", "shape": (1,), "names": None}


def action_free_frame(frame: dict, action_shape: tuple[int, ...]) -> dict:
    """``frame`` with its action replaced by the placeholder and marked missing."""
    return frame | {
        ACTION: np.zeros(action_shape, dtype=np.float32),
        MISSING_ACTION: np.ones(1, dtype=np.float32),
    }


def labelled_action_stats(actions: np.ndarray, action_feature: dict) -> dict[str, np.ndarray]:
    """LeRobot's statistics (min, max, mean, std, count, quantiles) of the labelled actions (N, A)."""
    from lerobot.datasets.compute_stats import compute_episode_stats  # the policy imports this module

    if len(actions) == 0:
        raise ValueError(
            "The dataset has no labelled frame (every action is missing): there are no action "
            "statistics to normalise with. Mix it with a dataset that has actions (`patchwam-mix`)."
        )
    return compute_episode_stats({ACTION: np.asarray(actions)}, {ACTION: action_feature})[ACTION]


def write_labelled_action_stats(dataset, actions: np.ndarray) -> None:
    """Replace ``dataset``'s action statistics (``meta/stats.json`` and ``dataset.meta.stats``) with
    those of ``actions``, its labelled frames' actions."""
    from lerobot.datasets.io_utils import write_stats

    meta = dataset.meta
    stats = dict(meta.stats or {})
    stats[ACTION] = labelled_action_stats(actions, meta.features[ACTION])
    write_stats(stats, meta.root)
    meta.stats = stats
