"""The policy comparison's bookkeeping (the CLIs stood in for) and the wall-clock stop of a training."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.metaworld import TASK_DESCRIPTIONS
from safetensors.torch import save_file

from benchmarks import policy_comparison
from benchmarks.harness import comparison_report, evaluation, peers, stats, timing, training
from benchmarks.harness.training import train_for
from benchmarks.libero_smoke import tiny_libero_dataset
from lerobot_patchwam.sim.record import evaluation_episode_length, longest_demonstrations
from lerobot_patchwam.sim.tasks import resolve_tasks

# A stand-in for lerobot-train: a checkpoint every 0.2 s (written, then `last` pointed at it), forever.
FAKE_TRAIN = """
import os, sys, time
from pathlib import Path
ckpts = Path(sys.argv[1]); ckpts.mkdir(parents=True)
step = 0
while True:
    time.sleep(0.2)
    step += 10
    d = ckpts / f"{step:08d}"; (d / "pretrained_model").mkdir(parents=True)
    (d / "pretrained_model" / "model.safetensors").write_text("x")
    tmp = ckpts / "last.tmp"; tmp.symlink_to(d.name); os.replace(tmp, ckpts / "last")
    print(len(list(ckpts.glob("0*"))), step, flush=True)  # checkpoints on disk, the newest
"""


@pytest.mark.slow
def test_a_training_is_stopped_when_its_budget_is_spent_and_keeps_its_last_checkpoint(tmp_path):
    ckpts = tmp_path / "train" / "checkpoints"
    t = time.monotonic()
    res = train_for(
        [sys.executable, "-c", FAKE_TRAIN, str(ckpts)],
        tmp_path / "log",
        ckpts,
        1.5,
        marks_s=(0.7,),
        poll_s=0.05,
    )
    assert res["stopped"] and 1.5 <= time.monotonic() - t < 10
    kept = res["checkpoints"]
    steps = [c["step"] for c in kept]
    assert len(kept) == 2 and steps[0] < steps[1]  # the one before the 0.7 s mark, and the last
    assert kept[0]["elapsed_s"] <= 0.7 < kept[1]["elapsed_s"]
    assert (ckpts / "last").resolve().name == Path(kept[-1]["path"]).name
    on_disk = sorted(d.name for d in ckpts.iterdir() if d.name != "last")
    assert on_disk == sorted(Path(c["path"]).name for c in kept)  # superseded ones were deleted
    log = [[int(x) for x in line.split()] for line in (tmp_path / "log").read_text().splitlines()]
    assert len(log) >= 6 and steps[-1] >= log[-1][1] - 10  # at most one was saved after the last look
    assert max(n for n, _ in log) <= 3  # superseded checkpoints are deleted during the run, not after
    time.sleep(0.5)
    assert sorted(d.name for d in ckpts.iterdir() if d.name != "last") == on_disk  # it really stopped


@pytest.mark.slow
def test_a_failing_training_names_its_log_and_one_without_checkpoint_is_refused(tmp_path):
    with pytest.raises(RuntimeError, match=r"(?s)failed \(exit 3\).*a.log.*boom"):
        train_for(
            [sys.executable, "-c", "print('boom'); raise SystemExit(3)"],
            tmp_path / "a.log",
            tmp_path / "c",
            30,
        )
    with pytest.raises(RuntimeError, match="saved no checkpoint"):
        train_for(
            [sys.executable, "-c", "import time; time.sleep(30)"], tmp_path / "b.log", tmp_path / "c", 0.5
        )


# A benchmark that trains (the command writes its pid, then sleeps) and is killed while it does.
KILLED_BENCHMARK = """
import sys
from pathlib import Path
from benchmarks.harness.training import train_for
pid_file = Path(sys.argv[1])
command = [sys.executable, "-c", f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(60)"]
train_for(command, pid_file.with_suffix(".log"), pid_file.parent / "c", 60, grace_s=5)
"""


@pytest.mark.slow
def test_a_benchmark_stopped_by_sigterm_stops_the_training_it_started(tmp_path):
    pid_file = tmp_path / "train.pid"
    root = Path(__file__).resolve().parents[1]
    bench = subprocess.Popen([sys.executable, "-c", KILLED_BENCHMARK, str(pid_file)], cwd=root)
    deadline = time.monotonic() + 60
    while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    train_pid = int(pid_file.read_text())
    bench.send_signal(signal.SIGTERM)
    assert bench.wait(timeout=30) == 128 + signal.SIGTERM
    with pytest.raises(ProcessLookupError):  # stopped and reaped, not left training in its own session
        os.kill(train_pid, 0)


class FakeCLIs:
    """lerobot-train and lerobot-eval stood in for: two checkpoints per training (updates 100 and
    200 at 5 and 10 minutes), and an evaluation that succeeds in every episode of PatchWAM told its
    own instruction, in none told another's, and in half of ACT's and Diffusion Policy's."""

    def __init__(self):
        self.trained, self.evaluated, self.codecs, self.zero = [], [], [], []
        self.composed = []  # each codec's frame: size, row heights, camera layout

    def zero_action(self, task, image_size, episodes, start_seed, episode_length):
        self.zero.append((task, image_size, episodes, start_seed, episode_length))
        return 0.25 if task.startswith("Fetch") else 0.0

    def train_for(self, args, log_file, checkpoints, budget_s, marks_s=()):
        self.trained.append((args, budget_s, marks_s))
        rows = []
        for step, minutes in ((100, 5), (200, 10)):
            model = checkpoints / f"{step:06d}" / "pretrained_model"
            model.mkdir(parents=True)
            save_file({"w": torch.zeros(3, 4), "b": torch.zeros(5)}, model / "model.safetensors")
            rows.append({"step": step, "elapsed_s": 60.0 * minutes, "path": str(model.parent)})
        return {"stopped": True, "wall_s": budget_s, "checkpoints": rows}

    def eval(self, args, log):
        flags = dict(a[2:].split("=", 1) for a in args[1:])
        self.evaluated.append(flags)
        n = int(flags["eval.n_episodes"])
        patchwam = "PatchWAM" in flags["policy.path"]
        told_other = "env.task_description_override" in flags
        pc = (0.0 if told_other else 100.0) if patchwam else 50.0
        out = Path(flags["output_dir"])
        out.mkdir(parents=True)
        # lerobot-eval's layout; each episode's max reward: its seed's offset in the block
        rewards = [float(i) for i in range(n)]
        successes = [i < round(pc / 100 * n) for i in range(n)]
        info = {
            "per_task": [
                {"metrics": {"max_rewards": rewards, "successes": successes, "sum_rewards": rewards}}
            ],
            "overall": {"pc_success": pc, "n_episodes": n},
        }
        (out / "eval_info.json").write_text(json.dumps(info))


def run_comparison(argv, monkeypatch, fake):
    monkeypatch.setattr(training, "train_for", fake.train_for)
    monkeypatch.setattr(evaluation, "run", fake.eval)
    monkeypatch.setattr(comparison_report, "chunk_latency", lambda ckpt: 0.25)
    monkeypatch.setattr(evaluation, "zero_action_success", fake.zero_action)
    monkeypatch.setattr(
        policy_comparison,
        "fit_codec",
        lambda data, codec, patch_size, token_dim, **composed: (
            fake.codecs.append((codec.name, patch_size, token_dim)),
            fake.composed.append(composed),
            codec.mkdir(parents=True),
        ),
    )
    policy_comparison.main(argv)


@pytest.mark.slow
def test_every_model_is_trained_for_the_same_budget_and_evaluated_on_the_same_seeds(tmp_path, monkeypatch):
    fake = FakeCLIs()
    argv = ["--output", str(tmp_path), "--tasks", "reach-v3", "FetchReach", "--episodes", "1"]
    argv += ["--image-size", "32", "--budget-minutes", "0.5", "--eval-every-minutes", "0.2"]
    argv += ["--seeds", "0", "1", "--peer-seeds", "0", "--eval-seed", "1000"]
    argv += [
        "--token-dim",
        "96",
        "--eval-episodes",
        "4",
        "--curve-eval-episodes",
        "2",
        "--peer-flags",
        "act:--policy.dim_model=64",
    ]
    run_comparison(argv, monkeypatch, fake)
    # 2 tasks x (PatchWAM seeds 0 and 1, ACT, Diffusion Policy), each for 30 s with marks at 12 and 24 s
    assert len(fake.trained) == 8 and {(b, m) for _, b, m in fake.trained} == {(30.0, (12.0, 24.0))}
    act = next(a for a, _, _ in fake.trained if "--policy.type=act" in a)
    assert "--policy.dim_model=64" in act and "--policy.dim_model=256" not in act  # overridden
    assert "--policy.pretrained_backbone_weights=null" in act and "--policy.n_action_steps=20" in act
    patchwam = [a for a, _, _ in fake.trained if any(x.startswith("--config_path=") for x in a)]
    assert all("--policy.image_size=[32,32]" in a for a in patchwam)  # the recorded frames' size
    assert fake.codecs == [("reach-v3", 8, 96), ("FetchReach", 8, 96)]  # one codec per task, as asked
    assert len(patchwam) == 4 and {x for a in patchwam for x in a if x.startswith("--seed=")} == {
        "--seed=0",
        "--seed=1",
    }
    # each checkpoint on the same seeds, for the task's longest demonstration plus 50%
    assert len(fake.evaluated) == 16 and {e["seed"] for e in fake.evaluated} == {"1000"}
    # the earlier curve point on the first 2 of those episodes, the final checkpoint on all 4
    assert sorted(e["eval.n_episodes"] for e in fake.evaluated) == ["2"] * 8 + ["4"] * 8
    for task, env_type in (("reach-v3", "patchwam_metaworld"), ("FetchReach", "patchwam_fetch")):
        longest = max(longest_demonstrations(tmp_path / "data" / task).values())
        mine = [e for e in fake.evaluated if e["env.task"] == task]
        assert {(e["env.type"], e["env.episode_length"]) for e in mine} == {
            (env_type, str(evaluation_episode_length(longest)))
        }
    result = json.loads((tmp_path / "results.json").read_text())
    rows = result["rows"]
    assert (
        len(rows) == 8 and {r["updates"] for r in rows} == {200} and {r["parameters"] for r in rows} == {17}
    )
    assert {r["train_s"] for r in rows} == {600.0} and {r["chunk_s"] for r in rows} == {0.25}
    assert [c["minutes"] for c in rows[0]["curve"]] == [5.0, 10.0]
    assert [c["episodes"] for c in rows[0]["curve"]] == [2, 4]
    pooled = result["pooled"]
    assert pooled["PatchWAM"]["success"] == 1.0 and pooled["PatchWAM"]["episodes"] == 16
    assert pooled["ACT"]["success"] == 0.5 and pooled["ACT"]["ci95"][0] < 0.5 < pooled["ACT"]["ci95"][1]
    # the median max reward over the final checkpoint's 4 episodes (one block, rewards 0, 1, 2, 3)
    assert {r["max_reward"] for r in rows} == {1.5}
    assert (
        "| reach-v3 | easy | ACT | 0 | own | 50% (15-85) | 1.50 | 200 |"
        in (tmp_path / "results.md").read_text()
    )
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    # the zero action's floor, once a task, on the evaluation's seeds and episode length
    lengths = {r["task"]: r["episode_length"] for r in rows}
    assert sorted(fake.zero) == sorted((t, 32, 4, 1000, n) for t, n in lengths.items())
    assert result["zero_action"] == {"reach-v3": 0.0, "FetchReach": 0.25}
    assert f"| FetchReach | {lengths['FetchReach']} | 25% (5-70) |" in (tmp_path / "results.md").read_text()
    # every row keeps its final evaluation's episodes, the command that trained it and its machine
    assert [e["seed"] for e in rows[0]["per_episode"]] == [1000, 1001, 1002, 1003]
    assert all(r["train_command"][0] == "lerobot-train" and r["eval_seed"] == 1000 for r in rows)
    # and the tables come back from the results file alone, exactly
    policy_comparison.main(
        ["--output", str(tmp_path / "rebuilt"), "--report-only", "--from", str(tmp_path / "results.json")]
    )
    assert (tmp_path / "rebuilt" / "results.md").read_text() == (tmp_path / "results.md").read_text()
    # resumed: the data, the trainings and every evaluated block are reused
    fake.trained.clear(), fake.evaluated.clear()
    run_comparison(argv, monkeypatch, fake)
    assert fake.trained == [] and fake.evaluated == [] and len(fake.zero) == 2  # the floor kept too
    assert json.loads((tmp_path / "results.json").read_text())["rows"] == rows
    # a second process given other tasks writes tables of every finished run in the folder
    argv.remove("reach-v3")
    run_comparison(argv, monkeypatch, fake)
    assert fake.trained == [] and json.loads((tmp_path / "results.json").read_text())["rows"] == rows
    # --report-only: the tables again, a latency measured where a run has none, nothing trained
    assert (tmp_path / "results.md").read_text().count("| 0.250 |") == 8
    (tmp_path / "runs" / "reach-v3" / "ACT_seed0" / "latency.json").unlink()
    monkeypatch.setattr(comparison_report, "chunk_latency", lambda ckpt: 0.5)
    policy_comparison.main([*argv, "--report-only"])
    assert fake.trained == [] and fake.evaluated == []
    assert (
        "| reach-v3 | easy | ACT | 0 | own | 50% (15-85) | 1.50 | 200 | 10.0 |"
        in (tmp_path / "results.md").read_text()
    )
    assert (tmp_path / "results.md").read_text().count("| 0.250 |") == 7
    # a model that has not finished a task yet: the pools are over the tasks all models finished
    (tmp_path / "runs" / "FetchReach" / "ACT_seed0" / "rows.json").unlink()
    policy_comparison.main([*argv, "--report-only"])
    pooled = json.loads((tmp_path / "results.json").read_text())["pooled"]
    assert pooled["ACT"]["episodes"] == 4 and pooled["PatchWAM"]["episodes"] == 8  # reach-v3 only


@pytest.mark.slow
def test_the_rerun_rule_lists_every_redo_and_a_folder_keeps_to_one_kind_of_machine(tmp_path, monkeypatch):
    fake = FakeCLIs()
    argv = ["--output", str(tmp_path), "--tasks", "reach-v3", "--models", "ACT", "--seeds", "0", "1"]
    argv += ["--episodes", "1", "--image-size", "32", "--budget-minutes", "0.5", "--eval-episodes", "2"]
    run_comparison(argv, monkeypatch, fake)
    assert len(fake.trained) == 2 and "Redone: none." in (tmp_path / "results.md").read_text()
    with pytest.raises(SystemExit, match="--reason"):
        run_comparison([*argv, "--redo", "reach-v3/ACT_seed1"], monkeypatch, fake)
    with pytest.raises(SystemExit, match="no finished run"):
        run_comparison([*argv, "--redo", "reach-v3/ACT_seed7", "--reason", "crashed"], monkeypatch, fake)
    fake.trained.clear()
    run_comparison([*argv, "--redo", "reach-v3/ACT_seed1", "--reason", "shared its core"], monkeypatch, fake)
    # that run alone trained again, on its own seed; the redo listed with what it had scored
    assert len(fake.trained) == 1 and "--seed=1" in fake.trained[0][0]
    result = json.loads((tmp_path / "results.json").read_text())
    (entry,) = result["redo"]
    assert entry["run"] == "reach-v3/ACT_seed1" and entry["reason"] == "shared its core"
    assert [e["seed"] for e in entry["rows"][0]["per_episode"]] == [7000, 7001]
    md = (tmp_path / "results.md").read_text()
    assert md.rstrip().endswith("Redone: reach-v3/ACT_seed1 (shared its core).")
    policy_comparison.main(
        ["--output", str(tmp_path / "rebuilt"), "--report-only", "--from", str(tmp_path / "results.json")]
    )
    assert (tmp_path / "rebuilt" / "results.md").read_text() == md
    # a fresh clone restoring the published file keeps its redo log
    fresh = tmp_path / "fresh"
    policy_comparison.main(
        [*argv[2:], "--output", str(fresh), "--report-only", "--restore", str(tmp_path / "results.json")]
    )
    assert (
        (fresh / "results.md").read_text().rstrip().endswith("Redone: reach-v3/ACT_seed1 (shared its core).")
    )
    # a run made on another kind of machine: the folder refuses new runs before any training
    rows_file = tmp_path / "runs" / "reach-v3" / "ACT_seed0" / "rows.json"
    rows = json.loads(rows_file.read_text())
    rows_file.write_text(json.dumps([r | {"machine": r["machine"] | {"cpu": "another CPU"}} for r in rows]))
    (tmp_path / "runs" / "reach-v3" / "ACT_seed1" / "rows.json").unlink()
    fake.trained.clear()
    with pytest.raises(SystemExit, match="another kind of machine"):
        run_comparison(argv, monkeypatch, fake)
    assert fake.trained == []


@pytest.mark.slow
def test_multitask_trains_one_model_and_evaluates_it_per_task_and_with_the_wrong_instruction(
    tmp_path, monkeypatch
):
    tasks = ("reach-v3", "drawer-open-v3", "button-press-topdown-v3")
    monkeypatch.setattr(policy_comparison, "MT10_TASKS", tasks)
    fake = FakeCLIs()
    common = ["--episodes", "1", "--image-size", "32", "--seeds", "0", "--eval-episodes", "2"]
    single = tmp_path / "single"  # a single-task PatchWAM on one of the tasks, for the report
    run_comparison(
        ["--output", str(single), "--tasks", "drawer-open-v3", "--models", "PatchWAM", *common],
        monkeypatch,
        fake,
    )
    fake = FakeCLIs()
    argv = ["--multitask", "--output", str(tmp_path), "--single-task-output", str(single), *common]
    run_comparison(argv, monkeypatch, fake)
    assert len(fake.trained) == 2  # one PatchWAM, one ACT, on the one dataset of all tasks
    assert all(f"--dataset.root={tmp_path / 'data' / 'mt10'}" in a for a, _, _ in fake.trained)
    wrong = {
        e["env.task"]: e["env.task_description_override"]
        for e in fake.evaluated
        if "env.task_description_override" in e
    }
    # every episode is told the next task's instruction, and only PatchWAM is (ACT takes none)
    assert wrong == {t: TASK_DESCRIPTIONS[tasks[(i + 1) % 3]] for i, t in enumerate(tasks)}
    assert all("PatchWAM" in e["policy.path"] for e in fake.evaluated if "env.task_description_override" in e)
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert {(r["model"], r["instruction"]) for r in rows} == {
        ("PatchWAM", "own"),
        ("PatchWAM", "wrong"),
        ("ACT", "own"),
    }
    assert len(rows) == 9
    md = (tmp_path / "results.md").read_text()
    assert "| drawer-open-v3 | 0 | 100% (34-100) | 0% (0-66) | -100 |" in md
    # beside the single-task run of the same model on the same seeds; no single-task ACT, no ACT line
    side = [line for line in md.splitlines() if line.startswith("| drawer-open-v3 | PatchWAM |")]
    assert side == ["| drawer-open-v3 | PatchWAM | 100% (34-100) | 200 | 0 | 100% (34-100) | 200 |"]
    assert not any(
        line.startswith(("| reach-v3 | PatchWAM |", "| drawer-open-v3 | ACT |")) for line in md.splitlines()
    )


@pytest.mark.slow
def test_the_world_model_is_scored_at_every_patchwam_checkpoint_once_on_held_out_episodes(
    tmp_path, monkeypatch
):
    scored = []

    def score(checkpoint, heldout, preview_path=None):
        scored.append((Path(checkpoint).parent.name, Path(heldout), preview_path))
        base = int(Path(checkpoint).parent.name) / 10  # 10 at update 100, 20 at 200
        names = ("sampled", "mean_path", "copy")
        return {f"{n}_{m}": base + i for i, n in enumerate(names) for m in ("psnr", "ssim")}

    monkeypatch.setattr(policy_comparison, "future_frame_metrics", score)
    argv = ["--output", str(tmp_path), "--tasks", "reach-v3", "--episodes", "1", "--image-size", "32"]
    argv += ["--budget-minutes", "0.5", "--eval-every-minutes", "0.2", "--seeds", "0", "--eval-episodes", "2"]
    argv += ["--models", "PatchWAM", "ACT", "--world-model"]
    run_comparison(argv, monkeypatch, FakeCLIs())
    # PatchWAM's two checkpoints, ACT's none, on episodes recorded apart from the training data
    run_dir = tmp_path / "runs" / "reach-v3" / "PatchWAM_seed0"
    assert [(c, h) for c, h, _ in scored] == [("000100", tmp_path / "data" / "reach-v3-heldout")] + [
        ("000200", tmp_path / "data" / "reach-v3-heldout")
    ]
    assert [p for *_, p in scored] == [None, run_dir / "future_frames.png"]  # the final one's preview
    heldout = LeRobotDataset("local/heldout", root=tmp_path / "data" / "reach-v3-heldout")
    assert heldout.num_episodes == policy_comparison.HELDOUT_EPISODES
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    patchwam = next(r for r in rows if r["model"] == "PatchWAM")
    assert [c["world_model"]["mean_path_psnr"] for c in patchwam["curve"]] == [11.0, 21.0]
    assert patchwam["world_model"]["copy_ssim"] == 22.0
    assert not any("world_model" in r for r in rows if r["model"] == "ACT")
    md = (tmp_path / "results.md").read_text()
    assert "| reach-v3 | 0 | 10 | 200 | 20.00 / 20.000 | 21.00 / 21.000 | 22.00 / 22.000 | - |" in md
    scored.clear()  # resumed: every checkpoint was scored already
    run_comparison(argv, monkeypatch, FakeCLIs())
    assert (
        scored == []
        and "| reach-v3 | 0 | 5 | 100 | 10.00 / 10.000 |" in (tmp_path / "results.md").read_text()
    )


@pytest.mark.slow
def test_the_told_task_check_evaluates_each_pair_half_open_told_its_own_and_its_partners_instruction(
    tmp_path, monkeypatch
):
    tasks = ("drawer-open-v3", "drawer-close-v3")
    monkeypatch.setattr(policy_comparison, "MT10_TASKS", tasks)
    fake = FakeCLIs()
    common = ["--episodes", "1", "--image-size", "32", "--seeds", "0", "--eval-episodes", "2"]
    run_comparison(["--multitask", "--output", str(tmp_path), *common], monkeypatch, fake)
    halfway = [e for e in fake.evaluated if e.get("env.start_halfway") == "true"]
    told = {
        (e["env.task"], "PatchWAM" in e["policy.path"], e.get("env.task_description_override"))
        for e in halfway
    }
    assert told == {
        ("drawer-open-v3", True, None),
        ("drawer-open-v3", True, TASK_DESCRIPTIONS["drawer-close-v3"]),
        ("drawer-open-v3", False, None),  # ACT takes no instruction: its own only
        ("drawer-close-v3", True, None),
        ("drawer-close-v3", True, TASK_DESCRIPTIONS["drawer-open-v3"]),
        ("drawer-close-v3", False, None),
    }
    md = (tmp_path / "results.md").read_text()
    assert "| drawer-open-v3 | PatchWAM | 0 | 100% (34-100) | 0% (0-66) | -100 |" in md
    assert "| drawer-close-v3 | ACT | 0 | 50% (9-91) | - | - |" in md
    # the half-open rows stay out of the pools of the own and wrong instructions
    pooled = json.loads((tmp_path / "results.json").read_text())["pooled"]
    assert set(pooled) == {"PatchWAM, own instruction", "PatchWAM, wrong instruction", "ACT, own instruction"}


@pytest.mark.slow
def test_the_chunk_latency_of_a_saved_checkpoint_is_measured_on_its_own_input_shapes():
    fixture = Path(__file__).parent / "fixtures" / "patchwam_tiny_7576c00"
    assert 0 < timing.chunk_latency(fixture, repeats=2) < 30


def test_the_pool_weighs_every_task_the_same_however_many_seeds_it_has():
    row = lambda task, success: {"task": task, "success": success, "episodes": 20}  # noqa: E731
    p = stats.pooled([row("a", 1.0), row("a", 0.8), row("b", 0.0)])
    assert p["success"] == pytest.approx(0.45)  # (0.9 + 0.0) / 2, not 36 of 60
    assert p["episodes"] == 60
    assert p["ci95"] == pytest.approx(list(stats.wilson_interval(18, 40)))


@pytest.mark.slow
def test_a_published_results_file_restores_its_runs_and_only_under_the_same_protocol(tmp_path, monkeypatch):
    fake = FakeCLIs()
    argv = ["--tasks", "reach-v3", "--models", "ACT", "--episodes", "1", "--image-size", "32"]
    argv += ["--budget-minutes", "0.5", "--eval-episodes", "2", "--seeds", "0"]
    run_comparison(["--output", str(tmp_path / "a"), *argv], monkeypatch, fake)
    published = tmp_path / "published.json"
    shutil.copy(tmp_path / "a" / "results.json", published)  # the checkpoints are not published
    rows = json.loads(published.read_text())["rows"]
    # a fresh checkout: the published run is reported as it was, and not trained or evaluated again
    fake.trained.clear(), fake.evaluated.clear()
    new = ["--output", str(tmp_path / "b"), *argv, "--restore", str(published)]
    run_comparison([*new, "--report-only"], monkeypatch, fake)
    assert json.loads((tmp_path / "b" / "results.json").read_text())["rows"] == rows
    # a new model added beside it is trained; the restored run still is not
    run_comparison([*new, "--models", "ACT", "PatchWAM", "--seeds", "0"], monkeypatch, fake)
    assert len(fake.trained) == 1 and any(a.startswith("--config_path=") for a in fake.trained[0][0])
    b = json.loads((tmp_path / "b" / "results.json").read_text())["rows"]
    assert [r["model"] for r in b] == ["PatchWAM", "ACT"] and b[1] == rows[0]
    # another protocol (a longer budget) is refused, naming what differs, and writes nothing
    other = ["--output", str(tmp_path / "c"), *argv, "--restore", str(published), "--budget-minutes", "17"]
    with pytest.raises(SystemExit, match=r"another protocol \(budget_minutes 0.5 there, 17.0 here\)"):
        run_comparison([*other, "--report-only"], monkeypatch, fake)
    assert not (tmp_path / "c" / "runs").exists()
    # so are runs trained with other settings: as the file records them, and as each row's command ran
    tuned = ["--output", str(tmp_path / "d"), *argv, "--peer-flags", "act:--optimizer.lr=3e-4"]
    with pytest.raises(SystemExit, match=r"other settings \(act --optimizer.lr None there, 3e-4 here; "):
        run_comparison([*tuned, "--restore", str(published), "--report-only"], monkeypatch, fake)
    unrecorded = json.loads(published.read_text())
    del unrecorded["args"]["flags"]
    unrecorded["args"]["settings"] = "sweep.json"  # a sweep's choice, from before the flags were kept
    (tmp_path / "unrecorded.json").write_text(json.dumps(unrecorded))
    with pytest.raises(SystemExit, match=r"\(ACT seed 0 on reach-v3 ran without --optimizer.lr=3e-4\)"):
        run_comparison([*tuned, "--restore", str(tmp_path / "unrecorded.json")], monkeypatch, fake)
    assert not (tmp_path / "d" / "runs").exists()


@pytest.mark.slow
def test_a_variant_is_set_beside_the_same_runs_of_another_under_the_same_protocol(tmp_path, monkeypatch):
    fake = FakeCLIs()
    argv = ["--tasks", "reach-v3", "drawer-open-v3", "--models", "ACT", "--episodes", "1"]
    argv += ["--image-size", "32", "--budget-minutes", "0.5", "--eval-episodes", "2", "--seeds", "0"]
    run_comparison(["--output", str(tmp_path / "base"), *argv], monkeypatch, fake)
    base = tmp_path / "base.json"
    published = json.loads((tmp_path / "base" / "results.json").read_text())
    # reach-v3 there: 0 of 2; here (the fake): 1 of 2
    reach = next(r for r in published["rows"] if r["task"] == "reach-v3")
    reach |= {"success": 0.0, "ci95": list(stats.wilson_interval(0, 2))}
    base.write_text(json.dumps(published))
    variant = ["--output", str(tmp_path / "variant"), *argv, "--peer-flags", "act:--policy.dim_model=128"]
    run_comparison([*variant, "--versus", str(base)], monkeypatch, fake)
    assert any("--policy.dim_model=128" in a for a in fake.trained[-1][0])
    md = (tmp_path / "variant" / "results.md").read_text()
    assert "peer flags there: none; here: act:--policy.dim_model=128" in md
    assert "| reach-v3 | ACT | 0 | own | 50% (9-91) | 200 | 0% (0-66) | 200 | +50 |" in md
    assert "| drawer-open-v3 | ACT | 0 | own | 50% (9-91) | 200 | 50% (9-91) | 200 | +0 |" in md
    assert "| pooled (2 runs) | ACT | | own | 50% (" in md and md.rstrip().endswith(
        "| +25 |\n\nRedone: none."
    )
    # another protocol is refused, naming what differs, before anything is trained
    fake.trained.clear()
    with pytest.raises(SystemExit, match=r"--versus .*another protocol \(eval_episodes 2 there, 4 here\)"):
        run_comparison(
            [*variant, "--eval-episodes", "4", "--models", "PatchWAM", "--seeds", "0", "--versus", str(base)],
            monkeypatch,
            fake,
        )
    assert fake.trained == []


@pytest.mark.slow
def test_every_model_runs_the_sweeps_choice_on_every_seed_and_the_differences_have_intervals(
    tmp_path, monkeypatch
):
    sweep = tmp_path / "sweep.json"
    chosen = {"optimizer.lr": "3e-4", "scheduler.type": "wall_clock_cosine", "scheduler.budget_s": "1020.0"}
    chosen["batch_size"] = "32"
    sweep.write_text(
        json.dumps({"chosen": {"ACT": {"setting": "lr 3e-4", "score": [1, 1], "flags": chosen}}})
    )
    fake = FakeCLIs()
    argv = ["--output", str(tmp_path / "out"), "--tasks", "reach-v3", "--models", "PatchWAM", "ACT"]
    argv += ["--episodes", "1", "--image-size", "32", "--budget-minutes", "0.5", "--eval-episodes", "8"]
    argv += ["--seeds", "0", "1", "--settings", str(sweep)]
    run_comparison(argv, monkeypatch, fake)
    # both models on both seeds, on the table's own evaluation seeds
    seeds = sorted(
        (
            next(x for x in a if x.startswith("--policy.type=") or x.startswith("--config_path=")).split("=")[
                0
            ],
            next(x for x in a if x.startswith("--seed=")),
        )
        for a, _, _ in fake.trained
    )
    assert seeds == [
        ("--config_path", "--seed=0"),
        ("--config_path", "--seed=1"),
        ("--policy.type", "--seed=0"),
        ("--policy.type", "--seed=1"),
    ]
    assert {e["seed"] for e in fake.evaluated} == {str(policy_comparison.TABLE_SEED)}
    act = [a for a, _, _ in fake.trained if "--policy.type=act" in a]
    assert all("--optimizer.lr=3e-4" in a and "--scheduler.budget_s=30.0" in a for a in act)  # this budget
    result = json.loads((tmp_path / "out" / "results.json").read_text())
    d = result["differences"]["ACT"]
    # PatchWAM 8 of 8 on each seed against ACT's 4 of 8: +50 points, the interval above zero
    assert d["pooled"]["difference"] == pytest.approx(0.5) and d["pooled"]["ci95"][0] > 0
    assert d["pooled"]["runs"] == [2, 2] and d["pooled"]["episodes"] == [16, 16]
    md = (tmp_path / "out" / "results.md").read_text()
    assert "| reach-v3 | +50 (" in md and "Against ACT: ahead on reach-v3; pooled, ahead." in md
    assert "per training on one core, batch PatchWAM 8, ACT 32;" in md  # each model's own batch
    # a sweep that has chosen nothing is refused by name
    sweep.write_text(json.dumps({"chosen": {}}))
    with pytest.raises(SystemExit, match="chosen no setting yet"):
        run_comparison(argv, monkeypatch, fake)


@pytest.mark.slow
def test_a_peer_chosen_with_enlarged_frames_trains_on_the_same_episodes_enlarged_and_is_evaluated_so(
    tmp_path, monkeypatch
):
    sweep = tmp_path / "sweep.json"
    chosen = {"ACT": {"setting": "4x4 feature map", "score": [1, 1], "flags": {"upsample": "2"}}}
    sweep.write_text(json.dumps({"chosen": chosen}))
    fake = FakeCLIs()
    argv = ["--output", str(tmp_path / "out"), "--tasks", "reach-v3", "--models", "PatchWAM", "ACT"]
    argv += ["--episodes", "1", "--image-size", "16", "--budget-minutes", "0.5", "--eval-episodes", "2"]
    run_comparison([*argv, "--settings", str(sweep)], monkeypatch, fake)
    data = tmp_path / "out" / "data"
    act, patchwam = (
        next(a for a, _, _ in fake.trained if any(x.startswith(key) for x in a))
        for key in ("--policy.type=act", "--policy.vae_path")
    )
    assert f"--dataset.root={data / 'reach-v3_x2'}" in act and not any("upsample" in x for x in act)
    assert f"--dataset.root={data / 'reach-v3'}" in patchwam
    large, small = (LeRobotDataset("local/d", root=data / n) for n in ("reach-v3_x2", "reach-v3"))
    assert large[0]["observation.image"].shape == (3, 32, 32)
    torch.testing.assert_close(large.hf_dataset["action"], small.hf_dataset["action"])  # the same episodes
    shown = {
        ("ACT" in e["policy.path"], e.get("env.upsample"), e["env.observation_height"])
        for e in fake.evaluated
    }
    assert shown == {(True, "2", "32"), (False, None, "16")}
    with pytest.raises(SystemExit, match="for PatchWAM: its codec"):
        run_comparison([*argv, "--peer-flags", "patchwam:--upsample=2"], monkeypatch, fake)


@pytest.mark.slow
def test_a_libero_suite_trains_one_policy_per_model_and_evaluates_each_task_in_lerobots_libero_env(
    tmp_path, monkeypatch
):
    # LIBERO-Object's ten tasks stood in for (hf-libero lives in .venv-libero): instructions, a dataset
    # of its two views, and the CLIs
    said = {t: f"pick up object {t[-1]} and place it in the basket" for t in resolve_tasks("libero_object")}
    monkeypatch.setattr(policy_comparison, "description", said.__getitem__)
    monkeypatch.setattr(policy_comparison, "require_libero", lambda command: None)
    recorded = []
    monkeypatch.setattr(
        peers,
        "record",
        lambda tasks, data, *a, **k: (
            recorded.append(tasks),
            tiny_libero_dataset(data, 1, 6, tuple(said[t] for t in tasks)),
        ),
    )
    fake = FakeCLIs()
    argv = ["--output", str(tmp_path), "--tasks", "libero_object", "--seeds", "0", "--eval-episodes", "2"]
    run_comparison([*argv, "--image-size", "32", "--budget-minutes", "0.5"], monkeypatch, fake)
    assert recorded == [list(said)]  # one dataset of the suite's ten tasks
    # one training per model, on it; PatchWAM composes the two views side by side, as the paper on LIBERO
    assert len(fake.trained) == 3
    assert all(f"--dataset.root={tmp_path / 'data' / 'libero_object'}" in a for a, _, _ in fake.trained)
    (patchwam,) = [a for a, _, _ in fake.trained if any(x.startswith("--config_path=") for x in a)]
    layout = [["observation.images.image", "observation.images.image2"]]
    assert "--policy.image_size=[32,64]" in patchwam
    assert f"--policy.camera_layout={json.dumps(layout, separators=(',', ':'))}" in patchwam
    assert fake.composed == [{"image_size": [32, 64], "row_heights": None, "camera_layout": layout}]
    # each task evaluated on its own in LeRobot's libero env, scenes drawn from the seeds, 280 steps
    for i, task in enumerate(said):
        mine = [e for e in fake.evaluated if e.get("env.task_ids") == f"[{i}]"]
        assert len(mine) == 6  # 3 models x the 2 checkpoints
        assert {
            (e["env.type"], e["env.task"], e["env.init_states"], e["env.episode_length"]) for e in mine
        } == {("libero", "libero_object", "false", "280")}
        assert not any("env.outcomes_path" in e for e in mine)
    result = json.loads((tmp_path / "results.json").read_text())
    assert len(result["rows"]) == 30 and {r["difficulty"] for r in result["rows"]} == {"libero_object"}
    assert (tmp_path / "runs" / "libero_object" / "ACT_seed0" / "eval_libero_object-3_own_200").is_dir()
    # the zero action is not run on LIBERO, and the table says so
    assert fake.zero == [] and set(result["zero_action"].values()) == {None}
    assert "| libero_object/3 | 280 | not measured" in (tmp_path / "results.md").read_text()
    # LIBERO and MetaWorld live in two environments: one comparison holds one of them
    with pytest.raises(SystemExit, match="mixes LIBERO"):
        policy_comparison.main(["--output", str(tmp_path / "mixed"), "--tasks", "libero_object", "reach-v3"])


def test_a_libero_comparison_outside_liberos_environment_says_where_to_run_it(tmp_path):
    try:
        import libero.libero  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("LIBERO is installed in this environment")
    with pytest.raises(
        SystemExit, match=r"make libero.*\.venv-libero/bin/python -m benchmarks.policy_comparison"
    ):
        policy_comparison.main(["--output", str(tmp_path), "--tasks", "libero_object"])
    assert not (tmp_path / "data").exists()  # refused before anything was recorded


def test_the_bootstrap_interval_widens_with_the_spread_between_training_seeds():
    steady = {"t": [[1.0] * 10 + [0.0] * 10] * 3}  # 50% on every seed
    spread = {"t": [[1.0] * 20, [0.0] * 20, [1.0] * 10 + [0.0] * 10]}  # 50% on average, seeds apart
    floor = {"t": [[0.0] * 20] * 3}
    a, b = stats.bootstrap_difference(steady, floor), stats.bootstrap_difference(spread, floor)
    assert a["difference"] == pytest.approx(0.5) == b["difference"]
    width = lambda d: d["ci95"][1] - d["ci95"][0]  # noqa: E731
    assert width(b) > 1.5 * width(a)
    assert stats.verdict(a) == "ahead" and stats.verdict({"ci95": [-0.1, 0.2]}) == "no detectable difference"
    assert stats.verdict({"ci95": [-0.3, -0.05]}) == "behind"
    with pytest.raises(ValueError, match="same episodes"):
        stats.bootstrap_difference({"t": [[1.0], [1.0, 0.0]]}, floor)


@pytest.mark.parametrize(
    "name",
    [
        "policy_comparison_tuned.json",
        "grasp_curves_2cam.json",
        "grasp_curves_2cam_basketball.json",
        "grasp_probe_uniform_weight.json",
        "grasp_probe_regression.json",
    ],
)
def test_a_published_comparison_rebuilds_from_its_file_as_results_md_reports_it(tmp_path, name):
    root = Path(__file__).parents[1]
    published = root / "benchmarks" / "results" / name
    policy_comparison.main(["--output", str(tmp_path), "--report-only", "--from", str(published)])
    table = [
        line
        for line in (tmp_path / "results.md").read_text().splitlines()
        if line.startswith("| ") and "---" not in line
    ]
    results = (root / "benchmarks" / "RESULTS.md").read_text()
    assert [line for line in table if line not in results] == []
    # every row keeps its evaluation's episodes, on the table's own seeds, and the command that trained it
    published = json.loads(published.read_text())
    first = published["args"]["eval_seed"]
    assert name != "policy_comparison_tuned.json" or first == policy_comparison.TABLE_SEED
    for r in published["rows"]:  # each run has its row in the run table and in the grasps table
        run = f"| {r['task']} | {r['difficulty']} | {r['model']} | {r['seed']} | {r['instruction']} |"
        assert any(line.startswith(run) for line in table)
        assert any(line.startswith(f"| {r['task']} | {r['model']} | {r['seed']} | ") for line in table)
        seeds = [e["seed"] for e in r["per_episode"]]
        assert seeds == list(range(first, first + 20))
        assert r["train_command"][0] == "lerobot-train" and r["machine"]["fp32_gflops"] > 0
        # each model's --peer-flags reached its training (a probe's control is in its command)
        for flag in published["args"].get("peer_flags") or []:
            model, _, option = flag.partition(":")
            if peers.POLICY_TYPES[r["model"]] == model:
                assert option in r["train_command"]


def test_patchwam_composes_two_cameras_in_the_papers_layout_or_with_a_taller_lower_row():
    from argparse import Namespace

    def frame_flags(**kw):
        args = Namespace(image_size=64, batch_size=8, flags={"patchwam": {}}, **kw)
        cmd = peers.train_command("PatchWAM", Path("d"), Path("c"), Path("r"), 0, args, task="pick-place-v3")
        return [a for a in cmd if a.startswith(("--policy.image_size", "--policy.camera_row_heights"))]

    assert frame_flags() == ["--policy.image_size=[64,64]"]  # one camera: the square frame
    two = "corner2,gripperPOV"
    assert frame_flags(cameras=two) == [
        "--policy.image_size=[96,64]",
        "--policy.camera_row_heights=[64,32]",
    ]  # the scene over the wrist view at half height
    assert frame_flags(cameras=two, lower_row_height=64) == [
        "--policy.image_size=[128,64]",
        "--policy.camera_row_heights=[64,64]",
    ]
    assert peers.patchwam_frame(64, two, "pick-place-v3", 64) == peers.Frame([128, 64], [64, 64])
    assert "lower_row_height" in comparison_report.PROTOCOL  # a folder's runs keep to one layout
