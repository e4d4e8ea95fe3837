"""``--policy.compile_sampler``: the backbone's blocks compiled for sampling change no number."""

import pytest
import torch
from helpers import observation, tiny_policy, training_batch


@pytest.mark.slow  # compiling takes a minute or two on a CPU
@pytest.mark.parametrize("mode", ["noisy", "clean"])
def test_compiled_sampling_gives_the_same_chunk_and_training_after_it_the_same_loss(mode):
    eager = tiny_policy(prefix_conditioning=mode)
    compiled = tiny_policy(prefix_conditioning=mode, compile_sampler=True)  # the same weights
    eager.eval(), compiled.eval()
    obs = observation()
    x_ref = eager.image_codec.encode(obs["observation.images.top"])
    noise = torch.randn(2, x_ref.shape[1] + eager.config.chunk_size, x_ref.shape[2])
    want = eager.predict_action_chunk(dict(obs), noise=noise.clone())
    got = compiled.predict_action_chunk(dict(obs), noise=noise.clone())
    blocks = compiled.model.backbone.transformer.single_transformer_blocks
    assert all(b._compiled_call_impl is not None for b in blocks)  # it really runs compiled code
    assert eager.model.backbone.transformer.single_transformer_blocks[0]._compiled_call_impl is None
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)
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
