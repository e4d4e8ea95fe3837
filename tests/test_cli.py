"""The real LeRobot CLIs: plugin discovery, training a few steps, evaluating in a MuJoCo env."""

import json

import pytest
from helpers import cli, make_dataset, tiny_train_args

pytestmark = pytest.mark.slow  # runs the real CLIs


def run(*args):
    return cli(*args).output


def test_plugin_is_discovered_from_pip_install_alone():
    help_text = run("lerobot-train", "--help")
    assert "patchwam" in help_text and "patchwam_dual" in help_text


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("cli") / "data", episodes=2, length=24)


@pytest.fixture(scope="module", params=["patchwam", "patchwam_dual", "patchwam clean"])
def trained(request, dataset, tmp_path_factory):
    data, (policy_type, *mode) = dataset, request.param.split()
    extra = [f"--policy.prefix_conditioning={m}" for m in mode]
    out = tmp_path_factory.mktemp(policy_type) / "train"
    flags = tiny_train_args(
        data, out, "--policy.num_single_layers=2", "--log_freq=1", *extra, policy_type=policy_type, steps=3
    )
    log = run("lerobot-train", *flags)
    return out / "checkpoints" / "last" / "pretrained_model", log, policy_type, mode


def test_train_writes_a_checkpoint_with_the_preset_and_the_override(trained):
    ckpt, log, policy_type, mode = trained
    assert "loss_x" in log and "loss_u" in log
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == policy_type and cfg["preset"] == "tiny"
    assert cfg["prefix_conditioning"] == (
        mode[0] if mode else "clean" if policy_type == "patchwam_dual" else "noisy"
    )
    assert cfg["backbone"] == "tiny" and cfg["num_single_layers"] == 2 and cfg["patch_size"] == 8
    for name in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (ckpt / name).is_file()


def test_eval_runs_an_aloha_episode(trained, tmp_path):
    ckpt, *_ = trained
    run(
        "lerobot-eval",
        f"--policy.path={ckpt}",
        "--env.type=aloha",
        "--env.episode_length=4",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        f"--output_dir={tmp_path}",
    )
    info = json.loads((tmp_path / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1
    assert "pc_success" in info["overall"]


def test_eval_refuses_an_override_of_a_field_that_defines_the_trained_model(trained, tmp_path):
    ckpt, _, policy_type, mode = trained
    if policy_type != "patchwam" or mode:
        pytest.skip("one checkpoint is enough for the refusal (the check is the same for every type)")
    flags = [f"--policy.path={ckpt}", "--env.type=aloha", "--eval.n_episodes=1", "--policy.device=cpu"]
    proc = cli(
        "lerobot-eval",
        *flags,
        "--policy.chunk_size=8",
        "--policy.n_action_steps=8",
        f"--output_dir={tmp_path}",
        check=False,
    )
    assert proc.returncode != 0 and "trained with other values of `chunk_size` 16 -> 8" in proc.output
