"""Each evaluation episode's grasp and lift (``--env.outcomes_path``): what ``lerobot-eval`` does not
keep, so that a table can tell "grasps but misplaces" from "never grasps"."""

import json

import numpy as np
import pytest

from benchmarks.harness.evaluation import OUTCOMES, episode_results
from lerobot_patchwam.sim.outcomes import LIFT_M, EpisodeOutcomes, read_outcomes


def test_an_episode_is_written_when_it_ends_and_only_if_a_seeded_reset_began_it(tmp_path):
    path = tmp_path / "o.jsonl"
    log = EpisodeOutcomes(path, "pick-place-v3")
    log.start(None, np.zeros(3))  # a vector env's reset after an episode ended: not counted
    log.observe(np.array([0, 0, 1.0]))
    log.step(True, True)
    log.start(7, np.array([0.0, 0.0, 0.02]))
    log.observe(np.array([0.0, 0.0, 0.05]))
    log.step(False, True)
    log.pause()  # the env resets itself inside a step: the next scene is not this episode's
    log.observe(np.array([0.0, 0.0, 0.5]))
    log.step(True, False)
    log.finish()
    log.start(8, np.array([0.0, 0.0, 0.02]))
    log.observe(np.array([0.0, 0.0, 0.02 + LIFT_M / 2]))
    log.step(False, False)
    log.start(9, None)  # seed 8 ends here; seed 9 has no object
    log.step(False, False)
    log.finish()
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [e["seed"] for e in lines] == [7, 8, 9]
    assert lines[0] == {
        "task": "pick-place-v3",
        "seed": 7,
        "steps": 2,
        "success": True,
        "grasped": True,
        "max_lift": pytest.approx(0.03),
        "lifted": True,
    }
    assert (
        lines[1]["max_lift"] == pytest.approx(LIFT_M / 2)
        and not lines[1]["lifted"]
        and not lines[1]["grasped"]
    )
    assert lines[2]["max_lift"] is None and lines[2]["lifted"] is None
    assert read_outcomes(path)[8]["steps"] == 1 and read_outcomes(tmp_path / "none.jsonl") == {}
    EpisodeOutcomes(None, "x").start(1, np.zeros(3))  # no path: nothing kept, nothing written


def test_the_evaluation_harness_joins_each_episodes_grasp_to_its_seed(tmp_path):
    for k, seeds in enumerate(([1000, 1001], [1002])):
        block = tmp_path / f"block{k}"
        block.mkdir()
        n = len(seeds)
        metrics = {"successes": [False] * n, "max_rewards": [1.0] * n, "sum_rewards": [2.0] * n}
        (block / "eval_info.json").write_text(
            json.dumps({"per_task": [{"metrics": metrics}], "overall": {"pc_success": 0.0, "n_episodes": n}})
        )
        log = EpisodeOutcomes(block / OUTCOMES, "basketball-v3")
        for seed in reversed(seeds):  # the envs of a batch end in any order
            log.start(seed, np.zeros(3))
            log.observe(np.array([0, 0, 0.04 if seed == 1001 else 0.0]))
            log.step(False, seed == 1001)
        log.finish()
    with pytest.MonkeyPatch.context() as m:
        m.setattr("benchmarks.harness.evaluation.EVAL_BLOCK", 2)
        rows = episode_results(tmp_path, 3, 1000)
    assert [r["seed"] for r in rows] == [1000, 1001, 1002]
    assert [(r["grasped"], r["lifted"]) for r in rows] == [(False, False), (True, True), (False, False)]
    assert rows[1]["max_lift"] == pytest.approx(0.04)


@pytest.mark.slow
def test_metaworld_writes_the_experts_grasp_and_lift_and_nothing_after_its_success(tmp_path):
    from lerobot_patchwam.sim.metaworld import CheapMetaworldEnv

    path = tmp_path / "o.jsonl"
    env = CheapMetaworldEnv("basketball-v3", 32, 32, outcomes_path=str(path))
    env.reset(seed=0)
    for steps in range(1, 200):
        *_, terminated, _, info = env.step(env.expert_action())
        if terminated:
            break
    assert info["is_success"]
    assert len(read_outcomes(path)) == 1  # written at the success, before the env's own reset
    for _ in range(3):  # a vector env steps a finished env until the batch ends: not counted
        env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=1)
    for _ in range(4):
        env.step(np.zeros(4, dtype=np.float32))
    env.close()
    outcomes = read_outcomes(path)
    assert sorted(outcomes) == [0, 1]
    assert outcomes[0]["success"] and outcomes[0]["grasped"] and outcomes[0]["lifted"]
    assert outcomes[0]["steps"] == steps and outcomes[0]["max_lift"] > LIFT_M
    assert outcomes[1] | {"max_lift": 0} == {
        "task": "basketball-v3",
        "seed": 1,
        "steps": 4,
        "success": False,
        "grasped": False,
        "max_lift": 0,
        "lifted": False,
    }
    assert abs(outcomes[1]["max_lift"]) < 0.01


@pytest.mark.slow
def test_fetch_counts_a_lifted_block_as_grasped(tmp_path):
    from lerobot_patchwam.sim.fetch import FetchEnv

    path = tmp_path / "o.jsonl"
    env = FetchEnv("FetchPickAndPlace", 32, 32, outcomes_path=str(path))
    env.reset(seed=3)
    for _ in range(50):
        *_, terminated, truncated, _ = env.step(env.expert_action())
        if terminated or truncated:
            break
    env.reset(seed=4)
    env.close()
    outcomes = read_outcomes(path)
    assert sorted(outcomes) == [3, 4]
    assert outcomes[3]["grasped"] == outcomes[3]["lifted"] and outcomes[4]["steps"] == 0
