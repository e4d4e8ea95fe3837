"""LIBERO offline: the scene assets come from the package index and hf-libero finds every one the
paper's suites use; `lerobot-eval --env.type=libero` runs a two-view PatchWAM on each suite; the
scripted LIBERO-Object expert records LeRobot's LIBERO features.

The episodes run in LIBERO's own environment (`make libero`, which `make test` builds first):
hf-libero pins a MuJoCo older than the project's."""

import json
import os
import subprocess
from pathlib import Path

import pytest

from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.sim.libero import SUITES, referenced_files
from lerobot_patchwam.sim.tasks import TaskSpec, check_task, make_expert_env, resolve_tasks, task_spec

REPO = Path(__file__).resolve().parents[1]
LIBERO_PYTHON = Path(os.environ.get("LIBERO_VENV", REPO / ".venv-libero")) / "bin" / "python"


def test_the_files_an_mjcf_names_resolve_against_its_compilers_folders(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "a.obj").write_text("")
    (tmp_path / "tex.png").write_text("")
    xml = tmp_path / "obj.xml"
    xml.write_text(
        '<mujoco><compiler meshdir="meshes"/><asset><mesh file="a.obj"/><mesh file="gone.obj"/>'
        '<texture file="tex.png"/></asset></mujoco>'
    )
    files = referenced_files(xml)
    assert files == [tmp_path / "meshes" / "a.obj", tmp_path / "meshes" / "gone.obj", tmp_path / "tex.png"]
    assert [f.name for f in files if not f.exists()] == ["gone.obj"]


@pytest.mark.slow
@pytest.mark.skipif(not LIBERO_PYTHON.exists(), reason="LIBERO's environment is missing: run `make libero`")
def test_every_suite_runs_a_two_view_patchwam_episode_offline(tmp_path):
    out = tmp_path / "smoke"
    cmd = [str(LIBERO_PYTHON), "-m", "benchmarks.libero_smoke", "--output", str(out)]
    cmd += ["--episode-length", "4", "--cost-sizes", "64", "--cost-steps", "3"]
    env = os.environ | {"MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads((out / "results.json").read_text())
    # every object the four suites place is in the installed tree; of hf-libero's whole registry
    # only three objects no task uses are absent from the index's packages
    assert res["missing_assets"] == {}
    assert set(res["missing_registered"]) == {"cherries", "corn", "mayo"}
    assert set(res["per_suite"]) == set(SUITES)
    for suite in SUITES:
        assert res["per_suite"][suite]["n_episodes"] == 1
        assert Path(res["per_suite"][suite]["video_paths"][0]).stat().st_size > 0
    (cost,) = res["step_cost"]
    assert cost["views"] == {"image": [64, 64, 3], "image2": [64, 64, 3]} and cost["step_s"] > 0
    # the checkpoint composed LeRobot's two LIBERO views side by side, as the paper's LIBERO runs
    config = json.loads((out / "train/checkpoints/last/pretrained_model/config.json").read_text())
    assert config["camera_layout"] == [["observation.images.image", "observation.images.image2"]]


@pytest.mark.skipif(not LIBERO_PYTHON.exists(), reason="LIBERO's environment is missing: run `make libero`")
def test_liberos_environment_runs_lerobots_and_the_packages_commands_with_its_own_python():
    bin_dir = LIBERO_PYTHON.parent.resolve()
    for name in ("lerobot-train", "lerobot-eval", "patchwam-record"):
        assert (bin_dir / name).read_text().splitlines()[0] == f"#!{bin_dir / 'python'}"
    env = os.environ | {"MUJOCO_GL": "egl"}
    proc = subprocess.run(
        [str(bin_dir / "patchwam-record"), "--help"], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0 and "--task" in proc.stdout


def test_libero_object_names_its_ten_tasks_with_lerobots_libero_sizes():
    assert resolve_tasks("libero_object") == [f"libero_object/{i}" for i in range(10)]
    assert task_spec("libero_object/3") == TaskSpec(state_dim=8, action_dim=7, fps=20, max_steps=280)
    with pytest.raises(ValueError, match="SUITE/N"):
        check_task("libero_object/10")
    with pytest.raises(ValueError, match="Unknown LIBERO task 'libero_objects'"):
        check_task("libero_objects")


def test_recording_libero_outside_its_environment_says_where_to_record():
    pytest.importorskip("lerobot")
    try:
        import libero  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("LIBERO is installed in this environment")
    with pytest.raises(ValueError, match="make libero"):
        make_expert_env("libero_object/0", 32)


@pytest.mark.slow
@pytest.mark.skipif(not LIBERO_PYTHON.exists(), reason="LIBERO's environment is missing: run `make libero`")
def test_the_scripted_expert_records_libero_object_with_lerobots_libero_features(tmp_path):
    root = tmp_path / "data"
    # the salad dressing: a bottle taller than the fingers, which the hand must grasp below its top
    cmd = [str(LIBERO_PYTHON), "-m", "lerobot_patchwam.commands.record", "--task", "libero_object/2"]
    cmd += ["--episodes", "1", "--image-size", "32", "--root", str(root)]
    env = os.environ | {"MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    ds = open_dataset(root)
    assert ds.meta.camera_keys == ["observation.images.image", "observation.images.image2"]
    assert ds.meta.features["observation.state"]["shape"] == (8,)
    assert ds.meta.features["action"]["shape"] == (7,)
    assert ds.meta.fps == 20 and ds.meta.total_episodes == 1  # kept only because the expert succeeded
    assert "'attempts': 1," in proc.stdout  # at its first try
    frame = ds[0]
    assert frame["task"] == "pick up the salad dressing and place it in the basket"
    assert frame["observation.images.image"].shape == (3, 32, 32)
    last = ds[ds.meta.total_frames - 1]
    assert last["action"][-1] == -1.0  # the script ends by opening the gripper over the basket
