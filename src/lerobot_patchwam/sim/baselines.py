"""What a task gives for nothing: the success of a policy that never moves.

A success rate means little until it is set beside this floor. In Fetch pick-and-place, for example,
some seeds place the object within the success radius of its goal, so a policy that does nothing
succeeds there.
"""

from __future__ import annotations

import numpy as np

from .tasks import make_expert_env


def zero_action_success(
    task: str, image_size: int, episodes: int, start_seed: int, episode_length: int
) -> float:
    """Success rate of the zero action on the seeds ``lerobot-eval`` uses (``start_seed``,
    ``start_seed + 1``, ...), in the env its ``patchwam_metaworld`` / ``patchwam_fetch`` env types build,
    for at most ``episode_length`` steps an episode."""
    env, _ = make_expert_env(task, image_size, max_episode_steps=episode_length)
    wins = 0
    try:
        for ep in range(episodes):
            env.reset(seed=start_seed + ep)
            for _ in range(episode_length):
                _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
                if info.get("is_success") or terminated or truncated:
                    break
            wins += bool(info.get("is_success"))
    finally:
        env.close()
    return wins / episodes
