"""Multi-process training through LeRobot's accelerate path with the project's FSDP configuration,
at tiny scale on the CPU: two processes train, and the checkpoint they save is whole. On CPUs
accelerate runs the processes as DDP over gloo whatever the file's ``distributed_type`` (it shards
with FSDP on GPUs only), so this checks the launch path and the checkpoint, not the sharding."""

from pathlib import Path

import pytest
import torch
import yaml
from helpers import BIN, cli, make_dataset, observation, tiny_policy, tiny_train_args

pytestmark = pytest.mark.slow  # runs the real CLIs

ROOT = Path(__file__).resolve().parents[1]


def test_two_fsdp_processes_train_and_save_a_whole_checkpoint(tmp_path):
    config = yaml.safe_load((ROOT / "configs" / "accelerate_fsdp.yaml").read_text())
    assert config["distributed_type"] == "FSDP" and config["mixed_precision"] == "bf16"
    # on a CPU: gloo processes, and no module-state broadcast (accelerate supports it on GPUs only)
    config.update(use_cpu=True, num_processes=2)
    config["fsdp_config"]["fsdp_sync_module_states"] = False
    (tmp_path / "fsdp.yaml").write_text(yaml.safe_dump(config))
    data = make_dataset(tmp_path / "data", episodes=2, length=24)
    out = tmp_path / "out"
    flags = tiny_train_args(data, out)
    proc = cli(
        "accelerate",
        "launch",
        "--config_file",
        str(tmp_path / "fsdp.yaml"),
        str(BIN / "lerobot-train"),
        *flags,
        check=False,
    )
    log = proc.output
    assert proc.returncode == 0, log[-4000:]
    assert "effective batch size: 4" in log  # two processes of batch 2
    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    policy = PatchWAMPolicy.from_pretrained(
        out / "checkpoints" / "last" / "pretrained_model"
    )  # strict: whole
    assert sum(p.numel() for p in policy.parameters()) == sum(p.numel() for p in tiny_policy().parameters())
    assert torch.isfinite(policy.predict_action_chunk(observation())).all()
