"""A learning-rate schedule that decays over a wall-clock budget: ``--scheduler.type=wall_clock_cosine``.

LeRobot's schedules decay over updates. A run given a time budget instead (the CPU comparison trains
every model for the same minutes) does not know its number of updates in advance, and a schedule
set for ``--steps`` far past the budget never decays. This one rises linearly over
``num_warmup_steps`` updates, then follows a cosine from the optimizer's rate down to
``final_ratio`` times it over the first ``budget_s`` seconds after the scheduler is built, and stays
there. It multiplies each parameter group's own rate, so any LeRobot optimizer works with it.

Use it with ``--use_policy_training_preset=false`` and an explicit ``--optimizer.*`` (LeRobot
replaces the scheduler by the policy's preset otherwise)::

    lerobot-train --policy.type=act ... --use_policy_training_preset=false \\
        --optimizer.type=adamw --optimizer.lr=1e-4 --optimizer.weight_decay=1e-4 \\
        --scheduler.type=wall_clock_cosine --scheduler.num_warmup_steps=50 --scheduler.budget_s=1020

The elapsed time is kept in the scheduler's state, so ``--resume=true`` continues the decay where
the saved run left it rather than starting the clock again. It is registered when LeRobot imports
this plugin, which ``lerobot-train`` does for every policy type.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR


@LRSchedulerConfig.register_subclass("wall_clock_cosine")
@dataclass
class WallClockCosineSchedulerConfig(LRSchedulerConfig):
    """Linear warm-up over ``num_warmup_steps`` updates, then a cosine to ``final_ratio`` of the rate
    over ``budget_s`` seconds of wall clock."""

    num_warmup_steps: int = 0
    budget_s: float = 1020.0
    final_ratio: float = 0.0

    def __post_init__(self):
        if self.num_warmup_steps < 0:
            raise ValueError(f"--scheduler.num_warmup_steps must be >= 0, got {self.num_warmup_steps}.")
        if not self.budget_s > 0:
            raise ValueError(
                f"--scheduler.budget_s must be a positive number of seconds, got {self.budget_s}."
            )
        if not 0 <= self.final_ratio <= 1:
            raise ValueError(f"--scheduler.final_ratio must be in [0, 1], got {self.final_ratio}.")

    def build(self, optimizer: Optimizer, num_training_steps: int) -> WallClockCosineLR:
        return WallClockCosineLR(optimizer, self.num_warmup_steps, self.budget_s, self.final_ratio)


class WallClockCosineLR(LambdaLR):
    """``LambdaLR`` whose factor depends on the update (warm-up) and on the seconds since it was
    built (cosine); ``clock`` is injectable for tests."""

    def __init__(
        self, optimizer, warmup_steps: int, budget_s: float, final_ratio: float, clock=time.monotonic
    ):
        self.warmup_steps, self.budget_s, self.final_ratio = warmup_steps, budget_s, final_ratio
        self._clock = clock
        self._origin = clock()
        super().__init__(optimizer, self.factor)

    def elapsed_s(self) -> float:
        return self._clock() - self._origin

    def factor(self, step: int) -> float:
        warm = min(1.0, (step + 1) / (self.warmup_steps + 1)) if self.warmup_steps else 1.0
        progress = min(1.0, max(0.0, self.elapsed_s() / self.budget_s))
        cosine = 0.5 * (1 + math.cos(math.pi * progress))
        return warm * (self.final_ratio + (1 - self.final_ratio) * cosine)

    def state_dict(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in ("optimizer", "lr_lambdas", "_clock")}
        state["_origin"] = self.elapsed_s()  # saved as elapsed seconds, restored against the new clock
        return state

    def load_state_dict(self, state_dict: dict) -> None:
        state = dict(state_dict)
        elapsed = state.pop("_origin")
        self.__dict__.update(state)
        self._origin = self._clock() - elapsed
