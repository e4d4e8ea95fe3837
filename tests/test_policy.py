"""The PatchWAM policy through LeRobot's interfaces: loss, sampling, queue, checkpoints, errors."""

import pytest
import torch
from helpers import (
    CAM,
    observation,
    policy_features,
    save_tiny_flux2_klein,
    tiny_policy,
    training_batch,
    zero_velocity,
)
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import (
    batch_to_transition,
    policy_action_to_transition,
    transition_to_batch,
    transition_to_policy_action,
)

from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError, PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy


def test_lerobot_resolves_the_plugin_by_name():
    assert get_policy_class("patchwam") is PatchWAMPolicy


def test_forward_returns_loss_and_float_terms_and_trains_every_parameter():
    policy = tiny_policy()
    loss, info = policy.forward(training_batch())
    assert loss.ndim == 0 and set(info) == {"loss_x", "loss_u"}
    assert all(isinstance(v, float) for v in info.values())
    loss.backward()
    params = policy.get_optim_params()
    assert {id(p) for p in params} == {id(p) for p in policy.parameters()}
    assert policy.model.state_proj.weight.grad.abs().sum() > 0
    assert policy.model.backbone.transformer.x_embedder.weight.grad.abs().sum() > 0


def test_padded_action_steps_do_not_enter_the_loss():
    policy = tiny_policy()
    # A fixed velocity isolates the loss from the network: only the regression targets differ.
    policy.model.velocity = zero_velocity
    batch = training_batch()
    batch["action_is_pad"][:, 10:] = True
    torch.manual_seed(3)
    loss, info = policy.forward(batch)
    batch["action"][:, 10:] = 1e3
    torch.manual_seed(3)
    loss2, _ = policy.forward(batch)
    torch.testing.assert_close(loss2, loss)
    batch["action"][:, :10] += 1.0
    torch.manual_seed(3)
    assert policy.forward(batch)[1]["loss_u"] != info["loss_u"]


def test_learned_linear_control_trains_its_maps_from_the_codec():
    policy = tiny_policy(interface="learned_linear")
    codec = policy.model.codec
    assert {id(p) for p in codec.parameters()} <= {id(p) for p in policy.get_optim_params()}
    loss, _ = policy.forward(training_batch())
    loss.backward()
    assert codec.encoder.weight.grad.abs().sum() > 0 and codec.decoder.weight.grad.abs().sum() > 0


def test_chunk_shape_and_action_queue():
    policy = tiny_policy(n_action_steps=8)
    obs = observation()
    chunk = policy.predict_action_chunk(obs)
    assert chunk.shape == (2, 16, 14) and torch.isfinite(chunk).all()
    assert policy.last_future_tokens.shape == (2, 16, 192)
    assert policy.decode_future().shape == (2, 3, 32, 32)
    calls = []
    original = policy.predict_action_chunk
    policy.predict_action_chunk = lambda *a, **k: calls.append(1) or original(*a, **k)
    for _ in range(17):
        assert policy.select_action(obs).shape == (2, 14)
    assert len(calls) == 3  # refilled at steps 0, 8, 16
    policy.reset()
    assert len(policy._action_queue) == 0
    policy.select_action(obs)
    assert len(calls) == 4


def test_images_of_another_size_are_resized_by_the_policy():
    policy = tiny_policy()
    chunk = policy.predict_action_chunk(observation(hw=(48, 64)))
    assert chunk.shape == (2, 16, 14)


def test_task_text_changes_the_prediction():
    policy = tiny_policy()
    obs_a, obs_b = observation(tasks=["open the drawer"] * 2), observation(tasks=["close the window"] * 2)
    torch.manual_seed(0)
    a = policy.predict_action_chunk(obs_a)
    torch.manual_seed(0)
    b = policy.predict_action_chunk(obs_b)
    assert (a - b).abs().max() > 1e-4


def _save(policy, pre, post, path):
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)


def _load_processors(path):
    pre = PolicyProcessorPipeline.from_pretrained(
        path, "policy_preprocessor.json", to_transition=batch_to_transition, to_output=transition_to_batch
    )
    post = PolicyProcessorPipeline.from_pretrained(
        path,
        "policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post


def _stats(action_dim=14, state_dim=14):
    return {
        "observation.state": {"mean": torch.randn(state_dim), "std": torch.rand(state_dim) + 0.5},
        "action": {"mean": torch.randn(action_dim), "std": torch.rand(action_dim) + 0.5},
    }


def _predict(policy, pre, post, obs):
    torch.manual_seed(42)
    policy.reset()
    return post(policy.predict_action_chunk(pre(dict(obs))))


def test_checkpoint_round_trip_predicts_the_same_chunk(tmp_path):
    policy = tiny_policy()
    pre, post = make_pre_post_processors(policy.config, dataset_stats=_stats())
    with torch.no_grad():
        policy.model.state_proj.weight.add_(0.5)  # not the initialisation
    obs = observation()
    expected = _predict(policy, pre, post, obs)
    _save(policy, pre, post, tmp_path)
    loaded = PatchWAMPolicy.from_pretrained(tmp_path)
    pre2, post2 = _load_processors(tmp_path)
    torch.testing.assert_close(_predict(loaded, pre2, post2, obs), expected)
    torch.manual_seed(7)
    assert (_predict(loaded, pre2, post2, observation(seed=1)) - expected).abs().max() > 1e-4


def test_tiny_flux2_autoencoder_and_qwen3_load_through_the_real_code_path(tmp_path):
    klein = save_tiny_flux2_klein(tmp_path / "klein")
    policy = tiny_policy(
        action_dim=4,
        state_dim=3,
        image_codec="flux2_vae",
        vae_path=str(klein),
        text_encoder="qwen3",
        text_encoder_path=str(klein),
        text_layers=(1, 2),
    )
    assert policy.image_codec.downsample == 4 and policy.image_codec.token_dim == 16
    assert policy.layout.grid == (8, 8)
    # frozen encoders are neither trained nor saved
    keys = list(policy.state_dict())
    assert not any("vae" in k or "text_encoder" in k or "embed_tokens" in k for k in keys)
    loss, _ = policy.forward(
        training_batch(action_dim=4, state_dim=3, tasks=["pick up the cube", "open the drawer"])
    )
    loss.backward()
    pre, post = make_pre_post_processors(policy.config, dataset_stats=_stats(4, 3))
    obs = observation(state_dim=3, tasks=["open the drawer", "pick up the cube"])
    expected = _predict(policy, pre, post, obs)
    _save(policy, pre, post, tmp_path / "ckpt")
    loaded = PatchWAMPolicy.from_pretrained(tmp_path / "ckpt")
    torch.testing.assert_close(_predict(loaded, *_load_processors(tmp_path / "ckpt"), obs), expected)
    assert loaded.decode_future().shape == (2, 3, 32, 32)


def test_checkpoint_of_a_pretrained_backbone_does_not_refetch_it(tmp_path, monkeypatch):
    policy = tiny_policy()
    policy.config.pretrained_backbone = "black-forest-labs/FLUX.2-klein-base-4B"  # as if fine-tuned from it
    policy.save_pretrained(tmp_path)
    loaded = PatchWAMPolicy.from_pretrained(tmp_path)  # offline: would fail if it tried the Hub
    torch.testing.assert_close(loaded.model.state_proj.weight, policy.model.state_proj.weight)


# ---- bad input: clear errors before training starts ------------------------------------------
def test_paper_preset_offline_names_the_model_and_the_cpu_preset():
    i, o = policy_features()
    with pytest.raises(OSError, match=r"FLUX\.2-klein-base-4B.*--policy\.preset=cpu-small"):
        PatchWAMPolicy(PatchWAMConfig(input_features=i, output_features=o, device="cpu"))


def test_action_wider_than_token_is_refused():
    with pytest.raises(ValueError, match="A <= D"):
        tiny_policy(action_dim=20, patch_size=2)  # D = 3 * 2 * 2 = 12


def test_no_camera_is_refused():
    i, o = policy_features()
    del i[CAM]
    with pytest.raises(ValueError, match="at least one camera") as err:
        PatchWAMPolicy(PatchWAMConfig(preset="tiny", input_features=i, output_features=o, device="cpu"))
    # LeRobot refuses --rename_map for fresh training: the advice is what works, recording a camera
    assert "rename_map" not in str(err.value) and "patchwam-record" in str(err.value)


def test_untileable_image_size_is_refused():
    with pytest.raises(ValueError, match="multiples of 8"):
        tiny_policy(image_size=(30, 32))


def test_text_encoder_width_must_match_the_backbone(tmp_path):
    with pytest.raises(ValueError, match="joint_attention_dim"):
        _mismatched_text_width(tmp_path)


def _mismatched_text_width(tmp_path):
    # a pretrained backbone expecting 64-wide text, given a 32-wide text encoder
    from diffusers import Flux2Transformer2DModel

    from lerobot_patchwam.core.backbone import backbone_config

    Flux2Transformer2DModel(**backbone_config("tiny", 192, 64)).save_pretrained(tmp_path / "transformer")
    tiny_policy(pretrained_backbone=str(tmp_path), text_width=32)


def test_unknown_preset_is_refused():
    with pytest.raises(ConfigError, match=r"Unknown preset 'huge'.*cpu-small"):
        PatchWAMConfig(preset="huge")


def test_residual_future_target_is_the_change_from_the_current_frame():
    policy = tiny_policy(future_residual=True)
    policy.model.velocity = zero_velocity
    batch = training_batch()
    batch[CAM][:, 1] = batch[CAM][:, 0]  # the future equals the present
    torch.manual_seed(0)
    _, info = policy.forward(batch)
    policy_plain = tiny_policy()
    policy_plain.model.velocity = zero_velocity
    torch.manual_seed(0)
    _, info_plain = policy_plain.forward(batch)
    # with x0 = 0 the target of v_x = 0 is pure noise: loss_x ~ 1; regressing the frame itself costs more
    assert abs(info["loss_x"] - 1) < 0.1 and info_plain["loss_x"] > info["loss_x"] + 0.1
    # sampling adds the current frame back: with zero velocity and zero noise the future is x_ref
    policy.model.velocity = zero_velocity
    obs = observation()
    x_ref = policy.image_codec.encode(obs["observation.images.top"])
    policy.predict_action_chunk(obs, noise=torch.zeros(2, x_ref.shape[1] + 16, x_ref.shape[2]))
    torch.testing.assert_close(policy.last_future_tokens, x_ref)


@pytest.mark.parametrize("residual", [False, True])
def test_future_scale_scales_the_denoised_target_and_sampling_undoes_it(residual):
    policy = tiny_policy(future_residual=residual, future_scale=4.0)
    x0, x_ref = torch.randn(2, 16, 192), torch.randn(2, 16, 192)
    target = policy.model.future_target(x0, x_ref)
    torch.testing.assert_close(target, 4.0 * (x0 - x_ref if residual else x0))
    torch.testing.assert_close(policy.model.future_tokens(target, x_ref), x0)


def test_future_scale_must_be_positive():
    with pytest.raises(ConfigError, match="future_scale"):
        PatchWAMConfig(preset="tiny", future_scale=0)


def test_state_and_action_are_mean_std_by_default_and_min_max_selectable():
    from lerobot.configs import NormalizationMode

    stats = {
        "observation.state": {
            "mean": torch.zeros(14),
            "std": 2 * torch.ones(14),
            "min": -4 * torch.ones(14),
            "max": 4 * torch.ones(14),
        },
        "action": {
            "mean": torch.zeros(14),
            "std": 2 * torch.ones(14),
            "min": -4 * torch.ones(14),
            "max": 4 * torch.ones(14),
        },
    }
    obs = observation()
    obs["observation.state"] = torch.full((2, 14), 2.0)
    default = tiny_policy().config
    assert default.normalization_mapping["ACTION"] is NormalizationMode.MEAN_STD
    pre, _ = make_pre_post_processors(default, dataset_stats=stats)
    torch.testing.assert_close(pre(dict(obs))["observation.state"], torch.ones(2, 14))  # (2 - 0) / 2
    minmax = tiny_policy(
        normalization_mapping={
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    ).config
    pre, post = make_pre_post_processors(minmax, dataset_stats=stats)
    torch.testing.assert_close(pre(dict(obs))["observation.state"], torch.full((2, 14), 0.5))  # 2 in [-4, 4]
    torch.testing.assert_close(post(torch.ones(2, 14)), torch.full((2, 14), 4.0))


def test_bf16_training_keeps_fp32_master_weights_that_small_updates_still_move():
    policy = tiny_policy(dtype="bfloat16")
    weight = policy.model.backbone.transformer.x_embedder.weight
    assert weight.dtype == torch.float32
    optimizer = torch.optim.SGD(policy.get_optim_params(), lr=1e-5)
    before = weight.detach().clone()
    loss, _ = policy.forward(training_batch())
    loss.backward()
    update = -1e-5 * weight.grad
    optimizer.step()
    moved = (weight.detach() != before).float().mean()
    # the same step on weights stored in bf16 (8 bits of mantissa) would round almost all of it away
    moved_bf16 = ((before.bfloat16() + update.bfloat16()) != before.bfloat16()).float().mean()
    assert moved > 0.9 and moved_bf16 < 0.05
    # and the computation itself runs in bf16
    with policy.compute_precision():
        out = policy.model.backbone.transformer.x_embedder(torch.randn(2, 192))
    assert out.dtype == torch.bfloat16


@pytest.mark.parametrize("codec", ["patch", "learned_linear", "pca"])
def test_bf16_autocast_leaves_tokens_noise_and_targets_in_fp32(codec, tmp_path):
    # with the network replaced by a zero velocity, the loss is the regression targets' size alone:
    # it must not depend on the compute dtype (Eq. 8, 10)
    overrides = {"interface": "learned_linear"} if codec == "learned_linear" else {}
    if codec == "pca":
        from helpers import make_dataset

        from lerobot_patchwam.commands.fit_codec import fit_codec

        fit_codec(make_dataset(tmp_path / "data"), tmp_path / "codec", token_dim=24)
        overrides = {"image_codec": "pca", "vae_path": str(tmp_path / "codec")}
    policy = tiny_policy(**overrides)
    policy.model.velocity = zero_velocity

    def terms(dtype):
        policy.config.dtype = dtype
        torch.manual_seed(0)
        return policy.forward(training_batch())[1]

    fp32, bf16 = terms("float32"), terms("bfloat16")
    assert fp32.keys() == bf16.keys()
    for name in fp32:
        assert bf16[name] == pytest.approx(fp32[name], rel=1e-6), name
