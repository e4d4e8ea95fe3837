"""The comparison script's bookkeeping: episodes evaluated in reusable blocks of seeds."""

import json
from argparse import Namespace
from pathlib import Path

import pytest
from helpers import lerobot_train, tiny_train_args

from benchmarks import compare_controls
from benchmarks.harness import evaluation


def test_evaluation_runs_only_new_blocks_and_weights_them_by_episodes(tmp_path, monkeypatch):
    calls = []

    def fake_eval(args, log):  # stands in for lerobot-eval: 1 success in every 2 episodes of a block
        out = Path(next(a for a in args if a.startswith("--output_dir=")).split("=", 1)[1])
        n = int(next(a for a in args if a.startswith("--eval.n_episodes=")).split("=", 1)[1])
        seed = int(next(a for a in args if a.startswith("--seed=")).split("=", 1)[1])
        calls.append((seed, n))
        out.mkdir(parents=True)
        (out / "eval_info.json").write_text(
            json.dumps({"overall": {"pc_success": 100.0 * (seed // 10 % 2), "n_episodes": n}})
        )

    monkeypatch.setattr(evaluation, "run", fake_eval)
    args = Namespace(task="drawer-open-v3", image_size=32, episode_length=20)
    # blocks of 10 seeds: 1000-1009 fail, 1010-1019 succeed, 1020-1024 fail
    assert evaluation.evaluate(tmp_path / "ck", tmp_path / "ev", args, 25) == 10 / 25
    assert calls == [(1000, 10), (1010, 10), (1020, 5)]
    calls.clear()
    assert evaluation.evaluate(tmp_path / "ck", tmp_path / "ev", args, 20) == 10 / 20
    assert calls == []  # both blocks are read back
    assert evaluation.evaluate(tmp_path / "ck", tmp_path / "ev", args, 30) == 10 / 30
    assert calls == [(1020, 10)]  # the 5-episode block is redone with 10


def run_main(module, argv, monkeypatch):
    monkeypatch.setattr("sys.argv", [module.__name__, *argv])
    module.main()


@pytest.mark.slow
def test_the_prepared_gpu_check_runs_end_to_end_at_tiny_size_on_cpu(tmp_path, monkeypatch):
    from benchmarks import gpu_check

    run_main(
        gpu_check,
        ["--backbone", "tiny", "--device", "cpu", "--repeats", "1", "--output", str(tmp_path)],
        monkeypatch,
    )
    result = json.loads((tmp_path / "results.json").read_text())
    assert all("step_s" in result[f"train_step_batch4_checkpointing_{c}"] for c in (False, True))
    for name in ("chunk_patchwam_noisy", "chunk_patchwam_clean", "chunk_patchwam_dual_clean"):
        assert (
            result[name]["K10"]["p50_s"] > 0 and result[name]["K20"]["tflop"] > result[name]["K10"]["tflop"]
        )
    # caching: the clean chunk does fewer FLOPs than the paper's mode at the same K
    assert result["chunk_patchwam_clean"]["K10"]["tflop"] < result["chunk_patchwam_noisy"]["K10"]["tflop"]


@pytest.mark.slow
def test_the_paper_scale_cpu_benchmark_runs_at_tiny_size(tmp_path, monkeypatch):
    from benchmarks import paper_scale_cpu

    run_main(paper_scale_cpu, ["--backbone", "tiny", "--output", str(tmp_path)], monkeypatch)
    result = json.loads((tmp_path / "results.json").read_text())
    assert result["noisy"]["forward_s"] > 0 and result["clean"]["cached_step_s"] > 0


@pytest.mark.slow
def test_the_latency_benchmark_counts_fewer_flops_for_the_cached_prefix(tmp_path, monkeypatch):
    from benchmarks import chunk_latency

    argv = [
        "--models",
        "PatchWAM",
        "PatchWAM flex",  # flex attention for this model only: the next one is built with the default
        "PatchWAM clean",
        "--steps",
        "4",
        "--batches",
        "1",
        "--repeats",
        "1",
        "--output",
        str(tmp_path),
    ]
    run_main(chunk_latency, argv, monkeypatch)
    rows = {
        (r["model"], r["precision"]): r for r in json.loads((tmp_path / "results.json").read_text())["rows"]
    }
    noisy, clean = rows["PatchWAM", "float32"], rows["PatchWAM clean", "float32"]
    assert (
        rows["PatchWAM flex", "float32"]["flops"] == noisy["flops"]
        and rows["PatchWAM flex", "float32"]["p50_s"] > 0
    )
    # the FLOP ratio is the token-count bound K (P + N) / (P + K N) up to the per-token-free parts
    assert noisy["flops"] / clean["flops"] == pytest.approx(clean["cache_bound"], rel=0.1)


@pytest.mark.slow
def test_the_training_throughput_benchmark_times_every_model_precision_and_batch(tmp_path, monkeypatch):
    from benchmarks import train_throughput

    argv = ["--batches", "1", "2", "--repeats", "1", "--output", str(tmp_path)]
    run_main(train_throughput, argv, monkeypatch)
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert {(r["model"], r["precision"], r["batch"]) for r in rows} == {
        (m, p, b) for m in train_throughput.MODELS for p in ("float32", "bfloat16") for b in (1, 2)
    }
    for r in rows:
        assert r["samples_per_s"] == pytest.approx(r["batch"] / r["p50_s"])
    assert {
        r["rate_over_fp32_first_batch"] for r in rows if (r["precision"], r["batch"]) == ("float32", 1)
    } == {1.0}


@pytest.mark.slow
def test_the_matched_comparison_times_every_model_built_from_the_dataset(tmp_path):
    from helpers import make_dataset

    data = make_dataset(tmp_path / "data", episodes=2, length=24, action_dim=4, state_dim=4)
    timing = compare_controls.time_models(
        ["PatchWAM", "PatchWAM clean", "dual expert"], data, "tiny", repeats=1
    )
    for res in timing.values():
        assert res["trainable_parameters"] > 0 and res["train_step_s"] > 0
        assert res["chunk_K20_s"] > 0 and res["chunk_K10_s"] > 0
    assert timing["dual expert"]["chunk_K10_over_dual"] == 1.0
    # the dual expert adds an action transformer: more trainable parameters than PatchWAM's codec
    assert timing["dual expert"]["trainable_parameters"] > timing["PatchWAM"]["trainable_parameters"]


def test_rollout_frames_puts_evenly_spaced_frames_of_each_video_in_one_row(tmp_path):
    import av
    import numpy as np
    from PIL import Image

    from benchmarks import rollout_frames

    def write(path, n):  # frame i is filled with the value 10 i
        with av.open(str(path), "w") as out:
            stream = out.add_stream("libx264", rate=10)
            stream.width = stream.height = 16
            stream.pix_fmt = "yuv420p"
            for i in range(n):
                frame = av.VideoFrame.from_ndarray(np.full((16, 16, 3), 10 * i, np.uint8), format="rgb24")
                out.mux(stream.encode(frame))
            out.mux(stream.encode())

    write(tmp_path / "a.mp4", 21), write(tmp_path / "b.mp4", 11)
    png = tmp_path / "grid.png"
    rollout_frames.main(
        [str(tmp_path / "a.mp4"), str(tmp_path / "b.mp4"), "--output", str(png), "--frames", "3"]
    )
    grid = np.asarray(Image.open(png)).astype(int)
    assert grid.shape == (2 * 2 * 16, 2 * 3 * 16, 3)
    # video a: frames 0, 10, 20 (values 0, 100, 200); the codec is lossy, so to within a few levels
    centres = [grid[16, 32 * k + 16].mean() for k in range(3)]
    assert centres == pytest.approx([0, 100, 200], abs=8)


def test_codec_detail_reports_the_error_tail_falling_to_zero_at_full_width(tmp_path):
    from helpers import make_dataset

    from benchmarks import codec_detail

    data = make_dataset(tmp_path / "data", episodes=2, length=24, hw=(32, 32))
    argv = ["--dataset-root", str(data), "--token-dims", "12", "96", "192", "--output", str(tmp_path / "out")]
    codec_detail.main(argv + ["--shown", "2", "--marker", "0", "0", "0.8"])
    res = json.loads((tmp_path / "out" / "results.json").read_text())["token_dims"]
    assert res["12"]["psnr_db"] < res["96"]["psnr_db"] < res["192"]["psnr_db"]
    assert res["12"]["pixel_error_p999"] > 0.1 and res["96"]["pixel_error_p999"] > 0.1  # random frames: lossy
    assert res["192"]["pixel_error_p999"] < 1e-4  # all 3 x 8 x 8 components: the exact inverse
    # the pixels near blue, measured apart: lost at 12 components, kept exactly at 192
    assert res["12"]["marker_pixels_per_frame"] == res["192"]["marker_pixels_per_frame"] > 0
    assert res["12"]["marker_error"] > 0.1 and res["192"]["marker_error"] < 1e-4
    with pytest.raises(SystemExit, match="No held-out pixel"):  # a colour no pixel has
        codec_detail.main(argv + ["--marker", "2", "2", "2"])
    from PIL import Image

    assert Image.open(tmp_path / "out" / "frames.png").size == (2 * 32, 4 * 32)  # 2 frames; 1 + 3 rows


def test_the_rtc_benchmark_separates_boundary_jumps_from_those_inside_chunks():
    import numpy as np

    from benchmarks.rtc_chunking import jumps

    actions = np.zeros((10, 4))
    actions[4:] = 1.0  # one chunk switch at step 4: a jump of 1 there, none elsewhere
    actions[7:] += 0.1  # a change of 0.1 inside the second chunk
    boundary, inside = jumps({"actions": actions, "boundaries": [4]})
    assert boundary == [1.0]
    assert sorted(inside) == [0.0] * 7 + [pytest.approx(0.1)]


def test_the_lora_memory_figure_counts_what_lora_trains_and_holds_at_tiny_size(tmp_path, monkeypatch):
    from benchmarks import lora_memory

    run_main(lora_memory, ["--backbone", "tiny", "--output", str(tmp_path / "lora.json")], monkeypatch)
    rows = {(r["model"], r["method"]): r for r in json.loads((tmp_path / "lora.json").read_text())["rows"]}
    for kind in ("patchwam", "patchwam_dual"):
        full, r16, r64 = rows[kind, "full"], rows[kind, "lora r=16"], rows[kind, "lora r=64"]
        bf16 = rows[kind, "lora r=16, bf16 base"]
        assert full["trainable_parameters"] == full["parameters"]
        assert r16["trainable_parameters"] == r16["lora"] + r16["trained_in_full"] < full["parameters"]
        assert r64["lora"] == 4 * r16["lora"]  # LoRA's parameters grow with the rank
        assert r16["gradients_gb"] < full["gradients_gb"] and bf16["weights_gb"] < r16["weights_gb"]
        # a frozen layer saves no input for its backward pass: LoRA keeps less than full fine-tuning
        assert r16["activations_gb"] < full["activations_gb"]
        assert full["activations_checkpointed_gb"] < full["activations_gb"]
    assert (
        rows["patchwam_dual", "lora r=16"]["trained_in_full"]
        > rows["patchwam", "lora r=16"]["trained_in_full"]
    )


@pytest.mark.slow
def test_the_cost_profile_splits_an_evaluation_into_its_stages(tmp_path, monkeypatch):
    from benchmarks import cost_profile
    from lerobot_patchwam.sim.record import record

    record(
        "drawer-open-v3",
        tmp_path / "data",
        episodes=2,
        image_size=32,
        max_steps=20,
        successful_only=False,
        progress=False,
    )
    lerobot_train(monkeypatch, *tiny_train_args(tmp_path / "data", tmp_path / "train", repo_id="local/data"))
    ckpt = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    argv = ["--output", str(tmp_path / "out"), "--task", "drawer-open-v3", "--image-size", "32"]
    argv += [
        "--episodes",
        "2",
        "--episode-length",
        "8",
        "--train-steps",
        "2",
        "--checkpoint",
        "tiny",
        str(ckpt),
    ]
    cost_profile.main(argv)
    r = json.loads((tmp_path / "out" / "results.json").read_text())["results"]["tiny"]
    s, calls = r["seconds"], r["calls"]
    # 8 steps of 2 envs; a chunk every n_action_steps, each with its prefix and K network calls
    assert r["env_steps"] == 16 and calls["env: step (physics + observation draw)"] == 8
    chunk = s["chunk"]
    parts = [k for k in s if k.startswith("  chunk:")]
    assert chunk > 0 and sum(s[k] for k in parts) <= chunk * 1.01
    assert calls["  chunk: prefix (text, state, frame encoding)"] == r["chunks"] > 0
    # the filmed frames are the observations' (no MuJoCo draw of their own), every stage inside the whole
    assert calls["env: frames filmed for the video"] > 0
    assert sum(v for k, v in s.items() if not k.startswith(" ") and "overlapping" not in k) == pytest.approx(
        r["total_s"]
    )
    table = (tmp_path / "out" / "results.md").read_text()
    assert "| chunk |" in table and "| **whole evaluation** |" in table
    # two updates of the checkpoint's own training configuration, each with its forward and backward
    t = json.loads((tmp_path / "out" / "results.json").read_text())["training"]["tiny"]
    assert (
        t["updates"] == 2
        and t["calls"]["  backward"] == 2
        and t["calls"]["  forward (the policy's loss)"] >= 2
    )
    assert t["seconds"]["  forward (the policy's loss)"] < t["seconds"]["update (LeRobot's update_policy)"]
    assert "| data: waiting for the next batch |" in table


def test_the_sampler_steps_probe_scores_one_checkpoint_at_each_k_on_its_own_cameras(tmp_path, monkeypatch):
    from benchmarks import sampler_steps

    run = tmp_path / "runs" / "pick-place-v3" / "PatchWAM_seed0"
    saved = []
    for updates in (250, 2000):
        ckpt = run / "train" / "checkpoints" / f"{updates:08d}"
        (ckpt / "pretrained_model").mkdir(parents=True)
        features = {f"observation.images.{c}": {} for c in ("corner2", "gripperPOV")}
        config = {"input_features": {"observation.state": {}, **features}, "num_inference_steps": 2}
        (ckpt / "pretrained_model" / "config.json").write_text(json.dumps(config))
        saved.append({"step": updates, "elapsed_s": updates / 10, "path": str(ckpt)})
    (run / "training.json").write_text(json.dumps({"checkpoints": saved}))
    (run / "rows.json").write_text(json.dumps([{"task": "pick-place-v3", "episode_length": 95}]))
    calls = []

    def fake_eval(args, log):  # lerobot-eval: every episode succeeds at K >= 4, grasps at K >= 2
        flag = dict(a[2:].split("=", 1) for a in args if a.startswith("--") and "=" in a)
        calls.append(flag)
        k, n, seed = (int(flag[f]) for f in ("policy.num_inference_steps", "eval.n_episodes", "seed"))
        out = Path(flag["output_dir"])
        out.mkdir(parents=True)
        metrics = {"successes": [k >= 4] * n, "max_rewards": [float(k)] * n, "sum_rewards": [0.0] * n}
        info = {
            "overall": {"pc_success": 100.0 * (k >= 4), "n_episodes": n},
            "per_task": [{"metrics": metrics}],
        }
        (out / "eval_info.json").write_text(json.dumps(info))
        lines = [
            json.dumps({"seed": seed + i, "grasped": k >= 2, "max_lift": 0.0, "lifted": False})
            for i in range(n)
        ]
        Path(flag["env.outcomes_path"]).write_text("\n".join(lines) + "\n")

    monkeypatch.setattr(evaluation, "run", fake_eval)
    out = tmp_path / "probe"
    argv = ["--run", str(run), "--steps", "1", "2", "4", "--eval-episodes", "10", "--output", str(out)]
    sampler_steps.main(argv)
    assert all(c["policy.path"].endswith("00002000/pretrained_model") for c in calls)  # the last checkpoint
    assert {c["env.cameras"] for c in calls} == {"corner2,gripperPOV"}
    assert [(c["policy.num_inference_steps"], c["seed"], c["env.episode_length"]) for c in calls] == [
        ("1", "5000", "95"),
        ("2", "5000", "95"),
        ("4", "5000", "95"),
    ]
    rows = sampler_steps.table(json.loads((out / "results.json").read_text())).splitlines()[2:]
    assert [r.split(" | ")[:4] for r in rows] == [
        ["| 1", "0/10", "0/10", "0/10"],
        ["| 2", "0/10", "10/10", "0/10"],
        ["| 4", "10/10", "10/10", "0/10"],
    ]
    # against the checkpoint's own K = 2 on the same seeds: success and grasps
    assert [r.split(" | ")[-2:] for r in rows] == [
        ["+0 (+0 to +0)", "-100 (-100 to -100) |"],
        ["-", "- |"],
        ["+100 (+100 to +100)", "+0 (+0 to +0) |"],
    ]
    calls.clear()
    sampler_steps.main(argv)  # every K is read back, nothing evaluated again
    assert calls == []
    with pytest.raises(SystemExit, match=r"no checkpoint at 900 updates; it has \[250, 2000\]"):
        sampler_steps.main([*argv, "--updates", "900"])
    with pytest.raises(SystemExit):  # no reference: the checkpoint's own K is not among --steps
        sampler_steps.main([*argv[:3], "1", "4", *argv[6:]])


@pytest.mark.parametrize("name", ["sampler_steps_pick_place.json", "sampler_steps_basketball.json"])
def test_the_published_sampler_probe_rebuilds_its_table_as_results_md_reports_it(name):
    from benchmarks import sampler_steps

    root = Path(__file__).parents[1]
    results = json.loads((root / "benchmarks" / "results" / name).read_text())
    assert len(results["rows"]) == 4 and all(len(r["episodes"]) == 20 for r in results["rows"])
    assert sampler_steps.table(results) in (root / "benchmarks" / "RESULTS.md").read_text()
