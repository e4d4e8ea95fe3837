"""Checkpoints load strictly, say which file or key is wrong, carry their PCA codec, and refuse an
environment or a codec they were not trained with."""

import json
import shutil

import pytest
import torch
from helpers import CAM, make_dataset, observation, policy_features, tiny_policy
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_policy, make_pre_post_processors

from lerobot_patchwam.commands.fit_codec import fit_codec
from lerobot_patchwam.core.image_codecs import load_pca_codec
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy
from lerobot_patchwam.sim.envs import PatchWAMMetaworldEnvConfig


def load(path):
    """As lerobot-eval does: the policy class from config.json's type, then its weights."""
    return get_policy_class(PreTrainedConfig.from_pretrained(path).type).from_pretrained(path)


@pytest.fixture
def saved(tmp_path):
    tiny_policy().save_pretrained(tmp_path / "ckpt")
    return tmp_path / "ckpt"


def edit_config(path, **fields):
    cfg = json.loads((path / "config.json").read_text())
    cfg.update(fields)
    (path / "config.json").write_text(json.dumps(cfg))


def test_a_dual_config_beside_patchwam_weights_is_refused(saved, tmp_path):
    i, o = policy_features()
    PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu").save_pretrained(
        tmp_path / "dual"
    )
    (saved / "config.json").write_text((tmp_path / "dual" / "config.json").read_text())
    with pytest.raises(ValueError, match=r"not in the file .*`model\.expert\..*these are `patchwam` weights"):
        load(saved)


def test_patchwam_dual_weights_under_a_patchwam_config_are_refused(tmp_path):
    i, o = policy_features()
    torch.manual_seed(0)
    PatchWAMDualPolicy(
        PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu")
    ).save_pretrained(tmp_path / "dual")
    tiny_policy().config.save_pretrained(tmp_path / "patchwam")
    (tmp_path / "dual" / "config.json").write_text((tmp_path / "patchwam" / "config.json").read_text())
    with pytest.raises(ValueError, match="these are `patchwam_dual` weights"):
        load(tmp_path / "dual")


def test_an_edited_number_of_layers_is_refused_naming_the_keys(saved):
    edit_config(saved, num_layers=2)
    with pytest.raises(
        ValueError, match=r"key\(s\) of the policy are not in the file .*transformer_blocks\.1"
    ):
        load(saved)


def test_an_edited_width_is_refused(saved):
    edit_config(saved, text_width=32)
    with pytest.raises(ValueError, match=r"do not fit a `patchwam` policy .*size mismatch"):
        load(saved)


@pytest.mark.parametrize("size", [0, 100])
def test_an_empty_or_truncated_weights_file_is_named(saved, size):
    weights = saved / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:size])
    with pytest.raises(OSError, match=rf"Could not read the weights {weights}: .*truncated"):
        load(saved)


def test_a_checkpoint_on_an_env_of_another_action_size_is_refused_before_the_first_step(saved):
    # lerobot-eval: the checkpoint's config, then make_policy with the env's features
    cfg = PreTrainedConfig.from_pretrained(saved)
    cfg.pretrained_path = saved
    env = PatchWAMMetaworldEnvConfig(observation_height=32, observation_width=32)
    with pytest.raises(ValueError, match=r"`action` of shape \(14,\), .* gives `action` of shape \(4,\)"):
        make_policy(cfg, env_cfg=env)


def test_the_pca_codec_travels_with_the_checkpoint_and_another_one_is_refused(tmp_path):
    fit_codec(make_dataset(tmp_path / "data"), tmp_path / "codec", token_dim=24)
    policy = tiny_policy(image_codec="pca", vae_path=str(tmp_path / "codec"))
    fingerprint = policy.image_codec.fingerprint()
    assert policy.config.image_codec_fingerprint == fingerprint
    obs = observation()
    noise = torch.randn(2, 16 + 16, 24, generator=torch.Generator().manual_seed(0))
    expected = policy.predict_action_chunk(obs, noise=noise)
    policy.save_pretrained(tmp_path / "ckpt")
    assert (
        json.loads((tmp_path / "ckpt" / "config.json").read_text())["image_codec_fingerprint"] == fingerprint
    )
    assert load_pca_codec(str(tmp_path / "ckpt" / "image_codec")).fingerprint() == fingerprint

    # refit on other frames to the same folder: the checkpoint still loads its own codec
    fit_codec(make_dataset(tmp_path / "data2", seed=1), tmp_path / "codec", token_dim=24, overwrite=True)
    loaded = PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")
    torch.testing.assert_close(loaded.predict_action_chunk(obs, noise=noise), expected)

    # another codec in the checkpoint's folder is refused
    shutil.rmtree(tmp_path / "ckpt" / "image_codec")
    shutil.copytree(tmp_path / "codec", tmp_path / "ckpt" / "image_codec")
    with pytest.raises(ValueError, match=r"not the one this policy was trained with \(fingerprint "):
        PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")


def saved_processors(path):
    policy = tiny_policy()
    stats = {
        "observation.state": {"mean": torch.zeros(14), "std": torch.ones(14)},
        "action": {"mean": torch.zeros(14), "std": torch.ones(14)},
    }
    pre, post = make_pre_post_processors(policy.config, dataset_stats=stats)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return policy.config


def test_an_observation_of_another_state_size_is_refused_before_the_normaliser(tmp_path):
    config = saved_processors(tmp_path)
    pre, _ = make_pre_post_processors(config, pretrained_path=str(tmp_path))
    obs = observation(B=1, state_dim=14)
    assert pre(obs)["observation.state"].shape == (1, 14)
    with pytest.raises(
        ValueError, match=r"`observation.state` has 4 values, but this policy was trained with 14"
    ):
        pre(observation(B=1, state_dim=4))


def test_an_env_camera_of_another_name_gets_the_rename_map_that_fits(tmp_path):
    config = saved_processors(tmp_path)
    pre, _ = make_pre_post_processors(config, pretrained_path=str(tmp_path))
    obs = observation(B=1)
    obs["observation.image"] = obs.pop(CAM)
    with pytest.raises(
        ValueError, match=r"""--rename_map='\{"observation.image": "observation.images.top"\}'"""
    ):
        pre(obs)


def test_a_checkpoint_missing_or_damaging_its_codec_folder_is_named_before_any_refit(tmp_path):
    fit_codec(make_dataset(tmp_path / "data"), tmp_path / "codec", token_dim=24)
    tiny_policy(image_codec="pca", vae_path=str(tmp_path / "codec")).save_pretrained(tmp_path / "ckpt")
    folder = tmp_path / "ckpt" / "image_codec"
    weights = folder / "diffusion_pytorch_model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])  # an interrupted copy
    with pytest.raises(OSError, match=r"image_codec.*folder is incomplete or damaged") as damaged:
        PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")
    assert "patchwam-fit-codec" not in str(damaged.value)
    weights.unlink()
    with pytest.raises(FileNotFoundError, match=r"has no complete `image_codec/` folder") as missing:
        PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")
    assert "fit-codec" not in str(missing.value) and "--force-download" in str(missing.value)


def test_a_relative_codec_folder_means_the_training_runs_wherever_the_checkpoint_loads(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fit_codec(make_dataset(tmp_path / "data"), tmp_path / "codec", token_dim=24)
    policy = tiny_policy(image_codec="pca", vae_path="codec")
    assert policy.config.vae_path == str(tmp_path / "codec")
    policy.save_pretrained(tmp_path / "ckpt")
    monkeypatch.chdir(tmp_path / "data")
    assert PatchWAMPolicy.from_pretrained(tmp_path / "ckpt").config.vae_path == str(tmp_path / "codec")


def test_every_config_field_either_defines_the_model_or_may_change_on_load():
    from dataclasses import fields

    from lerobot_patchwam.patchwam.configuration_patchwam import RUN_FIELDS

    names = {f.name for f in fields(PatchWAMDualConfig)}  # the dual's are PatchWAM's and its own
    assert names >= RUN_FIELDS  # no stale name
    assert {
        "chunk_size",
        "attention",
        "prefix_conditioning",
        "image_size",
        "expert_width",
    } <= names - RUN_FIELDS


@pytest.mark.parametrize(
    "override",
    [{"chunk_size": 8, "n_action_steps": 8}, {"attention": "isolated"}, {"max_text_tokens": 32}],
)
def test_a_field_that_defines_the_trained_model_cannot_be_changed_on_load(saved, override):
    config = PreTrainedConfig.from_pretrained(saved)
    for name, value in override.items():
        setattr(config, name, value)  # as `--policy.path=CKPT --policy.NAME=VALUE` gives it
    name = next(iter(override))
    with pytest.raises(ValueError, match=rf"trained with other values of `{name}`.*define the trained model"):
        PatchWAMPolicy.from_pretrained(saved, config=config)


def test_inference_fields_may_change_on_load(saved):
    config = PreTrainedConfig.from_pretrained(saved)
    config.n_action_steps, config.num_inference_steps, config.time_shift = 4, 2, 3.0
    policy = PatchWAMPolicy.from_pretrained(saved, config=config)
    assert (policy.config.n_action_steps, policy.config.num_inference_steps) == (4, 2)
