"""The benchmark that measures whether a multi-task checkpoint's instruction reaches its actions."""

import pytest
from helpers import cli, tiny_train_args
from lerobot.envs.metaworld import TASK_DESCRIPTIONS

from benchmarks.instruction_effect import measure
from lerobot_patchwam.sim.record import record

pytestmark = pytest.mark.slow  # trains a multi-task checkpoint


def test_a_trained_multitask_checkpoint_moves_its_actions_when_told_another_task_and_one_task_is_refused(
    tmp_path,
):
    data = tmp_path / "ds"
    record("reach-v3,drawer-open-v3", data, episodes=1, image_size=32, progress=False)
    cli("lerobot-train", *tiny_train_args(data, tmp_path / "train", repo_id="local/ds"))
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"

    res = measure(ckpt, data, frames=3)
    reach, drawer = TASK_DESCRIPTIONS["reach-v3"], TASK_DESCRIPTIONS["drawer-open-v3"]
    assert list(res["tasks"]) == [reach, drawer]  # the dataset's order, each told the next one's
    assert res["tasks"][reach]["wrong_instruction"] == drawer
    assert res["tasks"][drawer]["wrong_instruction"] == reach
    for r in res["tasks"].values():
        assert r["wrong"] > 1e-4 and r["resampled"] > 1e-4  # both the text and the noise matter
        assert r["expert_own"] > 0 and r["expert_wrong"] > 0
    assert res["mean"]["wrong"] == pytest.approx(sum(r["wrong"] for r in res["tasks"].values()) / 2)

    single = tmp_path / "one_task"
    record("reach-v3", single, episodes=1, image_size=32, progress=False)
    with pytest.raises(SystemExit, match="holds one task"):
        measure(ckpt, single, frames=2)
