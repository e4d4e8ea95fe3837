"""Real-time chunking (``core/realtime.py``) through LeRobot's ``RTCProcessor``, for both policy types."""

import pytest
import torch
from helpers import CAM, observation, policy_features, tiny_policy
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from lerobot.rollout.inference.rtc import supports_rtc_inference

from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy

DELAY, HORIZON = 4, 10


def tiny_dual(**overrides):
    i, o = policy_features()
    cfg = PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu", **overrides)
    torch.manual_seed(0)
    return PatchWAMDualPolicy(cfg)


MAKERS = {
    "noisy": tiny_policy,
    "clean": lambda **kw: tiny_policy(prefix_conditioning="clean", **kw),
    "dual": tiny_dual,
}


def noise_for(policy, obs, seed=0):
    """The initial noise of one chunk in the solver's space (frame tokens then actions; the dual
    control's expert denoises actions alone)."""
    B, H = obs[CAM].shape[0], policy.config.chunk_size
    width = policy.model.action_noise_shape(B)[-1]
    n = 0 if isinstance(policy, PatchWAMDualPolicy) else policy.image_codec.encode(obs[CAM]).shape[1]
    return torch.randn((B, n + H, width), generator=torch.Generator().manual_seed(seed))


def with_rtc(policy, **rtc):
    policy.config.rtc_config = RTCConfig(execution_horizon=HORIZON, **rtc)
    policy.init_rtc_processor()
    return policy


@pytest.fixture(params=list(MAKERS), scope="module")
def policy(request):
    return MAKERS[request.param]().eval()


def test_lerobot_sees_rtc_support(policy):
    assert supports_rtc_inference(policy)  # what `lerobot-rollout --inference.type=rtc` checks


def test_without_a_leftover_or_with_rtc_disabled_the_chunk_is_unchanged(policy):
    obs = observation(B=1)
    noise = noise_for(policy, obs)
    policy.config.rtc_config = None
    policy.init_rtc_processor()
    plain = policy.predict_action_chunk(dict(obs), noise=noise)
    first = with_rtc(policy).predict_action_chunk(dict(obs), noise=noise, inference_delay=DELAY)
    leftover = torch.ones(HORIZON, plain.shape[-1])
    disabled = with_rtc(policy, enabled=False).predict_action_chunk(
        dict(obs), noise=noise, inference_delay=DELAY, prev_chunk_left_over=leftover
    )
    assert torch.equal(first, plain)
    assert torch.equal(disabled, plain)


def test_the_leftover_pulls_the_delayed_actions_toward_it_more_with_more_guidance(policy):
    obs = observation(B=1)
    noise = noise_for(policy, obs)
    policy.config.rtc_config = None
    plain = policy.predict_action_chunk(dict(obs), noise=noise)[0]
    leftover = torch.full((HORIZON, plain.shape[-1]), 1.5)
    gaps = []
    for weight in (1.0, 3.0, 10.0):
        guided = with_rtc(policy, max_guidance_weight=weight).predict_action_chunk(
            dict(obs), noise=noise, inference_delay=DELAY, prev_chunk_left_over=leftover
        )[0]
        gaps.append((guided[:DELAY] - 1.5).abs().mean().item())
        # past the execution horizon nothing is guided: the chunk stays near the unguided one
        assert (guided[HORIZON:] - plain[HORIZON:]).abs().mean() < 0.2 * (plain[:DELAY] - 1.5).abs().mean()
    assert gaps[0] < (plain[:DELAY] - 1.5).abs().mean().item()
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 0.1


def test_the_future_frame_still_decodes_under_rtc():
    policy = with_rtc(tiny_policy().eval())
    obs = observation(B=2)
    leftover = torch.zeros(2, HORIZON, 14)
    chunk = policy.predict_action_chunk(dict(obs), inference_delay=2, prev_chunk_left_over=leftover)
    frame = policy.decode_future()
    assert chunk.shape == (2, 16, 14) and torch.isfinite(chunk).all()
    assert frame.shape == (2, 3, 32, 32) and frame.min() >= 0 and frame.max() <= 1


def test_bad_rtc_calls_are_refused_clearly():
    policy = tiny_policy().eval()
    obs = observation(B=1)
    with pytest.raises(ValueError, match="real-time chunking is not configured"):
        policy.predict_action_chunk(dict(obs), inference_delay=1, prev_chunk_left_over=torch.zeros(4, 14))
    with_rtc(policy)
    with pytest.raises(ValueError, match=r"at most 16 steps of 14-d actions"):
        policy.predict_action_chunk(dict(obs), inference_delay=1, prev_chunk_left_over=torch.zeros(4, 7))
    with pytest.raises(ValueError, match="predict_action_chunk"):
        policy.select_action(dict(obs))


def test_lerobots_processor_treats_the_velocity_as_a_constant_of_the_noisy_actions():
    """Why ``core/realtime.py`` runs the network without a graph: LeRobot's guidance does not pass
    back through the denoiser. Should it start to, this test fails and the no-grad pass must go."""
    processor = RTCProcessor(RTCConfig(execution_horizon=HORIZON))
    x = torch.randn(1, 16, 4)
    leftover = torch.randn(1, HORIZON, 4)

    def guided(denoiser):
        return processor.denoise_step(x, leftover, DELAY, 0.6, denoiser)

    def graph(u):
        return 2 * u + 1

    def no_graph(u):
        with torch.no_grad():
            return 2 * u + 1

    torch.testing.assert_close(guided(graph), guided(no_graph), rtol=0, atol=0)
