"""``--policy.compile_sampler``: the backbone's blocks compiled for sampling change no number, with
or without real-time chunking."""

import pytest
import torch
from helpers import observation, policy_features, tiny_policy, training_batch
from lerobot.policies.rtc.configuration_rtc import RTCConfig

from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy

pytestmark = pytest.mark.slow  # compiling takes a minute or two on a CPU


def tiny_dual(**overrides):
    i, o = policy_features()
    cfg = PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu", **overrides)
    torch.manual_seed(0)
    return PatchWAMDualPolicy(cfg)


@pytest.mark.parametrize(
    "make",
    [tiny_policy, lambda **kw: tiny_policy(prefix_conditioning="clean", **kw), tiny_dual],
    ids=["noisy", "clean", "dual"],
)
def test_compiled_sampling_gives_the_same_chunk_and_training_after_it_the_same_loss(make):
    eager, compiled = make(), make(compile_sampler=True)  # the same weights
    eager.eval(), compiled.eval()
    obs = observation()
    chunks = []
    for policy in (eager, compiled):
        torch.manual_seed(1)  # the same initial noise
        chunks.append(policy.predict_action_chunk(dict(obs)))
    blocks = compiled.model.backbone.transformer.single_transformer_blocks
    assert all(b._compiled_call_impl is not None for b in blocks)  # it really runs compiled code
    assert eager.model.backbone.transformer.single_transformer_blocks[0]._compiled_call_impl is None
    torch.testing.assert_close(chunks[1], chunks[0], rtol=1e-4, atol=1e-5)
    # real-time chunking runs the same compiled blocks (its guidance needs no graph through them)
    leftover = torch.ones(10, chunks[0].shape[-1])
    guided = []
    for policy in (eager, compiled):
        policy.config.rtc_config = RTCConfig(execution_horizon=10)
        policy.init_rtc_processor()
        torch.manual_seed(1)
        guided.append(
            policy.predict_action_chunk(dict(obs), inference_delay=3, prev_chunk_left_over=leftover)
        )
        policy.config.rtc_config = None
    torch.testing.assert_close(guided[1], guided[0], rtol=1e-4, atol=1e-5)
    assert (guided[0][:, :3] - 1).abs().mean() < (chunks[0][:, :3] - 1).abs().mean()
    # an in-training evaluation leaves the blocks compiled: training goes on through them unchanged
    eager.train(), compiled.train()
    losses = []
    for policy in (eager, compiled):
        torch.manual_seed(3)
        loss, _ = policy.forward(training_batch())
        loss.backward()
        losses.append(loss)
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-4, atol=1e-6)
    grads = [next(p.grad for p in pol.parameters() if p.grad is not None) for pol in (eager, compiled)]
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-3, atol=1e-6)
