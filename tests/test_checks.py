"""Nothing silently wrong in training: non-finite data, losses and weights stop training with a clear
error before anything is saved; short episodes are reported and their padded future frames masked."""

import logging
from pathlib import Path

import pytest
import torch
from helpers import (
    CAM,
    lerobot_train,
    make_dataset,
    tiny_policy,
    tiny_train_args,
    training_batch,
    zero_velocity,
)
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy

from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig


def tiny_config(**overrides):
    return PatchWAMConfig(preset="tiny", device="cpu", push_to_hub=False, **overrides)


@pytest.mark.parametrize("key", ["action", "observation.state"])
def test_nan_in_a_few_values_is_refused_before_training_naming_the_feature_and_the_episode(tmp_path, key):
    root = make_dataset(tmp_path / "data", episodes=3, length=20, nan_in=(key, 1, 5))
    meta = LeRobotDatasetMetadata("local/tiny", root=root)
    with pytest.raises(ValueError, match=rf"NaN or infinite values of `{key}` in episode\(s\) 1:"):
        make_policy(tiny_config(), ds_meta=meta)


@pytest.mark.slow
def test_lerobot_train_on_nan_data_stops_before_anything_is_saved(tmp_path, monkeypatch):
    data = make_dataset(tmp_path / "data", length=20, nan_in=("action", 0, 3))
    out = tmp_path / "train"
    with pytest.raises(ValueError, match=r"`action` in episode\(s\) 0"):
        lerobot_train(monkeypatch, *tiny_train_args(data, out))
    assert not (out / "checkpoints").exists()


def test_a_clean_dataset_passes_the_checks(tmp_path):
    meta = LeRobotDatasetMetadata("local/tiny", root=make_dataset(tmp_path / "data", length=20))
    assert make_policy(tiny_config(), ds_meta=meta) is not None


def test_a_non_finite_loss_stops_training_in_forward():
    policy = tiny_policy()
    batch = training_batch()
    batch["action"][0, 3, 2] = float("nan")
    with pytest.raises(FloatingPointError, match=r"loss is nan .*loss_u=nan"):
        policy.forward(batch)


def test_weights_that_are_not_finite_are_never_saved(tmp_path):
    policy = tiny_policy()
    with torch.no_grad():
        policy.model.state_proj.weight[0, 0] = float("inf")
    with pytest.raises(FloatingPointError, match=r"model\.state_proj\.weight"):
        policy.save_pretrained(tmp_path / "ckpt")
    assert not (tmp_path / "ckpt" / "model.safetensors").exists()


def test_episodes_shorter_than_the_window_are_reported(tmp_path, caplog):
    root = make_dataset(tmp_path / "data", lengths=[24, 10, 16, 17])
    meta = LeRobotDatasetMetadata("local/tiny", root=root)
    with caplog.at_level(logging.WARNING):
        make_policy(tiny_config(), ds_meta=meta)
    message = " ".join(r.getMessage() for r in caplog.records)
    assert "2 of 4 episodes" in message and "episode(s) 1, 2" in message and "17 frames" in message


def test_the_future_frame_loss_is_masked_where_lerobot_pads_the_target(tmp_path):
    # LeRobot marks the frame H steps ahead as padding past the episode end (the key the policy reads)
    cfg = tiny_config()
    root = make_dataset(tmp_path / "data", lengths=[20])
    dataset = open_dataset(root, "local/tiny", policy_config=cfg)
    assert dataset[0][f"{CAM}_is_pad"].tolist() == [False, False]
    assert dataset[10][f"{CAM}_is_pad"].tolist() == [False, True]

    policy = tiny_policy()
    policy.model.velocity = zero_velocity  # isolates the loss from the network
    batch = training_batch()
    batch[f"{CAM}_is_pad"] = torch.tensor([[False, True], [False, False]])

    def loss_of(b):
        torch.manual_seed(3)
        return policy.forward(b)

    loss, info = loss_of(batch)
    batch[CAM][0, 1] = 1 - batch[CAM][0, 1]  # the padded target of sample 0 changes nothing
    loss2, info2 = loss_of(batch)
    torch.testing.assert_close(loss2, loss)
    assert info2["loss_x"] == info["loss_x"]
    batch[CAM][1, 1] = 1 - batch[CAM][1, 1]  # the real target of sample 1 does
    assert loss_of(batch)[1]["loss_x"] != info["loss_x"]


def test_the_future_frame_mask_survives_a_rename_map(tmp_path):
    # LeRobot's rename step renames the cameras but not their pad flags: the flags keep the dataset's
    # names, and the state's flag tells as well (every observation is loaded at [0, H])
    from lerobot.processor import RenameObservationsProcessorStep
    from lerobot.processor.converters import batch_to_transition, transition_to_batch

    cfg = tiny_config()
    root = make_dataset(tmp_path / "data", lengths=[20], cam="cam_high")
    item = open_dataset(root, "local/tiny", policy_config=cfg)[10]
    rename = RenameObservationsProcessorStep({"observation.images.cam_high": CAM})
    renamed = transition_to_batch(rename(batch_to_transition(item)))
    assert CAM in renamed and f"{CAM}_is_pad" not in renamed
    assert renamed["observation.images.cam_high_is_pad"].tolist() == [False, True]

    policy = tiny_policy()
    policy.model.velocity = zero_velocity
    for key in ("observation.images.cam_high_is_pad", "observation.state_is_pad"):  # either flag alone
        batch = {**training_batch(), key: torch.tensor([[False, True], [False, False]])}

        def loss_x(b):
            torch.manual_seed(3)
            return policy.forward(b)[1]["loss_x"]

        before = loss_x(batch)
        changed = {**batch, CAM: batch[CAM].clone()}
        changed[CAM][0, 1] = 1 - changed[CAM][0, 1]  # the padded target of sample 0 changes nothing
        assert loss_x(changed) == before
        changed[CAM][1, 1] = 1 - changed[CAM][1, 1]
        assert loss_x(changed) != before


def test_a_batch_without_pad_flags_says_so_once(caplog):
    policy = tiny_policy()
    with caplog.at_level(logging.WARNING):
        policy.forward(training_batch())
        policy.forward(training_batch())
    assert sum("no `observation.*_is_pad` flags" in r.message for r in caplog.records) == 1


@pytest.mark.slow
def test_an_output_folder_that_cannot_be_written_is_refused_before_the_first_update(tmp_path, monkeypatch):
    data = make_dataset(tmp_path / "data", length=20)
    (tmp_path / "taken").write_text("a file where the output folder's parent should be")
    out = tmp_path / "taken" / "train"
    with pytest.raises(PermissionError, match=r"output folder .*taken/train cannot be written.*--output_dir"):
        lerobot_train(monkeypatch, *tiny_train_args(data, out))


def test_the_output_folder_is_read_from_the_command_line_or_its_config_file(tmp_path):
    from lerobot_patchwam.training.checks import training_output_dir

    assert training_output_dir(["--steps=2", "--output_dir=runs/a"]) == Path("runs/a")
    assert training_output_dir(["--output_dir", "runs/b"]) == Path("runs/b")
    (tmp_path / "train.json").write_text('{"output_dir": "runs/c"}')
    assert training_output_dir([f"--config_path={tmp_path / 'train.json'}"]) == Path("runs/c")
    assert training_output_dir([]) == Path("outputs/train")  # LeRobot's default parent
