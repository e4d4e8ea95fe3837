"""The declared pretraining experiment's bookkeeping (recording, lerobot-train and lerobot-eval
stood in for): what each run trains from, on what, for how long, and what its report says."""

import json
from pathlib import Path

import pytest
from test_tuning_sweep import FakeCLIs

import lerobot_patchwam.world_model.scoring as scoring
from benchmarks import pretraining
from benchmarks.harness import evaluation, training
from benchmarks.harness.peers import description
from lerobot_patchwam.sim.tasks import MT10_TASKS


class Fakes(FakeCLIs):
    """Stand-ins for the recorder, the mixer, the codec fit, lerobot-train (the sweep's: one
    checkpoint at update 300) and lerobot-eval."""

    def __init__(self, monkeypatch):
        super().__init__(monkeypatch)
        self.recorded = []

    def record(self, task, root, episodes, image_size, seed=0, action_noise=0.0, **kw):
        self.recorded.append({"task": task, "episodes": episodes, "seed": seed, "noise": action_noise, **kw})
        Path(root).mkdir(parents=True)
        return {"episodes": episodes}

    def eval(self, args, log):
        flags = dict(a[2:].split("=", 1) for a in args[1:])
        self.evaluated.append(flags)
        variant = Path(flags["policy.path"]).parents[4].name  # finetune/TASK/VARIANT/seedK/train/...
        n = int(flags["eval.n_episodes"])
        wins = {"PatchWAM_mt10-video": n, "PatchWAM_mt10": n // 2}.get(variant, 0)
        out = Path(flags["output_dir"])
        out.mkdir(parents=True)
        metrics = {
            "successes": [i < wins for i in range(n)],
            "max_rewards": [1.0] * n,
            "sum_rewards": [1.0] * n,
        }
        info = {
            "per_task": [{"metrics": metrics}],
            "overall": {"pc_success": 100.0 * wins / n, "n_episodes": n},
        }
        (out / "eval_info.json").write_text(json.dumps(info))


@pytest.fixture
def fakes(monkeypatch):
    f = Fakes(monkeypatch)
    monkeypatch.setattr(pretraining, "record", f.record)
    monkeypatch.setattr(
        pretraining, "mix", lambda sources, root: Path(root).mkdir(parents=True) or {"sources": len(sources)}
    )
    monkeypatch.setattr(
        pretraining, "fit_codec", lambda data, codec, patch_size, token_dim: codec.mkdir(parents=True)
    )
    monkeypatch.setattr(pretraining, "longest_demonstrations", lambda root: {description(root.name): 100})
    monkeypatch.setattr(training, "train_for", f.train_for)
    monkeypatch.setattr(evaluation, "run", f.eval)
    psnr = {"sampled_psnr": 20.0, "copy_psnr": 18.0, "sampled_ssim": 0.6, "copy_ssim": 0.5}
    monkeypatch.setattr(scoring, "future_frame_metrics", lambda ckpt, heldout, preview_path=None: psnr)
    return f


def flags_of(args: list[str]) -> dict[str, str]:
    return dict(a[2:].split("=", 1) for a in args[1:])


def test_the_declared_tasks_keep_pretraining_video_and_evaluation_apart_and_runs_follow_their_inputs():
    assert not set(pretraining.NEW_TASKS) & (set(MT10_TASKS) | set(pretraining.VIDEO_TASKS))
    assert not set(pretraining.VIDEO_TASKS) & set(MT10_TASKS) and len(pretraining.VIDEO_TASKS) == 10
    runs = pretraining.declared_runs()
    ids = [r.id for r in runs]
    assert len(ids) == len(set(ids))
    per_task = len(pretraining.SEEDS) * (len(pretraining.VARIANTS) + len(pretraining.FEWER_DEMOS))
    assert sum(r.kind == "finetune" for r in runs) == len(pretraining.NEW_TASKS) * per_task
    for i, r in enumerate(runs):  # every input is made by an earlier run
        if r.kind == "finetune":
            p = r.params
            inputs = {f"data/{p['task']}", f"data/{p['task']}-heldout"}
            inputs |= (
                {f"pretrain/{p['model']}/{p['pretraining']}"} if p["pretraining"] else {f"codec/{p['task']}"}
            )
            inputs |= {f"data/{p['task']}-{p['demos']}"} if p["demos"] != pretraining.DEMOS else set()
            assert inputs <= set(ids[:i]), r.id
    assert [r.id for r in pretraining.selected(runs, ["pretrain/ACT/*"])] == ["pretrain/ACT/mt10"]


@pytest.mark.slow
def test_each_variant_trains_from_its_pretraining_for_its_budget_and_the_report_has_intervals(
    tmp_path, fakes
):
    argv = ["--output", str(tmp_path), "--eval-episodes", "4"]
    pretraining.main([*argv, "--only", "data/*", "codec/*", "pretrain/*", "finetune/basketball-v3/*"])

    video = [r for r in fakes.recorded if r.get("action_free")]
    assert [(r["episodes"], r["noise"]) for r in video] == [(20, 0.3), (10, 1.0)]
    assert all(r["task"] == ",".join(pretraining.VIDEO_TASKS) and not r["successful_only"] for r in video)
    pre, fine = fakes.trained[:3], [flags_of(a) for a in fakes.trained[3:]]
    assert len(fine) == 3 * (len(pretraining.VARIANTS) + len(pretraining.FEWER_DEMOS))
    for args in pre:  # 120 minutes each, on MT10 or MT10 + video, with PatchWAM's codec of that data
        f = flags_of(args)
        assert f["scheduler.budget_s"] == "7200.0" and f["dataset.root"].endswith(
            ("data/mt10", "data/mt10-video")
        )
    assert flags_of(pre[1])["policy.vae_path"].endswith("codec/mt10-video")
    for f in fine:
        assert f["scheduler.budget_s"] == "1020.0" and f["scheduler.type"] == "wall_clock_cosine"
        run = Path(f["output_dir"]).parent
        variant = run.parent.name
        if variant.endswith("scratch"):
            assert "policy.path" not in f
            assert variant != "PatchWAM_scratch" or f["policy.vae_path"].endswith("codec/basketball-v3")
        else:  # the pretrained checkpoint, its fields and codec kept
            source = "mt10-video" if "video" in variant else "mt10"
            model = variant.split("_")[0]
            assert f["policy.path"] == str(
                tmp_path
                / "pretrain"
                / model
                / source
                / "train"
                / "checkpoints"
                / "000300"
                / "pretrained_model"
            )
            assert "config_path" not in f and "policy.vae_path" not in f and "policy.type" not in f
        demos = "10" if variant.endswith("10demos") else "25" if variant.endswith("25demos") else None
        assert f["dataset.root"].endswith(f"basketball-v3-{demos}" if demos else "data/basketball-v3")
    assert {e["seed"] for e in fakes.evaluated} == {str(pretraining.EVAL_SEED)}

    report = (tmp_path / "report.md").read_text()
    assert "| PatchWAM_mt10-video | 100% (3 runs) | - | - | - |" in report
    assert "| ACT_mt10 | 0% (3 runs) |" in report
    row = next(
        line
        for line in report.splitlines()
        if line.startswith("| pretrained PatchWAM against pretrained ACT")
    )
    assert "| +50 |" in row and "ahead" in row
    assert "| 20.00 | 18.00 |" in report  # the world model's scores, PatchWAM runs only
    results = json.loads((tmp_path / "results.json").read_text())
    assert "world_model" in results["finetune/basketball-v3/PatchWAM_scratch/seed0"]
    assert "world_model" not in results["finetune/basketball-v3/ACT_scratch/seed0"]

    # resumed: nothing runs again
    fakes.trained.clear(), fakes.evaluated.clear()
    pretraining.main([*argv, "--only", "pretrain/*", "finetune/basketball-v3/*"])
    assert fakes.trained == [] and fakes.evaluated == []


def test_a_run_whose_inputs_are_missing_names_the_run_that_makes_them(tmp_path, fakes):
    with pytest.raises(SystemExit, match=r"run `--only 'data/assembly-v3'` first"):
        pretraining.main(["--output", str(tmp_path), "--only", "finetune/assembly-v3/ACT_scratch/seed0"])
    with pytest.raises(SystemExit, match="names no run"):
        pretraining.main(["--output", str(tmp_path), "--only", "finetune/nothing/*"])
    assert fakes.trained == []
