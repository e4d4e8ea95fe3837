"""Training on several processes (``accelerate launch``) as the paper's Eq. 8 and 10 assume.

- :func:`step_generator`: the random draws of one training step (noise levels, noise, image
  augmentation) differ between processes. LeRobot seeds every process alike, so draws from the
  global generators would give every process the same sigmas, the same noise and the same
  augmentation: with 32 processes a step's 256 samples would share 8 noise levels.
- :func:`any_process`: a flag raised on one process is raised on all, so that they stop together
  (a process that raised alone would leave the others waiting in the next collective).
- :func:`reduce_gradients_in_fp32`: under FSDP with bf16, accelerate reduce-scatters gradients in
  bf16 and casts the root module's inputs (the batch) to bf16; the gradients are reduced in fp32
  instead, and the inputs are left as they are (the policy computes under its own autocast).

Single-process runs take the same paths with rank 0 and no collective.
"""

from __future__ import annotations

import logging

import torch
import torch.distributed as dist

# Seeds of different processes lie this far apart (the 64-bit golden ratio, an odd number).
_RANK_STRIDE = 0x9E3779B97F4A7C15


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def process_rank() -> int:
    return dist.get_rank() if is_distributed() else 0


def step_generator(device: torch.device | str) -> torch.Generator:
    """A generator on ``device`` for one training step's draws, different on every process.

    Its seed is drawn from the global CPU generator (seeded alike on every process by LeRobot, and
    saved and restored with a checkpoint's training state, so runs stay reproducible and resumable)
    and offset by the process's rank.
    """
    seed = int(torch.randint(0, 2**62, (1,)).item())
    generator = torch.Generator(device=device)
    generator.manual_seed((seed + process_rank() * _RANK_STRIDE) % 2**63)
    return generator


def any_process(flag: torch.Tensor) -> torch.Tensor:
    """``flag`` (a bool tensor) or-ed over every process; itself on a single process."""
    if not is_distributed():
        return flag
    value = flag.to(torch.int32)
    dist.all_reduce(value, op=dist.ReduceOp.MAX)
    return value.bool()


def reduce_gradients_in_fp32(state=None) -> str | None:
    """Under accelerate's FSDP with a 16-bit ``mixed_precision``: keep its parameter dtype for the
    gathered weights, but reduce gradients and keep buffers in float32 and leave the batch uncast.

    accelerate builds FSDP's mixed-precision policy from ``mixed_precision`` alone (lerobot-train
    passes the policy's ``dtype``; a config file cannot set the reduce dtype), as
    ``MixedPrecision(param_dtype=bf16, reduce_dtype=bf16, buffer_dtype=bf16)``, which FSDP also
    applies to the root module's inputs. Called while ``lerobot-train`` builds the policy, before
    ``accelerator.prepare`` wraps it (the policy is read then); ``state`` is accelerate's
    ``AcceleratorState`` (the running one by default). Returns what was set, for the log, or
    ``None`` where nothing is reduced in 16 bits (one process, DDP, CPUs, full precision).
    """
    from accelerate.state import AcceleratorState
    from accelerate.utils import DistributedType

    if state is None:
        if not AcceleratorState._shared_state:  # no Accelerator in this process
            return None
        state = AcceleratorState()
    plugin = getattr(state, "fsdp_plugin", None)
    if state.distributed_type != DistributedType.FSDP or plugin is None:
        return None
    current = plugin.mixed_precision_policy
    param_dtype = getattr(current, "param_dtype", None)
    if param_dtype in (None, torch.float32):
        return None  # full precision: nothing is reduced in 16 bits
    if plugin.fsdp_version == 1:
        from torch.distributed.fsdp import MixedPrecision

        policy = MixedPrecision(
            param_dtype=param_dtype,
            reduce_dtype=torch.float32,
            buffer_dtype=torch.float32,
            cast_root_forward_inputs=False,
        )
    else:
        from torch.distributed.fsdp import MixedPrecisionPolicy

        policy = MixedPrecisionPolicy(
            param_dtype=param_dtype, reduce_dtype=torch.float32, cast_forward_inputs=False
        )
    plugin.mixed_precision_policy = policy
    message = (
        f"FSDP: weights gathered in {param_dtype}, gradients reduced in torch.float32, "
        "the batch passed uncast (the policy computes under its own autocast)"
    )
    logging.info(message)
    return message
