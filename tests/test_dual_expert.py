"""The dual-expert control: shared code, ImageWAM visibility, cached-prefix inference, checkpoints."""

import pytest
import torch
from helpers import observation, policy_features, training_batch

from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError, PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMModel, PatchWAMPolicy
from lerobot_patchwam.patchwam_dual.action_expert import ActionExpert
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy


def dual_policy(**overrides):
    i, o = policy_features()
    torch.manual_seed(0)
    return PatchWAMDualPolicy(
        PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu", **overrides)
    )


def test_dual_shares_patchwam_code_except_the_action_path():
    policy = dual_policy()
    model = policy.model
    assert isinstance(model, PatchWAMModel)
    for name in ("loss", "text_block", "_initial_noise"):
        assert getattr(type(model), name) is getattr(PatchWAMModel, name)
    assert not hasattr(model, "codec")
    # the expert's attention has the backbone's heads and head width
    t = model.backbone.transformer.config
    blk = model.expert.double_blocks[0].attn
    assert (blk.heads, blk.head_dim) == (t.num_attention_heads, t.attention_head_dim)
    assert (
        len(model.expert.double_blocks) == t.num_layers
        and len(model.expert.single_blocks) == t.num_single_layers
    )


def _prefix(policy, tasks=("pick up the cube", "open the drawer now please")):
    return policy._prefix(observation(tasks=list(tasks)))[:3]  # text block, mask, x_ref


@torch.no_grad()
@pytest.mark.parametrize("sigma_x", [0.0, 0.3, 0.7, 1.0])
def test_training_forward_and_cached_inference_give_the_same_action_velocity(sigma_x):
    """The expert is trained against the prefix keys and values it meets at inference: the prefix
    is modulated with noise level 0 in both, whatever the future frame's sigma_x."""
    policy = dual_policy()
    m = policy.model
    text, mask, x_ref = _prefix(policy)  # two instructions of different lengths: padded text
    u, sigma_u = torch.randn(2, 16, 14), torch.rand(2)
    x = torch.randn_like(x_ref)
    _, v_train = m.velocity(text, mask, x_ref, x, u, torch.full((2,), sigma_x), sigma_u)
    v_cached = m.cached_action_velocity(m.cache_prefix(text, mask, x_ref), mask, u, sigma_u)
    torch.testing.assert_close(v_cached, v_train, rtol=1e-5, atol=1e-5)


@torch.no_grad()
def test_the_sampler_runs_the_expert_against_the_cached_prefix():
    policy = dual_policy()
    torch.manual_seed(1)
    chunk = policy.predict_action_chunk(observation())
    assert chunk.shape == (2, 16, 14) and torch.isfinite(chunk).all() and policy.last_future_tokens is None


def test_dual_refuses_a_noisy_prefix():
    with pytest.raises(ConfigError, match="clean"):
        PatchWAMDualConfig(preset="tiny", prefix_conditioning="noisy")


@torch.no_grad()
def test_future_frame_and_actions_do_not_see_each_other():
    m = dual_policy().model
    text, mask, x_ref = _prefix(dual_policy())
    x, u, sx, su = torch.randn_like(x_ref), torch.randn(2, 16, 14), torch.rand(2), torch.rand(2)
    v_x, v_u = m.velocity(text, mask, x_ref, x, u, sx, su)
    v_x2, v_u2 = m.velocity(text, mask, x_ref, x + 3, u, sx, su)
    torch.testing.assert_close(v_u2, v_u, rtol=0, atol=1e-6)
    assert (v_x2 - v_x).abs().max() > 1e-3
    v_x3, _ = m.velocity(text, mask, x_ref, x, u + 3, sx, su)
    torch.testing.assert_close(v_x3, v_x, rtol=0, atol=1e-6)
    _, v_u4 = m.velocity(text, mask, x_ref, x, u, sx, torch.rand(2))  # the expert has its own noise level
    assert (v_u4 - v_u).abs().max() > 1e-4


def test_training_draws_independent_noise_levels_and_trains_the_expert():
    policy = dual_policy()
    sx, su = policy.model.noise_levels(512, torch.Generator().manual_seed(0))
    assert (sx - su).abs().mean() > 0.05
    loss, info = policy.forward(training_batch())
    loss.backward()
    assert set(info) == {"loss_x", "loss_u"}
    assert policy.model.expert.action_embedder.weight.grad.abs().sum() > 0
    assert policy.model.backbone.transformer.x_embedder.weight.grad.abs().sum() > 0


def test_paper_size_expert_parameter_count():
    with torch.device("meta"):
        expert = ActionExpert(14, 1024, 5, 20, 24, 128, mlp_ratio=PatchWAMDualConfig.expert_mlp_ratio)
    assert sum(p.numel() for p in expert.parameters()) == 642_026_766  # the paper counts 0.64 B


def test_a_checkpoint_of_one_type_given_to_the_other_is_refused(tmp_path):
    dual = dual_policy()
    dual.save_pretrained(tmp_path / "dual")
    with pytest.raises(TypeError, match="patchwam_dual"):
        PatchWAMPolicy.from_pretrained(tmp_path / "dual")
    i, o = policy_features()
    PatchWAMPolicy(
        PatchWAMConfig(preset="tiny", input_features=i, output_features=o, device="cpu")
    ).save_pretrained(tmp_path / "patch")
    with pytest.raises(TypeError, match="`patchwam`"):
        PatchWAMDualPolicy.from_pretrained(tmp_path / "patch")
    loaded = PatchWAMDualPolicy.from_pretrained(tmp_path / "dual")
    torch.testing.assert_close(
        loaded.model.expert.action_readout.weight, dual.model.expert.action_readout.weight
    )


def test_dual_rejects_joint_attention():
    with pytest.raises(ConfigError, match="isolated"):
        PatchWAMDualConfig(preset="tiny", attention="joint")
