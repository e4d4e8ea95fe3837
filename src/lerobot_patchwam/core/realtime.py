"""Real-time chunking (RTC) inside PatchWAM's Euler solver, through LeRobot's ``RTCProcessor``.

While a robot executes the end of the previous chunk, the next one is being computed; RTC
(Black et al., 2025) steers the new chunk's first actions toward the ones the robot will execute
meanwhile (LeRobot's ``prev_chunk_left_over``) by guiding each solver step's velocity. LeRobot's
``RTCProcessor.denoise_step`` does the guidance; this module calls it from PatchWAM's own solver
loop, whose schedule is the shifted one of Eq. 9 (LeRobot's ``euler_integrate`` steps uniformly),
so the noise level handed to it is the step's ``sigma_k``. The conventions agree: LeRobot's
``x_t = t eps + (1 - t) x0`` and ``v = eps - x0`` are PatchWAM's Eq. 8 with ``t = sigma``.

Only the action tokens are guided. The leftover enters in the space the solver denoises: through
the Action-as-Patch codec for ``patchwam`` (repeat and pad, scaled by alpha), as normalised actions
for the dual-expert control's expert. The future frame is denoised as without RTC, jointly with the
guided actions.

LeRobot's processor treats the velocity as a constant of ``x_t`` (it sets ``requires_grad`` on
``x_t`` after computing ``v_t``, so its correction is the weighted error of the clean estimate, with
no pass back through the network). The network therefore runs without an autograd graph here, at
the cost of a plain step; ``tests/test_realtime.py`` pins that behaviour of LeRobot's processor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from torch import Tensor

Velocity = Callable[[list[Tensor], Tensor], list[Tensor]]


@dataclass
class ChunkGuidance:
    """What one RTC chunk is guided by: LeRobot's processor and the previous chunk's leftover.

    ``leftover`` is already in the solver's space: (B, T, D) tokens for ``patchwam``, (B, T, A)
    actions for the dual-expert control, with ``T <= chunk_size``.
    """

    processor: RTCProcessor
    leftover: Tensor
    inference_delay: int
    execution_horizon: int | None = None

    def guide(self, velocity: Velocity) -> Velocity:
        """``velocity`` with its last group (the actions) passed through ``denoise_step``."""

        def guided(z: list[Tensor], sigma: Tensor) -> list[Tensor]:
            others: list[Tensor] = []

            def action_velocity(u: Tensor) -> Tensor:
                with torch.no_grad():
                    v = velocity([*z[:-1], u], sigma)
                others[:] = v[:-1]  # the future frame's velocity from the same pass
                return v[-1].float()

            v_u = self.processor.denoise_step(
                x_t=z[-1],
                prev_chunk_left_over=self.leftover,
                inference_delay=self.inference_delay,
                time=float(sigma[0]),
                original_denoise_step_partial=action_velocity,
                execution_horizon=self.execution_horizon,
            )
            return [*others, v_u.detach()]

        return guided


def leftover_actions(leftover: Tensor, batch_size: int, chunk_size: int, action_dim: int) -> Tensor:
    """``prev_chunk_left_over`` as (B, T, A) float32, checked against the policy's chunk.

    LeRobot's RTC engine passes (T, A) normalised actions (the unexecuted rest of the last chunk,
    padded or cut to the execution horizon); a batch of them is (B, T, A).
    """
    if leftover.ndim == 2:
        leftover = leftover.unsqueeze(0)
    if leftover.ndim != 3:
        raise ValueError(
            "`prev_chunk_left_over` must be (T, A) or (B, T, A) normalised actions (the unexecuted "
            f"rest of the previous chunk), got shape {tuple(leftover.shape)}."
        )
    if leftover.shape[0] == 1 and batch_size > 1:
        leftover = leftover.expand(batch_size, -1, -1)
    B, T, A = leftover.shape
    if batch_size != B or action_dim != A or not 0 < T <= chunk_size:
        raise ValueError(
            f"`prev_chunk_left_over` has shape {(B, T, A)}, but this policy predicts {batch_size} "
            f"chunk(s) of at most {chunk_size} steps of {action_dim}-d actions: pass the previous "
            "chunk's unexecuted normalised actions (before the postprocessor), as LeRobot's RTC "
            "engine does."
        )
    return leftover.float()
