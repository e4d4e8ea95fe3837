"""patchwam-filter-idle: idle steps removed before windows are formed, the final idle run kept."""

import json

import numpy as np
import pytest

from lerobot_patchwam.commands import filter_idle as fi
from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.data.writing import atomic_dataset, write_episodes

CAM = "observation.images.top"


def features(action_dim=4, state_dim=4):
    return {
        CAM: {"dtype": "image", "shape": (8, 8, 3), "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": None},
    }


def episode(idle: list[bool], rng, action_dim=4, state_dim=4):
    """Frames whose image holds the step number; idle steps command (almost) the current state."""
    frames = []
    for t, is_idle in enumerate(idle):
        state = rng.standard_normal(state_dim).astype(np.float32)
        action = state + 1e-4 if is_idle else state + rng.choice([-1, 1], state_dim) * 0.5
        if not is_idle and t % 2:
            action[1:] = state[1:]  # idle in all but one dimension: still moving
        frames.append(
            {
                CAM: np.full((8, 8, 3), 10 * t + 1, dtype=np.uint8)
                + rng.integers(0, 5, (8, 8, 3), dtype=np.uint8),
                "observation.state": state,
                "action": action[:action_dim].astype(np.float32),
                "task": "stack the blocks",
            }
        )
    return frames


# episode 0: idle at 2, 3 and 6, and a final idle run of 3 (kept); episode 1 never idle
IDLE = [
    [False, False, True, True, False, False, True, False, True, True, True],
    [False] * 6,
]


@pytest.fixture
def source(tmp_path):
    rng = np.random.default_rng(0)
    root = tmp_path / "source"
    with atomic_dataset("local/source", root, fps=10, features=features()) as ds:
        write_episodes(ds, [episode(idle, rng) for idle in IDLE])
    return root


def test_idle_steps_are_removed_except_at_the_end(source, tmp_path, capsys):
    out = tmp_path / "active"
    fi.main(["--dataset-root", str(source), "--output", str(out), "--tolerance", "1e-3"])
    printed = capsys.readouterr().out
    assert "episode 0: 11 steps, 3 idle steps removed" in printed and "episode 1: 6 steps, 0 idle" in printed

    src, dst = open_dataset(source), open_dataset(out)
    kept = [0, 1, 4, 5, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]  # source indices (episode 1 starts at 11)
    assert len(dst) == len(kept) and dst.meta.total_episodes == 2
    assert list(dst.meta.episodes["dataset_to_index"]) == [8, 14]
    for i, j in enumerate(kept):
        a, b = dst[i], src[j]
        assert np.array_equal(a[CAM].numpy(), b[CAM].numpy())  # images stored again, losslessly
        assert np.array_equal(a["observation.state"].numpy(), b["observation.state"].numpy())
        assert np.array_equal(a["action"].numpy(), b["action"].numpy())
        assert a["task"] == "stack the blocks"
    assert dst[7]["frame_index"].item() == 7 and abs(dst[7]["timestamp"].item() - 0.7) < 1e-6  # renumbered
    # statistics are those of the kept steps
    states = np.stack([src[j]["observation.state"].numpy() for j in kept])
    np.testing.assert_allclose(dst.meta.stats["observation.state"]["mean"], states.mean(0), rtol=1e-5)

    report = json.loads(fi.report_path(out).read_text())
    assert report["removed"] == 3 and report["frames"] == 17 and report["tolerance"] == 1e-3
    assert [(e["episode_index"], e["length"], e["removed"]) for e in report["episodes"]] == [
        (0, 11, 3),
        (1, 6, 0),
    ]


def test_the_tolerance_decides_what_is_idle(source, tmp_path):
    report = fi.filter_idle(source, tmp_path / "exact", tolerance=0.0, progress=False)
    assert report["removed"] == 0  # the idle steps are 1e-4 off


def test_actions_of_another_dimension_are_refused_before_writing(tmp_path, capsys):
    rng = np.random.default_rng(0)
    root = tmp_path / "deltas"
    with atomic_dataset("local/deltas", root, fps=10, features=features(action_dim=3)) as ds:
        write_episodes(ds, [episode([False, True, False], rng, action_dim=3)])
    with pytest.raises(SystemExit):
        fi.main(["--dataset-root", str(root), "--output", str(tmp_path / "out"), "--tolerance", "0.01"])
    assert "`action` has shape (3,) and `observation.state` (4,)" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_failure_leaves_nothing_behind(source, tmp_path, monkeypatch):
    calls = []
    stored = fi.stored_frame

    def failing(item, feats):
        calls.append(1)
        if len(calls) == 5:
            raise RuntimeError("disk full")
        return stored(item, feats)

    monkeypatch.setattr(fi, "stored_frame", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        fi.filter_idle(source, tmp_path / "active", tolerance=1e-3, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["source"]  # no copy, no partial folder, no report
