"""``--policy.prefix_conditioning=clean``: the prefix modulated at noise level 0, cached at inference.

The cached path (the prefix once, then the noisy tokens alone against its keys and values) must
equal the uncached forward of the same mode; the uncached forward must be FLUX.2's own forward
wherever the two modes agree (sigma = 0).
"""

import pytest
import torch
from helpers import chunk_noise, observation, tiny_policy

from lerobot_patchwam.core.flow import euler_solve

TASKS = ["pick up the cube", "open the drawer and then close it again"]  # padded text of two lengths


def prefix(policy, seed=0):
    text, mask, x_ref, _ = policy._prefix(observation(tasks=TASKS, seed=seed))
    return text, mask, x_ref


def noisy_tokens(policy, x_ref, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(x_ref.shape, generator=g), torch.randn(
        2, 16, policy.image_codec.token_dim, generator=g
    )


@torch.no_grad()
@pytest.mark.parametrize("attention", ["joint", "isolated"])
@pytest.mark.parametrize("sigma", [0.05, 0.5, 1.0])
def test_cached_velocity_equals_the_uncached_forward(attention, sigma):
    policy = tiny_policy(prefix_conditioning="clean", attention=attention).eval()
    m = policy.model
    text, mask, x_ref = prefix(policy)
    x, u = noisy_tokens(policy, x_ref)
    s = torch.tensor([sigma, 0.3])  # one noise level per sample
    v_x, v_u = m.velocity(text, mask, x_ref, x, u, s, s)
    P = m.layout.x_ref.stop
    recorded = m.backbone.record_prefix(text, x_ref, mask[:, :, :P, :P])
    c_x, c_u = m.cached_velocity(recorded, mask, x, u, s)
    torch.testing.assert_close(c_x, v_x, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(c_u, v_u, rtol=1e-5, atol=1e-5)


@torch.no_grad()
def test_at_noise_level_zero_the_clean_forward_is_flux2s_own():
    """Where both modes modulate every token alike (sigma = 0), the per-token forward must give what
    diffusers' unchanged forward gives: the same modules in the same order."""
    clean = tiny_policy(prefix_conditioning="clean").eval()
    noisy = tiny_policy().eval()  # same seed: the same weights
    text, mask, x_ref = prefix(clean)
    x, u = noisy_tokens(clean, x_ref)
    zero = torch.zeros(2)
    for a, b in zip(
        clean.model.velocity(text, mask, x_ref, x, u, zero),
        noisy.model.velocity(text, mask, x_ref, x, u, zero),
    ):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    half = torch.full((2,), 0.5)  # and at sigma > 0 the modes differ: the switch does something
    assert (
        clean.model.velocity(text, mask, x_ref, x, u, half)[1]
        - noisy.model.velocity(text, mask, x_ref, x, u, half)[1]
    ).abs().max() > 1e-4


@torch.no_grad()
def test_the_prefix_keys_and_values_do_not_depend_on_the_noise_level_or_the_noisy_tokens():
    from lerobot_patchwam.core.attention import PrefixRecorder

    policy = tiny_policy(prefix_conditioning="clean").eval()
    text, mask, x_ref = prefix(policy)
    P = policy.layout.x_ref.stop
    runs = []
    for sigma, seed in ((0.1, 0), (0.9, 1)):
        x, u = noisy_tokens(policy, x_ref, seed)
        recorder = PrefixRecorder()
        stream = torch.cat([x_ref, x, u], 1)
        policy.model.backbone(text, stream, torch.full((2,), sigma), mask, joint=recorder, clean_prefix=True)
        runs.append({layer: (k[:, :P], v[:, :P]) for layer, (k, v) in recorder.kv.items()})
    assert set(runs[0]) == {("double", 0), ("single", 0)}
    for layer in runs[0]:
        for a, b in zip(runs[0][layer], runs[1][layer]):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)


@torch.no_grad()
def test_the_cached_sampler_equals_euler_on_the_uncached_velocity():
    policy = tiny_policy(prefix_conditioning="clean", num_inference_steps=3).eval()
    obs = observation(tasks=TASKS)
    text, mask, x_ref, _ = policy._prefix(obs)
    n, D = policy.layout.num_frame_tokens, policy.image_codec.token_dim
    noise = torch.randn(2, n + 16, D, generator=torch.Generator().manual_seed(5))
    chunk = policy.predict_action_chunk(obs, noise=noise)
    m = policy.model
    x, u = euler_solve(
        lambda z, s: m.velocity(text, mask, x_ref, z[0], z[1], s, s),
        [noise[:, :n], noise[:, n:]],
        3,
        policy.config.time_shift,
    )
    torch.testing.assert_close(chunk, m.decode_actions(u), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(policy.last_future_tokens, m.future_tokens(x, x_ref), rtol=1e-4, atol=1e-5)


def test_the_clean_forward_trains_with_gradient_checkpointing_alike():
    from helpers import training_batch

    grads = []
    for checkpointing in (False, True):
        policy = tiny_policy(prefix_conditioning="clean")
        if checkpointing:
            policy.model.backbone.transformer.enable_gradient_checkpointing()
        torch.manual_seed(0)
        loss, _ = policy.forward(training_batch())
        loss.backward()
        grads.append((loss.detach(), policy.model.backbone.transformer.x_embedder.weight.grad.clone()))
    torch.testing.assert_close(grads[0][0], grads[1][0])
    torch.testing.assert_close(grads[0][1], grads[1][1], rtol=1e-5, atol=1e-6)


def test_a_checkpoint_records_its_mode(tmp_path):
    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    tiny_policy(prefix_conditioning="clean").save_pretrained(tmp_path)
    assert PatchWAMPolicy.from_pretrained(tmp_path).config.prefix_conditioning == "clean"


def test_an_unknown_mode_is_refused():
    from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError, PatchWAMConfig

    with pytest.raises(ConfigError, match="prefix_conditioning"):
        PatchWAMConfig(preset="tiny", prefix_conditioning="frozen")


@torch.no_grad()
def test_the_cached_attention_honours_set_attention_backend(monkeypatch):
    from lerobot_patchwam.core import attention

    policy = tiny_policy(prefix_conditioning="clean", num_inference_steps=2).eval()
    policy.model.backbone.transformer.set_attention_backend("_native_math")
    seen = []
    real = attention.dispatch_attention_fn

    def recording(*args, backend=None, **kwargs):
        seen.append(backend)
        return real(*args, backend=backend, **kwargs)

    monkeypatch.setattr(attention, "dispatch_attention_fn", recording)
    policy.predict_action_chunk(observation(tasks=TASKS))
    assert seen and {str(b) for b in seen} == {"AttentionBackendName._NATIVE_MATH"}


@torch.no_grad()
@pytest.mark.parametrize("mode", ["noisy", "clean"])
def test_flex_attention_gives_the_same_chunk_as_the_default_backend(mode):
    """diffusers' flex backend turns the layout's boolean mask (padded text of two lengths) into a
    block mask; the chunk must not change (benchmarks/chunk_latency.py times it)."""
    policy = tiny_policy(prefix_conditioning=mode, num_inference_steps=2).eval()
    obs = observation(tasks=TASKS)
    noise = chunk_noise(policy, obs, seed=3)
    ref = policy.predict_action_chunk(obs, noise=noise.clone())
    policy.model.backbone.transformer.set_attention_backend("flex")
    torch.testing.assert_close(policy.predict_action_chunk(obs, noise=noise.clone()), ref)
