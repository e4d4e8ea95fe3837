"""Recording demonstrations, and the whole loop through the real CLIs on both simulators."""

import json

import numpy as np
import pytest
from helpers import cli, tiny_train_args
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_patchwam.sim import record as record_module
from lerobot_patchwam.sim.baselines import zero_action_success
from lerobot_patchwam.sim.outcomes import read_outcomes
from lerobot_patchwam.sim.record import record
from lerobot_patchwam.sim.tasks import make_expert_env


def run(*args):
    return cli(*args).output


@pytest.mark.slow
def test_metaworld_expert_succeeds_on_the_default_task():
    env, spec = make_expert_env("drawer-open-v3", 32)
    wins = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        assert obs["pixels"].shape == (32, 32, 3) and obs["agent_pos"].shape == (4,)
        for _ in range(spec.max_steps):
            obs, _, terminated, truncated, info = env.step(env.expert_action())
            if info["is_success"] or terminated or truncated:
                break
        wins += info["is_success"]
    env.close()
    assert wins == 3


@pytest.mark.slow
@pytest.mark.parametrize("task", ["FetchReach", "FetchPush", "FetchPickAndPlace"])
def test_fetch_experts_succeed(task):
    env, spec = make_expert_env(task, 32)
    wins = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(spec.max_steps):
            _, _, terminated, truncated, info = env.step(env.expert_action())
            if terminated or truncated:
                break
        wins += info["is_success"]
    env.close()
    assert wins == 3


@pytest.mark.slow
def test_the_zero_action_floor_counts_the_seeds_that_start_solved():
    # seeds 1009 and 1012 place Fetch's object within 5 cm of its goal; 1010 and 1011 do not
    assert zero_action_success("FetchPickAndPlace", 32, episodes=4, start_seed=1009, episode_length=5) == 0.5
    assert zero_action_success("FetchPickAndPlace", 32, episodes=2, start_seed=1010, episode_length=5) == 0.0
    assert zero_action_success("drawer-open-v3", 32, episodes=1, start_seed=1000, episode_length=20) == 0.0


@pytest.mark.slow
def test_recorder_writes_clean_actions_with_the_task_and_refuses_an_existing_root(tmp_path):
    summary = record(
        "FetchReach", tmp_path / "ds", episodes=2, image_size=32, action_noise=0.3, progress=False
    )
    assert summary["episodes"] == 2
    ds = LeRobotDataset("local/ds", root=tmp_path / "ds")
    assert ds.num_episodes == 2 and ds.meta.features["observation.image"]["dtype"] == "image"
    item = ds[0]
    assert item["task"] == "Move the gripper to the red target"
    assert item["observation.image"].shape == (3, 32, 32)
    # the recorded action is the clean expert action, so it lies in [-1, 1] and is not noisy
    actions = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    assert np.abs(actions).max() <= 1.0
    with pytest.raises(FileExistsError, match="already exists"):
        record("FetchReach", tmp_path / "ds", episodes=1, image_size=32, progress=False)
    assert LeRobotDataset("local/ds", root=tmp_path / "ds").num_episodes == 2  # untouched


@pytest.mark.slow
def test_an_interrupted_recording_leaves_nothing_behind(tmp_path, monkeypatch):
    calls = []
    real_rollout = record_module.rollout

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_rollout(*args, **kwargs)

    monkeypatch.setattr(record_module, "rollout", interrupted)
    with pytest.raises(KeyboardInterrupt):
        record("FetchReach", tmp_path / "ds", episodes=3, image_size=32, progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_bad_task_name_lists_the_valid_ones(tmp_path):
    proc = cli("patchwam-record", "--task", "drawer-opn", "--root", str(tmp_path / "x"), check=False)
    assert proc.returncode == 2
    assert (
        "Unknown task 'drawer-opn'" in proc.stderr
        and "drawer-open-v3" in proc.stderr
        and "FetchPush" in proc.stderr
    )
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("task", "env_type"), [("drawer-open-v3", "patchwam_metaworld"), ("FetchReach", "patchwam_fetch")]
)
def test_record_train_eval_through_the_real_clis(tmp_path, task, env_type):
    data = tmp_path / "data"
    run(
        "patchwam-record",
        "--task",
        task,
        "--episodes",
        "2",
        "--image-size",
        "32",
        "--max-steps",
        "30",
        "--keep-failures",
        "--root",
        str(data),
    )
    run("lerobot-train", *tiny_train_args(data, tmp_path / "train", repo_id="local/x"))
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    run(
        "lerobot-eval",
        f"--policy.path={ckpt}",
        f"--env.type={env_type}",
        f"--env.task={task}",
        "--env.observation_height=32",
        "--env.observation_width=32",
        "--env.episode_length=5",
        "--eval.n_episodes=2",
        "--eval.batch_size=2",
        "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}",
        f"--env.outcomes_path={tmp_path / 'outcomes.jsonl'}",
    )
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    # each counted episode's grasp and lift, and nothing of the resets after them
    outcomes = read_outcomes(tmp_path / "outcomes.jsonl")
    assert sorted(outcomes) == [1000, 1001] and all(o["task"] == task for o in outcomes.values())
    successes = info["per_task"][0]["metrics"]["successes"]  # lerobot-eval's, episode k on seed 1000 + k
    assert [outcomes[1000 + k]["success"] for k in range(2)] == successes
    assert all(o["steps"] == 5 or o["success"] for o in outcomes.values())  # an episode ends at success
    assert all((o["max_lift"] is None) == (task == "FetchReach") for o in outcomes.values())
    if env_type == "patchwam_metaworld":
        steps_on_stock_metaworld(ckpt, task, steps=3)


def steps_on_stock_metaworld(ckpt, task, steps):
    """The checkpoint runs LeRobot's own evaluation rollout on the stock ``--env.type=metaworld``
    (480x480 frames, resized by the policy); the stock env's 500-step episodes are cut to ``steps``,
    which lerobot-eval has no flag for."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import MetaworldEnv
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    env_cfg = MetaworldEnv(task=task)
    vec_env = make_env(env_cfg, n_envs=1)[task][0]
    vec_env.envs[0].unwrapped._max_episode_steps = steps
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    cfg.pretrained_path = ckpt
    policy = make_policy(cfg, env_cfg=env_cfg).eval()
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt))
    env_pre, env_post = make_env_pre_post_processors(env_cfg, cfg)
    with torch.no_grad():
        out = rollout(vec_env, policy, env_pre, env_post, pre, post, seeds=[0])
    vec_env.close()
    assert out["action"].shape == (1, steps, 4) and torch.isfinite(out["action"]).all()


@pytest.mark.slow
def test_image_datasets_are_recorded_and_opened_without_probing_a_video_decoder(tmp_path, monkeypatch):
    # Where FFmpeg's libraries are missing, LeRobot's probe logs a long torchcodec traceback; an
    # image-only dataset never decodes video, so neither the recorder nor open_dataset may probe.
    import lerobot.datasets.lerobot_dataset as lerobot_dataset

    from lerobot_patchwam.data.reading import open_dataset

    def probe():
        raise AssertionError("the video decoder was probed")

    monkeypatch.setattr(lerobot_dataset, "get_safe_default_video_backend", probe)
    record("FetchReach", tmp_path / "ds", episodes=1, image_size=32, progress=False)
    ds = open_dataset(tmp_path / "ds")
    assert ds.num_episodes == 1 and ds[0]["observation.image"].shape == (3, 32, 32)


@pytest.mark.parametrize("task", ["drawer-open-v3", "FetchPickAndPlace"])
def test_render_returns_the_observed_frame_without_drawing_it_again(task):
    """lerobot-eval renders every step of the episodes it films: the frame is the observation's."""
    env, _ = make_expert_env(task, 32)
    obs, _ = env.reset(seed=0)
    sim = env._env.unwrapped if task.startswith("Fetch") else env._env  # the MuJoCo environment
    draws = []
    original = type(sim).render
    sim.render = lambda *a, **k: draws.append(1) or original(sim, *a, **k)
    for _ in range(5):
        obs, *_ = env.step(env.expert_action())
        frame = env.render()
        np.testing.assert_array_equal(frame, obs["pixels"])
    assert len(draws) == 5  # one draw a step, for the observation; render() reused it
    # and it is the picture a fresh draw of the same state gives, in the observation's orientation
    fresh = original(sim)
    fresh = fresh if task.startswith("Fetch") else np.flip(fresh, (0, 1))
    np.testing.assert_array_equal(env.render(), fresh)
    frame[:] = 0  # the caller's copy: the next render is untouched
    assert env.render().any()
    env.close()


def test_envs_of_one_task_share_metaworlds_benchmark_and_reset_as_with_their_own():
    from lerobot_patchwam.sim import metaworld as mw

    mw._benchmark.cache_clear()
    first = mw.CheapMetaworldEnv("button-press-topdown-v3", observation_height=32, observation_width=32)
    second = mw.CheapMetaworldEnv("button-press-topdown-v3", observation_height=32, observation_width=32)
    a, _ = first.reset(seed=7)
    b, _ = second.reset(seed=7)
    assert mw._benchmark.cache_info().misses == 1 and mw._benchmark.cache_info().hits == 1
    mw._benchmark.cache_clear()  # an env built from a benchmark of its own, as before the cache
    own = mw.CheapMetaworldEnv("button-press-topdown-v3", observation_height=32, observation_width=32)
    c, _ = own.reset(seed=7)
    for x in (b, c):
        np.testing.assert_array_equal(x["pixels"], a["pixels"])
        np.testing.assert_array_equal(x["agent_pos"], a["agent_pos"])
    for env in (first, second, own):
        env.close()


def test_upsampled_frames_are_the_smaller_render_enlarged_in_the_env_and_in_a_recording(tmp_path):
    """``upsample``: a larger input with no more detail, the same in a recording and at evaluation."""
    from lerobot_patchwam.sim.envs import PatchWAMMetaworldEnvConfig
    from lerobot_patchwam.sim.metaworld import CheapMetaworldEnv

    small, _ = make_expert_env("button-press-topdown-v3", 16)
    large, _ = make_expert_env("button-press-topdown-v3", 32, upsample=2, cameras="corner2,gripperPOV")
    a, _ = small.reset(seed=4)
    b, _ = large.reset(seed=4)
    for name in ("corner2", "gripperPOV"):
        assert large.observation_space["pixels"][name].shape == (32, 32, 3)
        # every pixel of the 16x16 render repeated into a 2x2 block
        np.testing.assert_array_equal(b["pixels"][name][::2, ::2], b["pixels"][name][1::2, 1::2])
    np.testing.assert_array_equal(b["pixels"]["corner2"][::2, ::2], a["pixels"])
    np.testing.assert_array_equal(large.render(), b["pixels"]["corner2"])
    small.close(), large.close()
    assert PatchWAMMetaworldEnvConfig(upsample=2).gym_kwargs["upsample"] == 2
    with pytest.raises(ValueError, match="divides the observation size"):
        CheapMetaworldEnv("button-press-topdown-v3", 30, 30, upsample=4)
    with pytest.raises(ValueError, match="only MetaWorld"):
        record("FetchReach", tmp_path / "no", episodes=1, image_size=32, upsample=2, progress=False)
    assert not (tmp_path / "no").exists()
    record("button-press-topdown-v3", tmp_path / "ds", episodes=1, image_size=32, upsample=2, progress=False)
    frame = LeRobotDataset("local/ds", root=tmp_path / "ds")[0]["observation.image"]
    assert frame.shape == (3, 32, 32)
    np.testing.assert_array_equal(frame[:, ::2, ::2].numpy(), frame[:, 1::2, 1::2].numpy())
