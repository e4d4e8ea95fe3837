"""The objective's controls beyond the paper: the actions regressed from one noise level, and a
uniform noise-level weight."""

import pytest
import torch
from helpers import observation, tiny_policy, training_batch

from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError


def capturing(policy):
    """Replace the network by one that predicts zero and records what it was given."""
    seen = []

    def velocity(text_block, mask, x_ref, x, u, sigma_x, sigma_u=None):
        seen.append({"u": u.clone(), "sigma_x": sigma_x.clone(), "sigma_u": sigma_u.clone()})
        return torch.zeros_like(x), torch.zeros_like(u)

    policy.model.velocity = velocity
    return seen


def loss_of(policy, batch):
    torch.manual_seed(0)
    return policy.forward(batch)


def test_the_regression_control_shows_the_network_pure_noise_for_actions_and_counts_every_sample():
    policy = tiny_policy(action_objective="regression", num_inference_steps=1, loss_weight_future=0.0)
    seen = capturing(policy)
    batch = training_batch(B=4)
    loss, terms = loss_of(policy, batch)
    other = dict(batch, action=batch["action"] * 3 + 1)
    loss_other, _ = loss_of(policy, other)
    assert torch.equal(seen[0]["u"], seen[1]["u"])  # the action tokens carry nothing of the actions
    assert (seen[0]["sigma_u"] == 1).all() and not (seen[0]["sigma_x"] == 1).all()  # the frame still diffused
    assert not torch.allclose(loss, loss_other)  # ... but they are the target
    # unweighted: with the frame term off the loss is the action MSE itself (the paper's w(1) is 0)
    assert loss.item() == pytest.approx(terms["loss_u"])


def test_the_flow_objective_diffuses_the_actions_at_the_frame_s_noise_level():
    policy = tiny_policy()
    seen = capturing(policy)
    loss_of(policy, training_batch(B=4))
    assert torch.equal(seen[0]["sigma_u"], seen[0]["sigma_x"]) and (seen[0]["sigma_u"] < 1).all()


def test_a_uniform_noise_level_weight_makes_the_loss_the_plain_mean_of_its_terms():
    batch = training_batch(B=4)
    uniform = tiny_policy(noise_level_weight="uniform", loss_weight_future=0.0)
    capturing(uniform)
    loss, terms = loss_of(uniform, batch)
    assert loss.item() == pytest.approx(terms["loss_u"])
    paper = tiny_policy(loss_weight_future=0.0)  # Eq. 11 weighs the same samples otherwise
    capturing(paper)
    loss_paper, terms_paper = loss_of(paper, batch)
    assert terms_paper["loss_u"] == pytest.approx(terms["loss_u"])
    assert loss_paper.item() != pytest.approx(loss.item())


def test_a_regression_policy_acts_from_one_step():
    policy = tiny_policy(action_objective="regression", num_inference_steps=1).eval()
    with torch.no_grad():
        action = policy.select_action(observation(B=2))
    assert action.shape == (2, 14) and torch.isfinite(action).all()


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"action_objective": "regression", "num_inference_steps": 2}, "--policy.num_inference_steps=1"),
        ({"action_objective": "mean"}, "`action_objective` must be one of"),
        ({"noise_level_weight": "flat"}, "`noise_level_weight` must be one of"),
    ],
)
def test_an_objective_control_that_cannot_run_is_refused_by_name(overrides, message):
    with pytest.raises(ConfigError, match=message):
        tiny_policy(**overrides)
