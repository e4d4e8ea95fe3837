"""Window subsampling: one window start in N of every episode, through LeRobot's own sampler and
training function (``patchwam-train``); refused under plain ``lerobot-train``."""

import pytest
import torch
from helpers import cli, make_dataset, policy_features, tiny_train_args
from lerobot.datasets.sampler import EpisodeAwareSampler

from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError, PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
from lerobot_patchwam.training.windows import active_window_stride, strided_sampler_class, strided_windows


def test_every_nth_window_start_of_each_episode_is_kept_and_shuffled_reproducibly():
    Strided = strided_sampler_class()
    sampler = Strided([0, 10], [10, 25], stride=4, shuffle=True, seed=3)
    assert sorted(sampler.indices) == [0, 4, 8, 10, 14, 18, 22] and len(sampler) == 7
    first, again = list(iter(sampler)), list(iter(Strided([0, 10], [10, 25], stride=4, shuffle=True, seed=3)))
    assert sorted(first) == sorted(sampler.indices) and first == again
    assert list(iter(sampler)) != first  # the next epoch is another permutation (LeRobot's)
    plain = EpisodeAwareSampler([0, 10], [10, 25], drop_n_last_frames=3)
    strided = Strided([0, 10], [10, 25], drop_n_last_frames=3, stride=1)
    assert strided.indices == plain.indices  # stride 1 is LeRobot's sampler


def test_a_stride_is_refused_under_plain_lerobot_train_and_taken_inside_patchwam_train():
    i, o = policy_features()
    config = PatchWAMConfig(preset="tiny", input_features=i, output_features=o, device="cpu", window_stride=4)
    with pytest.raises(ConfigError, match="patchwam-train"):
        PatchWAMPolicy(config)
    with strided_windows(4):
        assert active_window_stride() == 4
        torch.manual_seed(0)
        PatchWAMPolicy(config)
    assert active_window_stride() == 1


@pytest.mark.slow
def test_patchwam_train_trains_on_one_window_start_in_n(tmp_path):
    data = make_dataset(tmp_path / "data", episodes=2, length=24)
    flags = tiny_train_args(data, tmp_path / "out", "--policy.window_stride=4")
    log = cli("patchwam-train", *flags).output
    assert "Window stride 4: 12 of 48 window starts kept." in log
    ckpt = tmp_path / "out" / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").is_file()
    PatchWAMPolicy.from_pretrained(
        ckpt
    )  # the checkpoint evaluates anywhere: the stride is a training option only
    plain = cli(
        "lerobot-train", *tiny_train_args(data, tmp_path / "plain", "--policy.window_stride=4"), check=False
    )
    assert plain.returncode != 0 and "patchwam-train" in plain.output


def test_a_stride_is_refused_when_lerobot_train_resumes_or_fine_tunes_and_ignored_by_evaluation(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    i, o = policy_features()
    config = PatchWAMConfig(
        preset="tiny", input_features=i, output_features=o, device="cpu", window_stride=4, push_to_hub=False
    )
    with strided_windows(4):
        torch.manual_seed(0)
        PatchWAMPolicy(config).save_pretrained(tmp_path / "ckpt")
    meta = LeRobotDatasetMetadata("local/tiny", root=make_dataset(tmp_path / "data", episodes=1, length=20))
    # lerobot-train --resume / --policy.path: a checkpoint loaded with the dataset's metadata
    with pytest.raises(ConfigError, match="patchwam-train"):
        PatchWAMPolicy.from_pretrained(tmp_path / "ckpt", config=config, dataset_meta=meta)
    with strided_windows(4):
        PatchWAMPolicy.from_pretrained(tmp_path / "ckpt", config=config, dataset_meta=meta)
    PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")  # lerobot-eval
