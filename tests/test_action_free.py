"""Action-free video: recorded with its actions marked missing, mixed beside labelled data with the
labelled frames' action statistics, carried by LeRobot to the policy, and learned from by the
future-frame term alone."""

import numpy as np
import pytest
import torch
from helpers import (
    CAM,
    lerobot_train,
    make_dataset,
    policy_features,
    tiny_policy,
    tiny_train_args,
    training_batch,
)
from lerobot.datasets.io_utils import load_stats

from lerobot_patchwam.commands.mix import main as mix_main
from lerobot_patchwam.commands.mix import mix
from lerobot_patchwam.core.missing_actions import MISSING_ACTION, missing_actions
from lerobot_patchwam.data.action_free import action_free_frame
from lerobot_patchwam.data.reading import open_dataset
from lerobot_patchwam.data.writing import atomic_dataset, write_episodes
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy

VIDEO_TASK = "watch the arm"


def action_free_dataset(root, episodes=2, length=20, action_dim=14, state_dim=14, fps=50, seed=1):
    """Random frames with make_dataset's features, every action missing (as ``--action-free`` stores)."""
    rng = np.random.default_rng(seed)
    features = {
        CAM: {"dtype": "image", "shape": (32, 32, 3), "names": ["height", "width", "channel"]},
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": None},
        MISSING_ACTION: {"dtype": "float32", "shape": (1,), "names": None},
    }
    frames = lambda: [  # noqa: E731
        action_free_frame(
            {
                CAM: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                "observation.state": rng.standard_normal(state_dim).astype(np.float32),
                "task": VIDEO_TASK,
            },
            (action_dim,),
        )
        for _ in range(length)
    ]
    with atomic_dataset("local/video", root, fps=fps, features=features) as ds:
        write_episodes(ds, (frames() for _ in range(episodes)))
    return root


@pytest.fixture
def sources(tmp_path):
    return make_dataset(tmp_path / "labelled", episodes=2, length=24), action_free_dataset(tmp_path / "video")


def test_a_mix_keeps_every_frame_flags_the_action_free_ones_and_normalises_by_labelled_actions(
    sources, tmp_path
):
    labelled, video = sources
    summary = mix([labelled, video], tmp_path / "mix", progress=False)
    assert [(s["episodes"], s["frames"], s["action_free_frames"]) for s in summary["sources"]] == [
        (2, 48, 0),
        (2, 40, 40),
    ]
    ds, src, vid = open_dataset(tmp_path / "mix"), open_dataset(labelled), open_dataset(video)
    assert ds.num_episodes == 4 and len(ds) == 88
    flags = np.array([float(ds[i][MISSING_ACTION]) for i in range(len(ds))])
    assert (flags[:48] == 0).all() and (flags[48:] == 1).all()
    for i, (source, j) in {5: (src, 5), 47: (src, 47), 60: (vid, 12)}.items():  # frames exactly as stored
        for key in (CAM, "observation.state", "action"):
            assert torch.equal(ds[i][key], source[j][key])
        assert ds[i]["task"] == source[j]["task"]
    # the action statistics are the labelled frames' (on disk too), not LeRobot's over all frames
    actions = np.stack([src[i]["action"].numpy() for i in range(len(src))])
    for stats in (ds.meta.stats["action"], load_stats(tmp_path / "mix")["action"]):
        np.testing.assert_allclose(stats["mean"], actions.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(stats["std"], actions.std(0), rtol=1e-4)
        np.testing.assert_allclose(stats["min"], actions.min(0))
        np.testing.assert_allclose(stats["max"], actions.max(0))
    every_frame = np.concatenate([actions, np.zeros((40, actions.shape[1]), np.float32)])
    assert not np.allclose(ds.meta.stats["action"]["std"], every_frame.std(0), rtol=1e-2)
    # the other statistics are LeRobot's over every frame
    states = np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))])
    np.testing.assert_allclose(
        ds.meta.stats["observation.state"]["mean"], states.mean(0), rtol=1e-4, atol=1e-5
    )


def test_mixes_that_cannot_be_made_are_refused_and_leave_nothing(sources, tmp_path, capsys):
    labelled, video = sources
    other_robot = make_dataset(tmp_path / "arm7", episodes=1, action_dim=7)
    with pytest.raises(ValueError, match=r"differ in the features action"):
        mix([labelled, other_robot], tmp_path / "m1", progress=False)
    slow = action_free_dataset(tmp_path / "slow", episodes=1, fps=10)
    with pytest.raises(ValueError, match="10 fps"):
        mix([labelled, slow], tmp_path / "m2", progress=False)
    with pytest.raises(ValueError, match="no labelled frame"):
        mix([video, action_free_dataset(tmp_path / "video2", episodes=1)], tmp_path / "m3", progress=False)
    with pytest.raises(ValueError, match="at least two"):
        mix([labelled], tmp_path / "m4", progress=False)
    assert not any((tmp_path / m).exists() for m in ("m1", "m2", "m3", "m4"))
    assert not list(tmp_path.glob(".m*"))  # no staging folder left
    for argv, message in (
        (
            ["--datasets", str(labelled), str(tmp_path / "nothing"), "--root", str(tmp_path / "m5")],
            "not a LeRobotDataset",
        ),
        (
            ["--datasets", str(labelled), str(video), "--root", str(labelled.parent / "video")],
            "is one of the datasets",
        ),
    ):
        with pytest.raises(SystemExit) as exit_info:
            mix_main(argv)
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert open_dataset(video).meta.total_frames == 40  # a source is never touched


def dual_policy():
    i, o = policy_features()
    torch.manual_seed(0)
    return PatchWAMDualPolicy(
        PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu")
    )


@pytest.mark.parametrize("build", [tiny_policy, dual_policy], ids=["patchwam", "dual"])
def test_an_action_free_window_learns_nothing_from_its_placeholder_actions(build):
    policy = build().eval()  # no dropout: two forwards with one seed draw the same noise

    def loss(batch):
        torch.manual_seed(0)
        return policy.forward(batch)[0]

    batch = training_batch(B=2)
    batch[MISSING_ACTION] = torch.tensor([[0.0], [1.0]])
    reference = loss(batch)
    other = dict(batch, action=batch["action"].clone())
    other["action"][1] = torch.randn_like(other["action"][1]) * 5  # another placeholder
    assert torch.equal(loss(other), reference)
    other["action"][0] += 1.0  # a labelled window's actions do count
    assert not torch.allclose(loss(other), reference)
    # the flag is LeRobot's padding for the whole window: the same as padding every action
    padded = {k: v for k, v in batch.items() if k != MISSING_ACTION}
    padded["action_is_pad"] = torch.tensor([[False] * 16, [True] * 16])
    assert torch.equal(loss(padded), reference)
    # without the flag the placeholder would be learned as actions
    assert not torch.equal(loss({k: v for k, v in other.items() if k != MISSING_ACTION}), loss(other))


def test_missing_actions_reads_the_flag_as_lerobot_batches_it():
    assert missing_actions({}) is None
    assert missing_actions({MISSING_ACTION: torch.tensor([[0.0], [1.0]])}).tolist() == [False, True]
    assert missing_actions({MISSING_ACTION: torch.tensor([1.0, 0.0])}).tolist() == [True, False]


@pytest.mark.slow
def test_lerobot_train_on_a_mix_carries_the_flag_to_the_policy(sources, tmp_path, monkeypatch):
    labelled, video = sources
    mix([labelled, video], tmp_path / "mix", progress=False)
    seen = []
    forward = PatchWAMPolicy._forward

    def watching(self, batch):
        seen.append(missing_actions(batch))
        return forward(self, batch)

    monkeypatch.setattr(PatchWAMPolicy, "_forward", watching)
    args = tiny_train_args(tmp_path / "mix", tmp_path / "out", repo_id="local/mix", steps=6)
    lerobot_train(monkeypatch, *[a.replace("--batch_size=2", "--batch_size=8") for a in args])
    assert len(seen) == 6 and all(s is not None for s in seen)  # through LeRobot's processors
    flags = torch.cat(seen)
    assert flags.any() and not flags.all()  # both kinds of window were trained on
    assert (tmp_path / "out" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


@pytest.mark.slow
def test_an_action_free_recording_is_the_labelled_one_without_its_actions(tmp_path):
    from lerobot_patchwam.sim.record import record

    kwargs = dict(episodes=1, image_size=32, successful_only=False, max_steps=8, progress=False)
    record("reach-v3", tmp_path / "labelled", **kwargs)
    summary = record("reach-v3", tmp_path / "video", action_free=True, **kwargs)
    assert summary["action_free"] and summary["frames"] == 8
    labelled, video = open_dataset(tmp_path / "labelled"), open_dataset(tmp_path / "video")
    assert MISSING_ACTION in video.meta.features and MISSING_ACTION not in labelled.meta.features
    for i in range(8):
        assert torch.equal(video[i]["observation.image"], labelled[i]["observation.image"])
        assert torch.equal(video[i]["observation.state"], labelled[i]["observation.state"])
        assert not video[i]["action"].any() and float(video[i][MISSING_ACTION]) == 1.0
    assert labelled[3]["action"].abs().sum() > 0
