"""Several cameras in the simulators: a wrist view recorded beside the scene as LeRobot names
multi-camera data, rendered alike at evaluation, composed by PatchWAM and by the codec fit."""

import argparse

import numpy as np
import pytest
import torch
from helpers import cli, tiny_train_args

from benchmarks.libero_smoke import tiny_libero_dataset
from lerobot_patchwam.commands.fit_codec import camera_layout_arg, dataset_frames
from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.sim.envs import PatchWAMFetchEnvConfig, PatchWAMMetaworldEnvConfig
from lerobot_patchwam.sim.rendering import NamedCameras, parse_cameras

TWO = "corner2,gripperPOV"


def test_camera_names_are_checked_and_map_to_lerobots_multi_camera_keys():
    assert parse_cameras(" corner2, gripperPOV ", ("corner2", "gripperPOV"), "MetaWorld") == (
        "corner2",
        "gripperPOV",
    )
    assert parse_cameras("", ("corner2",), "MetaWorld") == ()
    with pytest.raises(ValueError, match=r"unknown wrist.*MetaWorld's cameras: corner2"):
        parse_cameras("corner2,wrist", ("corner2",), "MetaWorld")
    with pytest.raises(ValueError, match="named twice"):
        parse_cameras("corner2,corner2", ("corner2",), "MetaWorld")
    cfg = PatchWAMMetaworldEnvConfig(cameras=TWO, observation_height=32, observation_width=32)
    assert (
        cfg.features_map["pixels/gripperPOV"] == "observation.images.gripperPOV"
        and "pixels" not in cfg.features_map
    )
    assert cfg.features["pixels/corner2"].shape == (32, 32, 3) and cfg.gym_kwargs["cameras"] == TWO
    default = PatchWAMFetchEnvConfig()
    assert default.features_map["pixels"] == "observation.image" and "pixels" in default.features


@pytest.mark.slow
def test_metaworld_renders_the_scene_as_lerobot_does_and_the_gripper_view_beside_it():
    from lerobot_patchwam.sim.metaworld import CheapMetaworldEnv

    one = CheapMetaworldEnv("pick-place-v3", 32, 32)
    two = CheapMetaworldEnv("pick-place-v3", 32, 32, cameras=TWO)
    a, _ = one.reset(seed=3)
    b, _ = two.reset(seed=3)
    assert set(b["pixels"]) == {"corner2", "gripperPOV"} and b["pixels"]["gripperPOV"].shape == (32, 32, 3)
    assert two.observation_space.contains(b)
    np.testing.assert_array_equal(b["pixels"]["corner2"], a["pixels"])  # LeRobot's own corner2 image
    assert not np.array_equal(b["pixels"]["gripperPOV"], b["pixels"]["corner2"])
    np.testing.assert_array_equal(two.render(), b["pixels"]["corner2"])  # videos show the first camera
    # the other cameras' renderer has gymnasium's orientation: corner2 drawn by it, flipped as
    # LeRobot flips corner2, is LeRobot's image
    drawn = NamedCameras(32, 32).render(two._env.model, two._env.data, "corner2")
    np.testing.assert_array_equal(np.flip(drawn, (0, 1)), b["pixels"]["corner2"])
    # the gripper view moves with the gripper
    before = b["pixels"]["gripperPOV"].astype(int)
    for _ in range(10):
        b, *_ = two.step(np.array([0.0, 0.0, 1.0, 0.0], dtype=np.float32))
    assert np.abs(b["pixels"]["gripperPOV"].astype(int) - before).mean() > 1
    one.close(), two.close()


def test_the_codec_fits_frames_composed_in_the_policys_camera_layout(tmp_path):
    data = tiny_libero_dataset(tmp_path / "data", episodes=1, length=3)
    ds = open_dataset(data)
    image, image2 = ds.meta.camera_keys
    # LIBERO's layout in the paper: the agent view beside the wrist view, each at full size
    frames = dataset_frames(data, image_size=(64, 128), camera_layout=[[image, image2]])
    assert frames.shape == (3, 3, 64, 128)
    assert torch.equal(frames[0, :, :, :64], ds[0][image]) and torch.equal(
        frames[0, :, :, 64:], ds[0][image2]
    )
    # by default the first camera over the others
    assert dataset_frames(data, image_size=(64, 32)).shape == (3, 3, 64, 32)
    # the policy's rule: a layout may leave a camera out (the policy does not compose it) ...
    one = dataset_frames(data, camera_layout=[[image2]])
    assert one.shape == (3, 3, 64, 64) and torch.equal(one[0], ds[0][image2])
    # ... but names no camera the dataset lacks
    with pytest.raises(ValueError, match=r"names cameras \['wrist'\] that are not among"):
        dataset_frames(data, image_size=(64, 64), camera_layout=[[image, "wrist"]])
    assert camera_layout_arg('[["a", "b"]]') == [["a", "b"]]
    for bad in ('["a", "b"]', "[[]]", "[[1]]", "not json"):
        with pytest.raises(argparse.ArgumentTypeError, match="is not a camera layout"):
            camera_layout_arg(bad)


@pytest.mark.slow
def test_two_cameras_record_train_and_evaluate_through_the_real_clis(tmp_path):
    data = tmp_path / "data"
    cli(
        "patchwam-record",
        *("--task", "reach-v3", "--episodes", "2", "--image-size", "32", "--max-steps", "30"),
        *("--keep-failures", "--cameras", TWO, "--root", str(data)),
    )
    ds = open_dataset(data)
    assert ds.meta.camera_keys == ["observation.images.corner2", "observation.images.gripperPOV"]
    # the codec's frames are composed as the policy composes them: the scene over the wrist view
    frames = dataset_frames(data, image_size=(48, 32), row_heights=[32, 16])
    assert frames.shape[-2:] == (48, 32)
    scene = ds[0]["observation.images.corner2"]
    assert torch.allclose(frames[0, :, :32], scene, atol=1e-6)
    codec = tmp_path / "codec"
    cli(
        "patchwam-fit-codec",
        "--dataset-root",
        str(data),
        "--output",
        str(codec),
        "--image-size",
        "48",
        "32",
        "--row-heights",
        "32",
        "16",
    )

    cli(
        "lerobot-train",
        *tiny_train_args(data, tmp_path / "train", repo_id="local/x"),
        "--policy.image_codec=pca",
        f"--policy.vae_path={codec}",
        "--policy.image_size=[48,32]",
        "--policy.camera_row_heights=[32,16]",
    )
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    cli(
        "lerobot-eval",
        f"--policy.path={ckpt}",
        "--env.type=patchwam_metaworld",
        "--env.task=reach-v3",
        f"--env.cameras={TWO}",
        "--env.observation_height=32",
        "--env.observation_width=32",
        "--env.episode_length=5",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}",
    )
    assert (tmp_path / "eval" / "eval_info.json").exists()
    # the world model is scored on the composed frame and on each view
    from lerobot_patchwam.world_model.scoring import future_frame_metrics

    wm = future_frame_metrics(ckpt, data, stride=4)
    assert set(wm["views"]) == set(ds.meta.camera_keys) and wm["windows"] > 0
    for scores in (wm, *wm["views"].values()):
        assert np.isfinite(scores["sampled_psnr"]) and np.isfinite(scores["copy_ssim"])
