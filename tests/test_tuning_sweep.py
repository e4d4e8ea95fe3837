"""The declared tuning sweep's bookkeeping (lerobot-train and lerobot-eval stood in for)."""

import json
from pathlib import Path

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from safetensors.torch import save_file

from benchmarks import tuning_sweep
from benchmarks.harness import evaluation, training
from benchmarks.harness import machine as harness_machine
from benchmarks.harness.machine import cpu_jiffies, machine, same_machine, steal_share
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations

# The stand-in evaluation's successes by setting folder: "5 actions" best, then "1 action,
# ensembled" (which sets the same field, so the combined setting skips it), then "lr 3e-4".
SUCCESS = {"5_actions": 1.0, "1_action_ensembled": 0.5, "lr_3e-4": 0.5, "combined": 1.0}
REWARD = {"5_actions": 9.0, "1_action_ensembled": 8.0, "lr_3e-4": 7.0, "combined": 9.5}


class FakeCLIs:
    """Stand-ins for lerobot-train and lerobot-eval. Made in a test, they also fix the host's
    measured speed: beside another test worker it swings 2x within a minute, and the rule that
    reads it has its own test (``test_a_folder_refuses_runs_from_a_host_of_another_speed``)."""

    def __init__(self, monkeypatch):
        monkeypatch.setattr(harness_machine, "fp32_gflops", lambda: 60.0)
        self.trained, self.evaluated = [], []

    def train_for(self, args, log_file, checkpoints, budget_s, marks_s=()):
        self.trained.append(args)
        model = checkpoints / "000300" / "pretrained_model"
        model.mkdir(parents=True)
        save_file({"w": torch.zeros(2, 3)}, model / "model.safetensors")
        return {
            "stopped": True,
            "wall_s": budget_s,
            "checkpoints": [{"step": 300, "elapsed_s": budget_s, "path": str(model.parent)}],
        }

    def eval(self, args, log):
        flags = dict(a[2:].split("=", 1) for a in args[1:])
        self.evaluated.append(flags)
        point = Path(flags["policy.path"]).parents[3].name
        n = int(flags["eval.n_episodes"])
        wins = round(SUCCESS.get(point, 0.0) * n)
        metrics = {
            "successes": [i < wins for i in range(n)],
            "max_rewards": [REWARD.get(point, 1.0)] * n,
            "sum_rewards": [float(i) for i in range(n)],
        }
        out = Path(flags["output_dir"])
        out.mkdir(parents=True)
        info = {
            "per_task": [{"metrics": metrics}],
            "overall": {"pc_success": 100.0 * wins / n, "n_episodes": n},
        }
        (out / "eval_info.json").write_text(json.dumps(info))


@pytest.mark.slow
def test_every_setting_gets_the_same_training_and_the_seventh_merges_the_two_best_changes(
    tmp_path, monkeypatch
):
    fake = FakeCLIs(monkeypatch)
    monkeypatch.setattr(training, "train_for", fake.train_for)
    monkeypatch.setattr(evaluation, "run", fake.eval)
    monkeypatch.setattr(
        tuning_sweep, "fit_codec", lambda data, codec, patch_size, token_dim: codec.mkdir(parents=True)
    )
    argv = ["--output", str(tmp_path), "--models", "ACT", "--episodes", "1", "--episodes-eval", "2"]
    argv += ["--budget-minutes", "0.5"]
    tuning_sweep.main(argv)

    # seven settings on each of the two tasks, every one with the same optimizer type and schedule
    assert len(fake.trained) == 14
    for args in fake.trained:
        assert "--policy.type=act" in args and "--seed=0" in args
        assert "--use_policy_training_preset=false" in args and "--optimizer.type=adamw" in args
        assert "--scheduler.type=wall_clock_cosine" in args and "--scheduler.budget_s=30.0" in args
        assert "--scheduler.num_warmup_steps=50" in args
    last = fake.trained[-1]  # the combined setting: 5 actions + lr 3e-4 (ensembling conflicts)
    assert "--policy.n_action_steps=5" in last and "--optimizer.lr=3e-4" in last
    assert not any(a.startswith("--policy.temporal_ensemble_coeff") for a in last)

    # the larger feature map: the same episodes recorded enlarged 2x, and evaluated so
    enlarged = [a for a in fake.trained if any(x.endswith("_x2") for x in a)]
    assert len(enlarged) == 2 and not any("upsample" in x for a in fake.trained for x in a)
    for task in tuning_sweep.TUNING_TASKS:
        small, large = (LeRobotDataset("local/d", root=tmp_path / "data" / n) for n in (task, f"{task}_x2"))
        assert large[0]["observation.image"].shape == (3, 128, 128)
        torch.testing.assert_close(large.hf_dataset["action"], small.hf_dataset["action"])
    evals = [e for e in fake.evaluated if "4x4_feature_map" in e["policy.path"]]
    assert [(e["env.upsample"], e["env.observation_height"]) for e in evals] == [("2", "128")] * 2
    assert not any("env.upsample" in e for e in fake.evaluated if e not in evals)

    # scored on the tuning seeds, for the task's longest demonstration plus 50%
    assert {e["seed"] for e in fake.evaluated} == {str(tuning_sweep.TUNING_SEED)}
    for task in tuning_sweep.TUNING_TASKS:
        longest = max(longest_demonstrations(tmp_path / "data" / task).values())
        lengths = {e["env.episode_length"] for e in fake.evaluated if e["env.task"] == task}
        assert lengths == {str(evaluation_episode_length(longest))}

    sweep = json.loads((tmp_path / "sweep.json").read_text())
    run = next(r for r in sweep["runs"] if r["point"] == "5 actions")
    assert [e["seed"] for e in run["episodes"]] == [3000, 3001]
    assert [e["success"] for e in run["episodes"]] == [True, True] and run["updates"] == 300
    table = (tmp_path / "sweep.md").read_text()
    assert "| ACT | **combined** | 2/2 | 2/2 | 100%, 9.50 | 300 / 300 |" in table
    assert "| ACT | 1 action, ensembled | 1/2 | 1/2 | 50%, 8.00 |" in table
    assert "Best so far (bold): ACT: combined." in table

    # resumed: nothing trained or evaluated again; the table rebuilt from the JSON alone
    fake.trained.clear(), fake.evaluated.clear()
    tuning_sweep.main(argv)
    assert fake.trained == [] and fake.evaluated == []
    copy = tmp_path / "copy.json"
    copy.write_text((tmp_path / "sweep.json").read_text())
    tuning_sweep.main(["--output", str(tmp_path / "report"), "--report-only", "--from", str(copy)])
    assert (tmp_path / "report" / "sweep.md").read_text() == table
    assert f"Machine: {machine()['cpu']}" in table and "Redone: none." in table

    # a fresh clone: the published runs restored as finished, nothing trained again
    fresh = tmp_path / "fresh"
    tuning_sweep.main(["--output", str(fresh), "--report-only", "--restore", str(copy)])
    assert (fresh / "sweep.md").read_text() == table and fake.trained == []

    # the rerun rule: a redo is listed with its reason and run again, nothing else is
    with pytest.raises(SystemExit, match="--reason"):
        tuning_sweep.main([*argv, "--redo", "peg-insert-side-v3/ACT/lr_3e-4"])
    tuning_sweep.main([*argv, "--redo", "peg-insert-side-v3/ACT/lr_3e-4", "--reason", "shared its core"])
    assert len(fake.trained) == 1 and "--optimizer.lr=3e-4" in fake.trained[0]
    assert "Redone: peg-insert-side-v3/ACT/lr_3e-4 (shared its core)." in (tmp_path / "sweep.md").read_text()

    # runs made on another kind of machine are not mixed into this folder's table
    run_file = tmp_path / "runs" / "peg-insert-side-v3" / "ACT" / "base" / "run.json"
    run = json.loads(run_file.read_text())
    run_file.write_text(json.dumps(run | {"machine": run["machine"] | {"cpu": "another CPU"}}))
    with pytest.raises(SystemExit, match="another kind of machine"):
        tuning_sweep.main(argv)


def test_a_folder_refuses_runs_from_a_host_of_another_speed():
    here = machine()
    assert here["fp32_gflops"] > 0
    with pytest.raises(SystemExit, match=r"2\.2x as fast as this one"):
        same_machine([{"machine": here | {"fp32_gflops": 2.2 * here["fp32_gflops"]}}], here, "out")
    same_machine([{"machine": here | {"fp32_gflops": 1.2 * here["fp32_gflops"]}}], here, "out")  # within
    unmeasured = {k: v for k, v in here.items() if k != "fp32_gflops"}
    same_machine([{"machine": unmeasured}], here, "out")  # runs made before speeds were recorded


def test_a_training_records_the_share_of_its_core_the_hypervisor_gave_another_guest():
    before = {"user": 100, "system": 0, "idle": 0, "steal": 0}
    assert steal_share(before, {"user": 190, "system": 0, "idle": 0, "steal": 10}) == 0.1
    assert steal_share({}, before) is None and steal_share(before, before) is None
    ticks = cpu_jiffies()
    assert set(ticks) >= {"user", "idle", "steal"} and all(v >= 0 for v in ticks.values())


def test_the_combined_setting_waits_for_every_change_and_takes_the_next_best_on_a_clash():
    points = tuning_sweep.POINTS["ACT"]
    changes = [p for p in points if p != "base"]
    scores = {p: (0.0, float(i)) for i, p in enumerate(changes)}
    assert tuning_sweep.combined({k: v for k, v in scores.items() if k != "lr 3e-4"}, points) is None
    scores |= {"5 actions": (0.9, 0.0), "1 action, ensembled": (0.8, 0.0), "batch 32": (0.1, 0.0)}
    merged = tuning_sweep.combined(scores, points)
    assert merged["from"] == ["5 actions", "batch 32"]
    assert merged["policy.n_action_steps"] == "5" and merged["batch_size"] == "32"


def test_without_amx_patchwams_bf16_is_not_run_and_its_combined_merges_its_other_changes(tmp_path):
    points = tuning_sweep.POINTS["PatchWAM"]
    assert "bf16" in dict(tuning_sweep.settings("PatchWAM", tmp_path, amx=True))
    assert "bf16" not in dict(tuning_sweep.settings("PatchWAM", tmp_path, amx=False))
    here = machine() | {"amx": False, "steal_share": 0.02}
    success = {"base": 0, "clean, K=2": 3, "batch 32": 1, "lr 1e-3": 2, "replan every 4": 0}
    for point, wins in success.items():
        for task in tuning_sweep.TUNING_TASKS:
            run = tuning_sweep.run_dir_of(tmp_path, task, "PatchWAM", point) / "run.json"
            run.parent.mkdir(parents=True)
            episodes = [{"seed": 3000 + k, "success": k < wins, "max_reward": 1.0} for k in range(4)]
            record = {"task": task, "model": "PatchWAM", "point": point, "flags": points[point], "updates": 9}
            record |= {"eval_s": 60.0}
            run.write_text(json.dumps(record | {"episodes": episodes, "machine": here}))
    merged = dict(tuning_sweep.settings("PatchWAM", tmp_path, amx=False))["combined"]
    assert merged == points["clean, K=2"] | points["lr 1e-3"]  # the best two of the four
    assert "combined" not in dict(tuning_sweep.settings("PatchWAM", tmp_path, amx=True))  # bf16 unscored
    report = tuning_sweep.report({"runs": tuning_sweep.gather(tmp_path)})
    assert "Not run on a CPU without AMX: PatchWAM bf16." in report
    assert (
        "Hypervisor steal during training (the core's time given to another guest): 2.0-2.0% over 10 runs."
        in report
    )


def test_every_model_declares_the_same_number_of_settings():
    assert {len(p) for p in tuning_sweep.POINTS.values()} == {6}
    assert set(tuning_sweep.POINTS) == set(tuning_sweep.OPTIMIZER) == set(tuning_sweep.MODELS)


def test_the_published_sweep_rebuilds_from_its_file_and_lists_every_redo(tmp_path):
    published = Path(__file__).parents[1] / "benchmarks" / "results" / "tuning_sweep.json"
    sweep = json.loads(published.read_text())
    tuning_sweep.main(["--output", str(tmp_path), "--report-only", "--from", str(published)])
    table = (tmp_path / "sweep.md").read_text()
    results = (Path(__file__).parents[1] / "benchmarks" / "RESULTS.md").read_text()
    assert all(line in results for line in table.splitlines() if line.startswith("| ") and "---" not in line)
    for entry in sweep["redo"]:  # each with its reason, its episodes kept, out of every score
        assert entry["reason"] and len(entry["episodes"]) == tuning_sweep.TUNING_EPISODES
        assert entry["run"] in table
    assert sweep["chosen"] == tuning_sweep.chosen(sweep["runs"])
