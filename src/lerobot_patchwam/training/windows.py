"""Window subsampling: train on one window start in N of every episode (paper Appendix E: the matched
comparison keeps 1 in 20).

LeRobot's ``lerobot-train`` builds its ``EpisodeAwareSampler`` itself, with no stride and no hook a
policy can set, so ``--policy.window_stride`` is applied by ``patchwam-train``: ``lerobot-train``'s
own training function, run with a sampler that keeps every N-th window start of each episode
(:class:`StridedEpisodeSampler`, a subclass of LeRobot's that keeps its seeded, resumable shuffle).
Under plain ``lerobot-train`` a stride above 1 is refused rather than silently ignored.
"""

from __future__ import annotations

import contextvars
import functools
import logging
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

_ACTIVE = contextvars.ContextVar("patchwam_window_stride", default=1)


def active_window_stride() -> int:
    """The stride ``patchwam-train`` applies to the sampler now (1: none, or plain lerobot-train)."""
    return _ACTIVE.get()


def strided_sampler_class():
    from lerobot.datasets.sampler import EpisodeAwareSampler

    class StridedEpisodeSampler(EpisodeAwareSampler):
        """LeRobot's episode sampler over window starts ``start, start + N, start + 2N, ...``."""

        def __init__(self, *args, stride: int = 1, **kwargs):
            super().__init__(*args, **kwargs)
            lengths = np.diff(self._cum_lengths, prepend=0)
            self._stride = stride
            all_frames = self._num_frames
            self._cum_lengths = np.cumsum(-(-lengths // stride))  # ceil: each episode keeps its first start
            self._num_frames = int(self._cum_lengths[-1])
            logging.info(
                "Window stride %d: %d of %d window starts kept.", stride, self._num_frames, all_frames
            )

        def _frame_index(self, position: int) -> int:
            episode = int(np.searchsorted(self._cum_lengths, position, side="right"))
            in_episode = position - (int(self._cum_lengths[episode - 1]) if episode > 0 else 0)
            absolute = int(self._starts[episode]) + in_episode * self._stride
            return (
                self._absolute_to_relative[absolute] if self._absolute_to_relative is not None else absolute
            )

    return StridedEpisodeSampler


@contextmanager
def strided_windows(stride: int) -> Iterator[None]:
    """``lerobot-train`` samples one window start in ``stride`` while inside."""
    import lerobot.scripts.lerobot_train as lerobot_train

    original = lerobot_train.EpisodeAwareSampler
    token = _ACTIVE.set(stride)
    if stride > 1:
        lerobot_train.EpisodeAwareSampler = functools.partial(strided_sampler_class(), stride=stride)
    try:
        yield
    finally:
        lerobot_train.EpisodeAwareSampler = original
        _ACTIVE.reset(token)
