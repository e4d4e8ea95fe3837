"""The example scripts run as a user would run them."""

import subprocess
import sys
from pathlib import Path

import pytest
from helpers import make_dataset, tiny_policy
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_pre_post_processors

EXAMPLES = Path(__file__).parents[1] / "examples"


@pytest.mark.slow
def test_imagine_the_future_writes_the_three_frames(tmp_path):
    data = make_dataset(tmp_path / "data", episodes=1, length=24)
    policy = tiny_policy()
    pre, post = make_pre_post_processors(
        policy.config, dataset_stats=LeRobotDatasetMetadata("local/tiny", root=data).stats
    )
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "ckpt")
    out = tmp_path / "future.png"
    proc = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "imagine_the_future.py"),
            "--checkpoint",
            str(tmp_path / "ckpt"),
            "--dataset-root",
            str(data),
            "--frame",
            "3",
            "--output",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "insert the peg" in proc.stdout and out.stat().st_size > 1000


def test_shell_examples_use_only_commands_the_package_installs():
    bin_dir = Path(sys.executable).parent
    for script in EXAMPLES.glob("*.sh"):
        text = script.read_text()
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0, script.name  # it parses
        for command in ("patchwam-record", "patchwam-fit-codec", "lerobot-train", "lerobot-eval"):
            if command in text:
                assert (bin_dir / command).exists(), (script.name, command)
        for config in ("configs/demo_drawer_open.json", "configs/paper_libero.json"):
            if config in text:
                assert (EXAMPLES.parent / config).is_file()
