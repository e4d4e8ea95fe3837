"""Training on several processes: each process draws its own noise levels, noise and augmentation
(Eq. 8 draws them per sample; LeRobot seeds every process alike), and a non-finite loss on one
process stops all of them instead of leaving the others waiting (two CPU processes, gloo); under
FSDP in bf16 the gradients are reduced in fp32."""

import json
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from helpers import BIN, CLI_ENV, free_port

WORKER = Path(__file__).parent / "distributed_worker.py"


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    out = tmp_path_factory.mktemp("ranks")
    port = free_port()  # for the two processes to meet on
    proc = subprocess.run(
        [str(BIN / "torchrun"), "--nproc_per_node=2", f"--master_port={port}", str(WORKER), str(out)],
        env=CLI_ENV,
        capture_output=True,
        text=True,
        timeout=300,  # a process left waiting for the other would hang until here
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]


@pytest.mark.slow
def test_each_process_draws_its_own_noise_levels_noise_and_augmentation(two_processes):
    rank0, rank1 = two_processes
    assert len(set(rank0["sigma"])) == 4  # per sample on one process
    assert rank0["sigma"] != rank1["sigma"]
    assert rank0["u_sigma"] != rank1["u_sigma"]
    assert rank0["x_ref"] != rank1["x_ref"]  # the same frames, augmented differently


@pytest.mark.slow
def test_a_non_finite_loss_on_one_process_stops_every_process(two_processes):
    rank0, rank1 = two_processes
    assert rank1["stopped"].startswith("The training loss is nan")
    assert rank0["stopped"].startswith("The training loss is not finite on another process")
    assert "on every process" in rank0["stopped"]


@pytest.mark.parametrize("version", [1, 2])
def test_fsdp_in_bf16_reduces_gradients_in_fp32_and_leaves_the_batch_uncast(version):
    # accelerate's own plugin, as `mixed_precision: bf16` (lerobot-train's, from the policy's dtype)
    # sets it up; FSDP itself needs GPUs (on CPUs accelerate runs the processes as DDP)
    from accelerate.utils import DistributedType, FullyShardedDataParallelPlugin

    from lerobot_patchwam.training.distributed import reduce_gradients_in_fp32

    plugin = FullyShardedDataParallelPlugin(fsdp_version=version)
    plugin.set_mixed_precision("bf16")
    assert plugin.mixed_precision_policy.reduce_dtype == torch.bfloat16  # accelerate's
    state = SimpleNamespace(distributed_type=DistributedType.FSDP, fsdp_plugin=plugin)
    assert "gradients reduced in torch.float32" in reduce_gradients_in_fp32(state)
    policy = plugin.mixed_precision_policy
    assert (policy.param_dtype, policy.reduce_dtype) == (torch.bfloat16, torch.float32)
    if version == 1:
        assert policy.buffer_dtype == torch.float32 and not policy.cast_root_forward_inputs
    assert not policy.cast_forward_inputs

    full = FullyShardedDataParallelPlugin(fsdp_version=version)  # mixed_precision: no
    assert (
        reduce_gradients_in_fp32(SimpleNamespace(distributed_type=DistributedType.FSDP, fsdp_plugin=full))
        is None
    )
    ddp = SimpleNamespace(distributed_type=DistributedType.MULTI_CPU, fsdp_plugin=None)
    assert reduce_gradients_in_fp32(ddp) is None
