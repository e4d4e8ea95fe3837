"""The whole trip of a checkpoint without network: lerobot-train pushes to a local stand-in of the Hub
(huggingface_hub's upload calls, capturing what would be uploaded), a fresh machine pulls it back
through the Hugging Face cache with HF_HUB_OFFLINE=1 and rebuilds the same policy the way
lerobot-eval --policy.path=user/model does; and what happens before and after a push that fails."""

import logging
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from helpers import CAM, lerobot_train, make_dataset, observation, tiny_policy
from huggingface_hub import HfApi, ModelCard, constants
from huggingface_hub.errors import LocalTokenNotFoundError
from huggingface_hub.utils import filter_repo_objects
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from lerobot_patchwam.checkpoint.hub import check_push
from lerobot_patchwam.checkpoint.model_card import add_evaluation
from lerobot_patchwam.commands.fit_codec import fit_codec

REPO = "user/model"


class StandInHub:
    """Records what HfApi.upload_folder would upload, file by file, per repository."""

    def __init__(self, root: Path, fail: bool = False):
        self.root, self.fail = root, fail

    def install(self, monkeypatch):
        monkeypatch.setattr(HfApi, "create_repo", lambda api, repo_id, **kw: SimpleNamespace(repo_id=repo_id))
        monkeypatch.setattr(HfApi, "upload_folder", lambda api, **kw: self.upload_folder(api, **kw))
        monkeypatch.setattr(ModelCard, "validate", lambda card, *a, **kw: None)  # a request to the Hub

    def upload_folder(self, api, *, repo_id, folder_path, path_in_repo=None, **kwargs):
        if self.fail:
            raise ConnectionError("Failed to resolve 'huggingface.co'")
        folder = Path(folder_path)
        paths = [p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()]
        for rel in filter_repo_objects(
            paths, allow_patterns=kwargs.get("allow_patterns"), ignore_patterns=kwargs.get("ignore_patterns")
        ):
            dest = self.root / repo_id / (path_in_repo or "") / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(folder / rel, dest)
        return SimpleNamespace(repo_url=SimpleNamespace(url=f"https://huggingface.co/{repo_id}"))

    def files(self, repo_id: str) -> set[str]:
        return {
            p.relative_to(self.root / repo_id).as_posix()
            for p in (self.root / repo_id).rglob("*")
            if p.is_file()
        }

    def pull_into_cache(self, repo_id: str, cache: Path) -> None:
        """The repository as hf_hub_download leaves it in the cache: snapshots/<commit>/ and refs/main."""
        commit = "0123456789abcdef0123456789abcdef01234567"
        repo = cache / f"models--{repo_id.replace('/', '--')}"
        shutil.copytree(self.root / repo_id, repo / "snapshots" / commit)
        (repo / "refs").mkdir()
        (repo / "refs" / "main").write_text(commit)


def train_args(data, out, *extra):
    return [
        "--policy.type=patchwam",
        "--policy.preset=tiny",
        "--dataset.repo_id=local/tiny",
        f"--dataset.root={data}",
        "--policy.device=cpu",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--save_freq=2",
        "--log_freq=1",
        "--wandb.enable=false",
        f"--output_dir={out}",
        "--policy.push_to_hub=true",
        f"--policy.repo_id={REPO}",
        *extra,
    ]


def predict(path, noise):
    """As lerobot-eval --policy.path=PATH loads a policy: config, policy class, weights, processors."""
    config = PreTrainedConfig.from_pretrained(path)
    policy = get_policy_class(config.type).from_pretrained(path)
    pre, post = make_pre_post_processors(config, pretrained_path=str(path))
    return post(policy.predict_action_chunk(pre(observation()), noise=noise))


@pytest.mark.slow
def test_a_pushed_pca_checkpoint_rebuilds_the_same_policy_on_a_fresh_machine(tmp_path, monkeypatch, capsys):
    data = make_dataset(tmp_path / "data", length=20)
    fit_codec(data, tmp_path / "codec", token_dim=24)
    hub = StandInHub(tmp_path / "hub")
    hub.install(monkeypatch)
    out = tmp_path / "train"
    lerobot_train(
        monkeypatch,
        *train_args(data, out, "--policy.image_codec=pca", f"--policy.vae_path={tmp_path / 'codec'}"),
    )
    log = capsys.readouterr().err  # lerobot-train's logging goes to stderr
    assert log.index("will be attempted at the end") < log.index(
        "Start offline training"
    )  # said before training

    files = hub.files(REPO)
    needed = {
        "config.json",
        "model.safetensors",
        "train_config.json",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "image_codec/config.json",
        "image_codec/diffusion_pytorch_model.safetensors",
        "README.md",
    }
    assert needed <= files, needed - files
    assert any(f.startswith("policy_preprocessor_step_") and f.endswith(".safetensors") for f in files)
    card = (hub.root / REPO / "README.md").read_text()
    for words in (
        "pip install lerobot_policy_patchwam",
        "Policy type",
        "`tiny`",
        "local/tiny",
        "lerobot-train --policy.type=patchwam",
    ):
        assert words in card, words
    assert "- patchwam" in card and "library_name: lerobot" in card  # LeRobot's tags and card data

    noise = torch.randn(2, 32, 24, generator=torch.Generator().manual_seed(0))
    expected = predict(out / "checkpoints" / "last" / "pretrained_model", noise)

    # a fresh machine: no codec folder, no training output; the repository only through the cache
    shutil.rmtree(tmp_path / "codec")
    shutil.rmtree(out)
    cache = tmp_path / "hf_cache"
    hub.pull_into_cache(REPO, cache)
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(cache))
    assert constants.HF_HUB_OFFLINE
    torch.testing.assert_close(predict(REPO, noise), expected)


@pytest.mark.slow
def test_a_push_that_fails_at_the_end_names_the_local_checkpoint(tmp_path, monkeypatch):
    data = make_dataset(tmp_path / "data", length=20)
    StandInHub(tmp_path / "hub", fail=True).install(monkeypatch)
    out = tmp_path / "train"
    with pytest.raises(
        RuntimeError, match=r"Could not push the policy to user/model: ConnectionError"
    ) as err:
        lerobot_train(monkeypatch, *train_args(data, out))
    local = out / "checkpoints" / "last" / "pretrained_model"
    assert f"hf upload {REPO} {local} ." in str(err.value)
    assert (local / "model.safetensors").is_file() and (local / "README.md").is_file()


@pytest.mark.slow
def test_a_failed_push_without_a_checkpoint_keeps_everything_a_pushed_model_needs(tmp_path, monkeypatch):
    data = make_dataset(tmp_path / "data", length=20)
    StandInHub(tmp_path / "hub", fail=True).install(monkeypatch)
    out = tmp_path / "train"
    with pytest.raises(RuntimeError, match=r"pretrained_model_not_pushed; push it once") as err:
        lerobot_train(monkeypatch, *train_args(data, out, "--save_checkpoint=false"))
    local = out / "pretrained_model_not_pushed"
    assert f"hf upload {REPO} {local} ." in str(err.value) and not (out / "checkpoints").exists()
    for name in (
        "model.safetensors",
        "config.json",
        "README.md",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    ):
        assert (local / name).is_file(), name
    # it loads as lerobot-eval loads a pushed model, normalising with the dataset's statistics
    noise = torch.randn(2, 16 + 16, 192, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(predict(local, noise)).all()
    _, post = make_pre_post_processors(PreTrainedConfig.from_pretrained(local), pretrained_path=str(local))
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    mean = LeRobotDatasetMetadata("local/tiny", root=data).stats["action"]["mean"]
    torch.testing.assert_close(post(torch.zeros(1, 14)), torch.as_tensor(mean, dtype=torch.float32)[None])


def pushing_config(monkeypatch, whoami_error: Exception):
    """A config that pushes to ``REPO``, online, with the Hub's ``whoami`` raising ``whoami_error``."""
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)

    def whoami(api, *a, **kw):
        raise whoami_error

    monkeypatch.setattr(HfApi, "whoami", whoami)
    config = tiny_policy().config
    config.push_to_hub, config.repo_id = True, REPO
    return config


def test_pushing_without_a_login_is_refused_before_training(monkeypatch):
    config = pushing_config(
        monkeypatch, LocalTokenNotFoundError("Token is required (`token=True`), but no token found.")
    )
    with pytest.raises(ValueError, match=r"not logged in .*hf auth login"):
        check_push(config)
    config.repo_id = None
    with pytest.raises(ValueError, match=r"needs `--policy\.repo_id"):
        check_push(config)


def test_an_unreachable_hub_is_said_before_training(monkeypatch, caplog):
    config = pushing_config(monkeypatch, ConnectionError("Failed to resolve 'huggingface.co'"))
    with caplog.at_level(logging.WARNING):
        check_push(config)
    assert "Could not reach the Hub" in caplog.text and "attempted at the end" in caplog.text


def test_the_card_takes_the_evaluation_results(tmp_path):
    policy = tiny_policy()
    policy.save_pretrained(tmp_path / "ckpt")
    card = tmp_path / "ckpt" / "README.md"
    assert "pip install lerobot_policy_patchwam" in card.read_text()
    assert "No evaluation results" in card.read_text()
    add_evaluation(
        card,
        {"n_episodes": 20, "pc_success": 90.0, "avg_sum_reward": 1.5},
        "`patchwam_metaworld` drawer-open-v3",
        "lerobot-eval --policy.path=X",
    )
    text = card.read_text()
    assert (
        "| `patchwam_metaworld` drawer-open-v3 | 20 | 90.0% | 1.500 |" in text
        and "_No evaluation results have been provided" not in text
    )
    assert ModelCard.load(card).data.library_name == "lerobot"
    assert CAM in text  # LeRobot's inputs table
