"""Several tasks in one dataset, each with LeRobot's description; episode lengths from the experts;
the wrong-instruction env option."""

import pytest
import torch
from helpers import chunk_noise, observation, tiny_policy
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.metaworld import TASK_DESCRIPTIONS

from lerobot_patchwam.commands.record import main as record_main
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations, record
from lerobot_patchwam.sim.tasks import MT10_TASKS, resolve_tasks


def test_mt10_names_metaworlds_ten_tasks_and_lists_expand_and_are_checked():
    assert resolve_tasks("mt10") == list(MT10_TASKS) and len(MT10_TASKS) == 10
    assert all(t in TASK_DESCRIPTIONS for t in MT10_TASKS)
    assert resolve_tasks(" reach-v3, push-v3 ") == ["reach-v3", "push-v3"]
    assert resolve_tasks(["FetchReach"]) == ["FetchReach"]
    with pytest.raises(ValueError, match=r"Unknown task 'pushh-v3'.*push-v3"):
        resolve_tasks("reach-v3,pushh-v3")
    with pytest.raises(ValueError, match="named twice"):
        resolve_tasks("mt10,reach-v3")
    with pytest.raises(ValueError, match="No task named"):
        resolve_tasks(" , ")


@pytest.mark.slow
def test_two_tasks_go_into_one_dataset_with_lerobots_descriptions(tmp_path):
    root = tmp_path / "ds"
    summary = record("reach-v3,drawer-open-v3", root, episodes=1, image_size=32, progress=False)
    assert summary["episodes"] == 2 and set(summary["tasks"]) == {"reach-v3", "drawer-open-v3"}
    ds = LeRobotDataset("local/ds", root=root)
    assert ds.num_episodes == 2
    starts = [int(ds.meta.episodes[i]["dataset_from_index"]) for i in range(2)]
    assert [ds[i]["task"] for i in starts] == [
        TASK_DESCRIPTIONS["reach-v3"],
        TASK_DESCRIPTIONS["drawer-open-v3"],
    ]
    # every frame of an episode carries its own task's description
    last = len(ds) - 1
    assert ds[last]["task"] == TASK_DESCRIPTIONS["drawer-open-v3"]
    # the longest successful demonstration per task, as recorded and as read back from the dataset
    longest = {t: s["longest_success"] for t, s in summary["tasks"].items()}
    assert longest == {
        "reach-v3": ds.meta.episodes[0]["length"],
        "drawer-open-v3": ds.meta.episodes[1]["length"],
    }
    assert longest_demonstrations(root) == {TASK_DESCRIPTIONS[t]: n for t, n in longest.items()}
    assert all(0 < n < 200 for n in longest.values())


def test_tasks_of_different_frame_rates_are_refused_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        record_main(["--task", "reach-v3,FetchReach", "--episodes", "1", "--root", str(tmp_path / "x")])
    assert exit_info.value.code == 2
    assert "must share frame rate" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_evaluation_episode_length_is_the_longest_demonstration_plus_half():
    assert evaluation_episode_length(100) == 150
    assert evaluation_episode_length(33) == 50  # rounded up
    assert evaluation_episode_length(40, margin=0.0) == 40
    with pytest.raises(ValueError, match="at least 1 step"):
        evaluation_episode_length(0)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("env_type", "task", "other"),
    [
        ("patchwam_metaworld", "drawer-open-v3", "Press a button from the top"),
        ("patchwam_fetch", "FetchReach", "x"),
    ],
)
def test_the_instruction_override_changes_what_every_episode_is_told_and_nothing_else(env_type, task, other):
    from lerobot.envs.configs import EnvConfig

    import lerobot_patchwam  # noqa: F401  (registers the env types)

    def make(**fields):
        cfg = EnvConfig.get_choice_class(env_type)(
            task=task, observation_height=32, observation_width=32, **fields
        )
        envs = cfg.create_envs(n_envs=2)[env_type][0]
        envs.reset(seed=[0, 1])
        return envs

    plain, told = make(), make(task_description_override=other)
    try:
        own = TASK_DESCRIPTIONS.get(task, "Move the gripper to the red target")
        assert list(plain.call("task_description")) == [own, own]
        assert list(told.call("task_description")) == [other, other]
        assert list(told.call("task")) == list(plain.call("task"))  # the scene is the task's own
    finally:
        plain.close()
        told.close()


def test_the_instruction_reaches_the_actions_for_the_same_observation_and_noise():
    policy = tiny_policy()
    policy.eval()
    assert policy.config.text_encoder == "hashed"
    obs = observation()
    noise = chunk_noise(policy, obs, seed=1)

    def chunk(instruction):
        with torch.no_grad():
            return policy.predict_action_chunk({**obs, "task": [instruction] * 2}, noise=noise.clone())

    drawer = chunk(TASK_DESCRIPTIONS["drawer-open-v3"])
    torch.testing.assert_close(chunk(TASK_DESCRIPTIONS["drawer-open-v3"]), drawer, rtol=0, atol=0)
    assert (chunk(TASK_DESCRIPTIONS["window-close-v3"]) - drawer).abs().max() > 1e-4


@pytest.mark.slow
@pytest.mark.parametrize(
    "pair", [("drawer-open-v3", "drawer-close-v3"), ("window-open-v3", "window-close-v3")]
)
def test_a_half_open_scene_lets_either_task_of_a_pair_be_done(pair):
    import numpy as np

    from lerobot_patchwam.sim.metaworld import HALFWAY, CheapMetaworldEnv

    for task in pair:
        plain, halfway = CheapMetaworldEnv(task, 32, 32), CheapMetaworldEnv(task, 32, 32, start_halfway=True)
        p, _ = plain.reset(seed=0)
        h, _ = halfway.reset(seed=0)
        joint, position = HALFWAY[task]
        at = halfway._env.data.qpos[9] if joint == "drawer" else halfway._env.data.joint(joint).qpos[0]
        assert at == pytest.approx(position)
        assert not np.array_equal(h["pixels"], p["pixels"])  # the scene shows it half open
        *_, info = halfway.step(np.zeros(4, dtype=np.float32))
        assert not info["is_success"]  # not done by starting there
        for _ in range(200):  # and the scripted expert does the task from there
            *_, terminated, _, info = halfway.step(halfway.expert_action())
            if terminated:
                break
        assert info["is_success"], task
        plain.close(), halfway.close()
    with pytest.raises(ValueError, match="has neither"):
        CheapMetaworldEnv("reach-v3", 32, 32, start_halfway=True)
