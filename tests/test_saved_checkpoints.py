"""Checkpoints saved by earlier versions of the package still load and predict what they did.

``tests/fixtures/*_tiny_7576c00`` were written by ``lerobot-train`` (tiny preset, 2 updates) with
the code at commit 7576c00, before the package moved to LeRobot's folder-per-policy layout; each
holds the chunk that code predicted for a fixed observation and fixed noise.
"""

import json
import logging
from pathlib import Path

import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins
from safetensors.torch import load_file

FIXTURES = Path(__file__).parent / "fixtures"

register_third_party_plugins()  # as lerobot-eval does: the plugin is found by its distribution name


@pytest.mark.parametrize("policy_type", ["patchwam", "patchwam_dual"])
def test_checkpoint_saved_before_the_layout_move_predicts_the_same_chunk(policy_type):
    path = FIXTURES / f"{policy_type}_tiny_7576c00"
    config = PreTrainedConfig.from_pretrained(path)
    assert config.type == policy_type
    policy = get_policy_class(policy_type).from_pretrained(path)
    pre, post = make_pre_post_processors(config, pretrained_path=str(path))
    expected = load_file(path / "expected_chunk.safetensors")
    obs = {
        "observation.images.top": expected["image"],
        "observation.state": expected["state"],
        "task": ["insert the peg"] * 2,
    }
    chunk = post(policy.predict_action_chunk(pre(obs), noise=expected["noise"]))
    torch.testing.assert_close(chunk, expected["chunk"], rtol=1e-4, atol=1e-5)


def test_a_dual_checkpoint_saved_before_its_prefix_was_trained_clean_is_told_apart(tmp_path, caplog):
    path = FIXTURES / "patchwam_dual_tiny_7576c00"
    assert "prefix_conditioning" not in json.loads((path / "config.json").read_text())  # the old format
    with caplog.at_level(logging.WARNING):
        policy = get_policy_class("patchwam_dual").from_pretrained(path)
    assert policy.config.legacy_noisy_prefix
    assert sum("legacy_noisy_prefix=true" in r.message for r in caplog.records) == 1
    policy.save_pretrained(tmp_path / "resaved")  # still marked after a save
    assert json.loads((tmp_path / "resaved" / "config.json").read_text())["legacy_noisy_prefix"] is True
    assert get_policy_class("patchwam_dual").from_pretrained(tmp_path / "resaved").config.legacy_noisy_prefix

    # a checkpoint of today's format is not marked
    fresh = get_policy_class("patchwam_dual")(PreTrainedConfig.from_pretrained(path))
    fresh.config.legacy_noisy_prefix = False
    fresh.save_pretrained(tmp_path / "fresh")
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert (
            not get_policy_class("patchwam_dual")
            .from_pretrained(tmp_path / "fresh")
            .config.legacy_noisy_prefix
        )
    assert not any("legacy_noisy_prefix" in r.message for r in caplog.records)
