"""The main job end to end at toy size: record, train, evaluate, baseline, world-model metrics, report."""

import io
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from lerobot_patchwam.commands.demo import TrainingProgress, parse_training_log
from lerobot_patchwam.commands.runner import own_process_tmp, run_logged
from lerobot_patchwam.core.precision import resolve_dtype
from lerobot_patchwam.world_model.metrics import psnr, ssim

pytestmark = pytest.mark.slow  # runs the real CLIs

BIN = Path(sys.executable).parent


def test_training_log_parsing():
    log = (
        "INFO ot_train.py:641 step:25 smpl:200 ep:2 epch:0.04 loss:2.664 grdn:0.928 lr:1.1e-04 updt_s:0.834 "
        "data_s:0.332 smp/s:7 loss_x:1.444 loss_u:2.028\nnoise\n"
        "INFO ot_train.py:641 step:50 smpl:400 ep:4 epch:0.09 loss:2.201 grdn:0.519 lr:3.0e-04 updt_s:0.824 "
        "data_s:0.006 smp/s:10 loss_x:1.150 loss_u:1.550\n"
    )
    rows = parse_training_log(log, log_freq=25)
    assert [r["step"] for r in rows] == [25, 50]
    assert rows[1] == {"step": 50, "loss": 2.201, "loss_x": 1.15, "loss_u": 1.55}


def test_training_progress_is_one_line_with_update_loss_and_time_left():
    line = "INFO ot_train.py:641 step:{} smpl:200 ep:2 epch:0.04 loss:{} grdn:0.9 lr:1e-4 loss_x:1.4 loss_u:2.0\n"
    times = iter([0.0, 10.0, 130.0])
    stream = io.StringIO()
    progress = TrainingProgress(steps=100, log_freq=25, stream=stream, clock=lambda: next(times))
    progress("INFO Creating policy\n")  # not a training line: nothing shown
    assert stream.getvalue() == ""
    progress(line.format(25, 2.664))  # 10 s for 25 updates: 30 s for the other 75
    assert stream.getvalue() == "\rtraining: update 25/100  loss 2.664  0 min 30 s left "
    progress(line.format("1K", 1.5))  # LeRobot rounds big steps; the update is counted from the lines
    assert stream.getvalue().endswith("\rtraining: update 50/100  loss 1.500  2 min 10 s left ")
    progress.close()
    assert stream.getvalue().endswith("\n") and stream.getvalue().count("\n") == 1


def test_run_logged_shows_each_line_as_it_comes_and_keeps_the_log(tmp_path):
    seen = []
    code = "import sys; print('one'); print('two', file=sys.stderr)"
    out = run_logged([sys.executable, "-c", code], tmp_path / "x.log", seen.append)
    assert sorted(seen) == ["one\n", "two\n"] and sorted(out.splitlines()) == ["one", "two"]
    assert (tmp_path / "x.log").read_text() == out


def test_a_command_run_leaves_nothing_in_the_temporary_folder(tmp_path):
    # as LeRobot's config loading does: a temporary file that is never deleted
    code = "import tempfile; print(tempfile.NamedTemporaryFile(delete=False, suffix='.json').name)"
    left = Path(run_logged([sys.executable, "-c", code], tmp_path / "x.log").strip())
    assert left.parent.parent == Path(tempfile.gettempdir())  # in a folder of the command's own
    assert not left.parent.exists()  # removed, with what it held, when the command ended


def test_a_benchmark_main_leaves_nothing_of_lerobots_config_loading_in_the_temporary_folder(tmp_path):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.act.configuration_act import ACTConfig

    ACTConfig().save_pretrained(tmp_path)
    outer, outer_env = tempfile.gettempdir(), os.environ.get("TMPDIR")

    @own_process_tmp()
    def main():  # as a benchmark's main, which loads checkpoints in-process
        assert Path(tempfile.gettempdir()).parent == Path(outer)
        assert os.environ["TMPDIR"] == tempfile.gettempdir()
        assert PreTrainedConfig.from_pretrained(tmp_path).type == "act"
        return os.listdir(tempfile.gettempdir()), tempfile.gettempdir()

    inside, private = main()
    assert any(f.endswith(".json") for f in inside)  # LeRobot's file, written where main said
    assert not Path(private).exists()  # and removed with the folder
    assert tempfile.gettempdir() == outer and os.environ.get("TMPDIR") == outer_env  # set back


def test_metrics_rank_predictions():
    import torch

    target = torch.rand(2, 3, 32, 32)
    close, far = (target + 0.01 * torch.randn_like(target)).clamp(0, 1), torch.rand(2, 3, 32, 32)
    assert (psnr(close, target) > psnr(far, target) + 10).all()
    assert (ssim(close, target) > 0.9).all() and (ssim(far, target) < 0.2).all()
    torch.testing.assert_close(ssim(target, target), torch.ones(2))


def test_demo_writes_the_report(tmp_path):
    cfg = json.loads((Path(__file__).parents[1] / "configs" / "demo_drawer_open.json").read_text())
    cfg["policy"]["preset"] = "tiny"
    cfg["policy"]["image_size"] = [32, 32]
    cfg["log_freq"] = 1
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(cfg))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [
            str(BIN / "patchwam-demo"),
            "--output",
            str(tmp_path / "demo"),
            "--config",
            str(config),
            "--episodes",
            "2",
            "--heldout-episodes",
            "1",
            "--image-size",
            "32",
            "--steps",
            "2",
            "--eval-episodes",
            "1",
            "--eval-batch-size",
            "1",
            "--episode-length",
            "5",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = tmp_path / "demo" / "report"
    results = json.loads((report / "results.json").read_text())
    assert 0 <= results["success_rate"] <= 1 and results["zero_action_success_rate"] == 0
    # the config's dtype `auto`, resolved as training resolved it on this machine, and said so
    assert (results["dtype"], results["dtype_reason"]) == resolve_dtype("auto", "cpu")
    assert {"sampled_psnr", "mean_path_psnr", "copy_psnr", "copy_ssim"} <= set(results["world_model"])
    for name in (
        "report.md",
        "learning_curve.png",
        "future_frames.png",
        "commands.sh",
        "train.log",
        "eval.log",
    ):
        assert (report / name).is_file(), name
    # the config's PCA frame codec was fitted to the recorded frames before training and used by it
    assert "patchwam-fit-codec" in (report / "commands.sh").read_text()
    assert (tmp_path / "demo" / "codec" / "config.json").is_file()
    commands = (report / "commands.sh").read_text()
    assert "lerobot-train" in commands and "lerobot-eval" in commands and "patchwam-record" in commands
    text = (report / "report.md").read_text()
    assert "zero action" in text and "copy of the current frame" in text
    assert f"computing in {results['dtype']} (dtype=auto: " in text
    assert list((tmp_path / "demo" / "eval" / "videos").rglob("*.mp4"))
    assert "training: update 2/2  loss" in proc.stdout  # the progress line on the terminal
    card = (
        tmp_path / "demo" / "train" / "checkpoints" / "last" / "pretrained_model" / "README.md"
    ).read_text()
    assert (
        "pip install lerobot_policy_patchwam" in card
        and "| `patchwam_metaworld` drawer-open-v3 (at most 5 steps, seeds 1000+) | 1 |" in card
    )
