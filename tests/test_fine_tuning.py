"""Fine-tuning a checkpoint: LoRA through LeRobot's PEFT path (``lerobot-train --policy.path=CKPT
--peft.r=R``: adapters on the FLUX.2 attention, the new modules in full, an optional bf16 frozen
base), and onto a robot of another state or action size (``--policy.new_embodiment=true``)."""

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from helpers import (
    chunk_noise,
    lerobot_eval,
    lerobot_train,
    make_dataset,
    observation,
    policy_features,
    tiny_policy,
    tiny_train_args,
    training_batch,
)
from lerobot.configs import PeftConfig
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import get_policy_class, make_policy, make_pre_post_processors
from peft.tuners.lora import LoraLayer
from safetensors.torch import load_file

from lerobot_patchwam.patchwam.configuration_patchwam import ConfigError
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
from lerobot_patchwam.patchwam.processor_patchwam import PatchWAMFeatureCheckStep
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.patchwam_dual.modeling_patchwam_dual import PatchWAMDualPolicy
from lerobot_patchwam.sim.envs import PatchWAMMetaworldEnvConfig
from lerobot_patchwam.training.adapters import LORA_TARGETS

ONLY_RANK = dataclasses.asdict(PeftConfig(r=4))  # what lerobot-train hands wrap_with_peft for --peft.r=4
DOUBLE = ("to_q", "to_k", "to_v", "to_out.0", "add_q_proj", "add_k_proj", "add_v_proj", "to_add_out")
SINGLE = ("to_qkv_mlp_proj", "to_out")


def tiny(kind: str, **overrides):
    """A tiny policy of ``kind``: ``patchwam``, ``learned_linear`` or ``dual`` (A = S = 14)."""
    if kind == "dual":
        i, o = policy_features()
        torch.manual_seed(0)
        return PatchWAMDualPolicy(
            PatchWAMDualConfig(preset="tiny", input_features=i, output_features=o, device="cpu", **overrides)
        )
    return tiny_policy(**({"interface": "learned_linear"} if kind == "learned_linear" else {}), **overrides)


def load(path: Path):
    """A saved policy, by the class its config names (as lerobot-eval picks it)."""
    return get_policy_class(PreTrainedConfig.from_pretrained(path).type).from_pretrained(path)


def save_checkpoint(policy, path: Path, dataset_root: Path) -> Path:
    """A checkpoint folder as lerobot-train leaves one: config, weights, processors with the statistics."""
    meta = LeRobotDatasetMetadata("local/tiny", root=dataset_root)
    policy.save_pretrained(path)
    for pipeline in make_pre_post_processors(policy.config, dataset_stats=meta.stats):
        pipeline.save_pretrained(path)
    return path


def fine_tuning_config(ckpt: Path, **fields):
    """The policy config of ``lerobot-train --policy.path=CKPT --policy.NAME=VALUE ...``."""
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    cfg.pretrained_path, cfg.push_to_hub = Path(ckpt), False
    for name, value in fields.items():
        setattr(cfg, name, value)
    return cfg


def lora_layers(peft_model) -> dict[str, LoraLayer]:
    return {
        n.removeprefix("base_model.model."): m
        for n, m in peft_model.named_modules()
        if isinstance(m, LoraLayer)
    }


@pytest.fixture(scope="module")
def data14(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ft") / "aloha_like", episodes=2, length=24)


@pytest.fixture(scope="module")
def data4(tmp_path_factory):  # another robot: MetaWorld's sizes, the checkpoint's camera name
    return make_dataset(
        tmp_path_factory.mktemp("ft") / "metaworld_like", length=24, action_dim=4, state_dim=4
    )


@pytest.fixture(scope="module")
def base(data14, tmp_path_factory):
    return save_checkpoint(tiny("patchwam"), tmp_path_factory.mktemp("ft") / "base", data14)


# ---- LoRA (in process: the wrapping lerobot-train does) ---------------------------------------------
@pytest.mark.parametrize("kind", ["patchwam", "learned_linear", "dual"])
def test_the_default_targets_adapt_every_attention_projection_and_train_the_new_modules_in_full(
    kind, tmp_path
):
    tiny(kind, num_layers=2, num_single_layers=2).save_pretrained(tmp_path)
    peft_model = load(tmp_path).wrap_with_peft(peft_cli_overrides=ONLY_RANK)
    blocks = "model.backbone.transformer"
    assert set(lora_layers(peft_model)) == {
        *(f"{blocks}.transformer_blocks.{i}.attn.{name}" for i in range(2) for name in DOUBLE),
        *(f"{blocks}.single_transformer_blocks.{i}.attn.{name}" for i in range(2) for name in SINGLE),
    }  # the dual's expert, whose blocks use the same names, is trained in full instead
    full = {"patchwam": ["model.state_proj"], "learned_linear": ["model.state_proj", "model.codec"]}
    expected = full.get(kind, ["model.state_proj", "model.expert"])
    assert peft_model.peft_config["default"].modules_to_save == expected
    trainable = {
        n.removeprefix("base_model.model.") for n, p in peft_model.named_parameters() if p.requires_grad
    }
    in_full = {n for n in trainable if ".modules_to_save.default." in n}
    assert trainable - in_full == {
        f"{m}.lora_{ab}.default.weight" for m in lora_layers(peft_model) for ab in "AB"
    }
    assert {n.split(".modules_to_save.")[0] for n in in_full} == set(expected)
    if kind == "dual":  # the expert is trained whole: its blocks, embedding and readout
        assert any(".modules_to_save.default.double_blocks.0.attn.to_q." in n for n in in_full)


@pytest.mark.parametrize("kind", ["patchwam", "patchwam clean", "dual"])
def test_a_fresh_adapter_changes_no_number_and_each_adapter_reaches_the_velocity_and_the_chunk(
    kind, tmp_path
):
    kind, *mode = kind.split()
    tiny(kind, **({"prefix_conditioning": "clean"} if mode else {})).save_pretrained(tmp_path)
    policy = load(tmp_path)
    obs, g = observation(), torch.Generator().manual_seed(0)
    noise = chunk_noise(policy, obs) if kind != "dual" else torch.randn(2, 16, 14, generator=g)
    with torch.no_grad():  # the training pass's inputs: prefix, noisy frame and actions, noise levels
        text_block, mask, x_ref, _ = policy._prefix(training_batch())
    x, u = torch.randn_like(x_ref), torch.randn(2, 16, 14 if kind == "dual" else 192, generator=g)
    sigma = torch.tensor([0.3, 0.8])

    def outputs(model):
        model.eval()
        with torch.no_grad():
            v_x, v_u = policy.model.velocity(text_block, mask, x_ref, x, u, sigma, sigma)
        return model.predict_action_chunk(dict(obs), noise=noise), torch.cat([v_x.flatten(), v_u.flatten()])

    chunk0, velocity0 = outputs(policy)
    peft_model = policy.wrap_with_peft(peft_cli_overrides=ONLY_RANK)
    chunk, velocity = outputs(peft_model)  # LoRA's B starts at 0: the checkpoint's numbers, exactly
    assert torch.equal(chunk, chunk0) and torch.equal(velocity, velocity0)
    last_single_out = "model.backbone.transformer.single_transformer_blocks.0.attn.to_out"
    for name, layer in lora_layers(peft_model).items():  # each adapter is called by PatchWAM's processors
        with torch.no_grad():
            layer.lora_B["default"].weight.fill_(0.5)
        chunk, velocity = outputs(peft_model)
        with torch.no_grad():
            layer.lora_B["default"].weight.zero_()
        assert not torch.equal(velocity, velocity0), name
        # the dual samples its actions against the prefix's keys and values, which the last block's
        # output projection does not reach (it shapes the backbone's future-frame output only)
        unchanged = (kind, name) == ("dual", last_single_out)
        assert torch.equal(chunk, chunk0) if unchanged else not torch.equal(chunk, chunk0), name


def test_the_frozen_base_is_held_in_bf16_while_the_adapters_and_the_new_modules_train_in_fp32(tmp_path):
    tiny("patchwam", dtype="bfloat16", peft_base_dtype="bfloat16").save_pretrained(tmp_path)
    policy = PatchWAMPolicy.from_pretrained(tmp_path)
    peft_model = policy.wrap_with_peft(peft_cli_overrides=ONLY_RANK)
    peft_model.train()
    loss, _ = peft_model.forward(training_batch())
    loss.backward()
    transformer = policy.model.backbone.transformer
    frozen = [p for p in transformer.parameters() if not p.requires_grad]
    trained = [(n, p) for n, p in peft_model.named_parameters() if p.requires_grad]
    assert frozen and all(p.dtype == torch.bfloat16 for p in frozen)
    assert all(p.dtype == torch.float32 and p.grad is not None for _, p in trained)
    assert any("state_proj.modules_to_save" in n for n, _ in trained)
    peft_model.eval()  # sampling runs on the bf16 base under autocast
    assert torch.isfinite(peft_model.predict_action_chunk(observation())).all()


def test_gradient_checkpointing_gives_the_adapters_the_same_gradients(tmp_path):
    tiny("patchwam").save_pretrained(tmp_path)  # the memory figure's LoRA rows assume it
    grads = []
    for checkpointing in (False, True):
        config = PreTrainedConfig.from_pretrained(tmp_path)
        config.gradient_checkpointing = checkpointing
        policy = PatchWAMPolicy.from_pretrained(tmp_path, config=config)
        torch.manual_seed(0)  # the same LoRA A
        peft_model = policy.wrap_with_peft(peft_cli_overrides=ONLY_RANK)
        with torch.no_grad():  # B = 0 would leave A without a gradient
            for layer in lora_layers(peft_model).values():
                layer.lora_B["default"].weight.fill_(0.1)
        peft_model.train()
        torch.manual_seed(3)
        peft_model.forward(training_batch())[0].backward()
        grads.append({n: p.grad for n, p in peft_model.named_parameters() if p.requires_grad})
    assert grads[0].keys() == grads[1].keys() and all(g.abs().sum() > 0 for g in grads[0].values())
    for name, grad in grads[0].items():
        torch.testing.assert_close(grads[1][name], grad, rtol=1e-4, atol=1e-6, msg=name)


def test_a_bf16_base_needs_bf16_compute_and_a_peft_run():
    with pytest.raises(ConfigError, match=r"peft_base_dtype=bfloat16 --policy.dtype=bfloat16"):
        tiny("patchwam", dtype="float32", peft_base_dtype="bfloat16")
    policy = tiny("patchwam", dtype="bfloat16", peft_base_dtype="bfloat16").train()
    with pytest.raises(ConfigError, match=r"trains in full \(no `--peft\.\*`\).*--peft\.r=16"):
        policy.forward(training_batch())


# ---- a new embodiment (in process: the policy lerobot-train builds) --------------------------------
@pytest.mark.parametrize(
    "kind, starts_afresh",
    [
        ("patchwam", ["model.state_proj"]),
        ("learned_linear", ["model.codec.decoder", "model.codec.encoder", "model.state_proj"]),
        ("dual", ["model.expert.action_embedder", "model.expert.action_readout", "model.state_proj"]),
    ],
)
def test_a_new_embodiment_loads_what_fits_and_starts_afresh_what_depends_on_the_sizes(
    kind, starts_afresh, data14, data4, tmp_path
):
    trained = tiny(kind)
    with torch.no_grad():  # as if trained: no weight is at its initial value
        for p in trained.parameters():
            p.add_(0.01)
    ckpt = save_checkpoint(trained, tmp_path / "ckpt", data14)
    meta = LeRobotDatasetMetadata("local/tiny", root=data4)
    with pytest.raises(ValueError, match=r"`action` of shape \(14,\).* gives `action` of shape \(4,\).*"
                       r"--policy.new_embodiment=true"):  # fmt: skip
        make_policy(fine_tuning_config(ckpt), ds_meta=meta)
    policy = make_policy(fine_tuning_config(ckpt, new_embodiment=True), ds_meta=meta)
    expected = sorted(f"{m}.{p}" for m in starts_afresh for p in ("weight", "bias"))
    assert policy._reinitialised == expected
    saved, now = load_file(ckpt / "model.safetensors"), policy.state_dict()
    assert all(torch.equal(now[k], saved[k]) for k in now if k not in expected)  # the rest is loaded
    assert not any(torch.equal(now[k], saved[k]) for k in expected if now[k].shape == saved[k].shape)
    assert any(now[k].shape != saved[k].shape for k in expected)
    assert policy.model.state_proj.in_features == 4
    assert policy.model.action_noise_shape(1)[-1] == (4 if kind == "dual" else 192)
    if kind != "dual":  # Action-as-Patch rebuilt for A = 4: r = floor(192 / 4)
        assert (policy.model.codec.action_dim, policy.model.codec.r) == (4, 48)
    # lerobot-train builds the processors from the dataset: the new sizes and statistics
    assert policy.config.pretrained_path is None and not policy.config.new_embodiment
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=None, dataset_stats=meta.stats)
    check = next(s for s in pre.steps if isinstance(s, PatchWAMFeatureCheckStep))
    assert check.state_dim == 4
    normaliser = pre.steps[-1]
    torch.testing.assert_close(
        normaliser._tensor_stats["action"]["mean"], torch.as_tensor(meta.stats["action"]["mean"]).float()
    )
    policy.train()
    loss, _ = policy.forward(training_batch(action_dim=4, state_dim=4))
    assert torch.isfinite(loss)


def test_a_new_embodiment_keeps_the_cameras_and_is_only_for_fine_tuning(base, data4, tmp_path):
    other_cam = make_dataset(
        tmp_path / "front", episodes=1, length=20, action_dim=4, state_dim=4, cam="front"
    )
    meta = LeRobotDatasetMetadata("local/tiny", root=other_cam)
    with pytest.raises(ValueError, match=r"camera layout \[\['observation.images.top'\]\] and the composed "
                       r"image size \(32, 32\) stay .* no camera \['observation.images.top'\]"):  # fmt: skip
        make_policy(fine_tuning_config(base, new_embodiment=True), ds_meta=meta)
    env = PatchWAMMetaworldEnvConfig(observation_height=32, observation_width=32)  # lerobot-eval on A = 4
    with pytest.raises(ValueError, match=r"applies to fine-tuning .* evaluate the fine-tuned checkpoint"):
        make_policy(fine_tuning_config(base, new_embodiment=True), env_cfg=env)
    policy = make_policy(
        fine_tuning_config(base, new_embodiment=True),
        ds_meta=LeRobotDatasetMetadata("local/tiny", root=data4),
    )
    with pytest.raises(ValueError, match=r"re-initialised `model.state_proj`.*would stay random"):
        policy.wrap_with_peft(peft_cli_overrides={**ONLY_RANK, "full_training_modules": []})


# ---- lerobot-train, lerobot-eval --------------------------------------------------------------------
def fine_tune_args(ckpt: Path, data: Path, out: Path, *extra: str) -> list[str]:
    """``lerobot-train --policy.path=CKPT`` with the tiny training flags the other tests share."""
    own = [
        a
        for a in tiny_train_args(data, out, *extra)
        if not a.startswith(("--policy.type", "--policy.preset"))
    ]
    return [f"--policy.path={ckpt}", *own]


def adapter_of(base, data, tmp_path_factory, *extra) -> Path:
    out = tmp_path_factory.mktemp("peft") / "train"
    with pytest.MonkeyPatch.context() as monkeypatch:
        lerobot_train(monkeypatch, *fine_tune_args(base, data, out, "--peft.r=4", *extra))
    return out / "checkpoints" / "last" / "pretrained_model"


def load_adapter(folder: Path, data: Path, seed: int = 0):
    """As lerobot-eval and lerobot-rollout do: the config, then LeRobot's PEFT loading."""
    cfg = PreTrainedConfig.from_pretrained(folder)
    cfg.pretrained_path = folder
    torch.manual_seed(seed)
    return make_policy(cfg, ds_meta=LeRobotDatasetMetadata("local/tiny", root=data)).eval()


@pytest.fixture(scope="module")
def adapter(base, data14, tmp_path_factory):
    return adapter_of(base, data14, tmp_path_factory)


@pytest.fixture(scope="module")
def moved(base, data4, tmp_path_factory):
    return adapter_of(base, data4, tmp_path_factory, "--policy.new_embodiment=true")


@pytest.mark.slow
def test_lerobot_train_with_only_a_rank_writes_an_adapter_that_changes_only_adapters_and_new_modules(
    adapter, base, data14
):
    peft_config = json.loads((adapter / "adapter_config.json").read_text())
    assert peft_config["base_model_name_or_path"] == str(base) and peft_config["r"] == 4
    assert peft_config["target_modules"] == LORA_TARGETS and peft_config["modules_to_save"] == [
        "model.state_proj"
    ]
    assert json.loads((adapter / "config.json").read_text())["use_peft"] is True
    assert not (adapter / "model.safetensors").exists()  # the base is not copied
    saved = [k.removeprefix("base_model.model.") for k in load_file(adapter / "adapter_model.safetensors")]
    assert {k for k in saved if "lora_" not in k} == {"model.state_proj.weight", "model.state_proj.bias"}
    checkpoint = PatchWAMPolicy.from_pretrained(base).state_dict()
    tuned = {
        k.removeprefix("base_model.model."): t for k, t in load_adapter(adapter, data14).state_dict().items()
    }
    for key, value in tuned.items():
        frozen = key.replace(".base_layer.", ".").replace(".original_module.", ".")
        if "lora_B" in key:
            assert value.abs().sum() > 0, key  # trained away from its zero start
        elif ".modules_to_save.default." in key:  # the state projection, trained in full
            assert not torch.equal(value, checkpoint[key.replace(".modules_to_save.default.", ".")]), key
        elif "lora_A" not in key:
            assert torch.equal(value, checkpoint[frozen]), key  # everything else is the checkpoint's


@pytest.mark.slow
def test_another_robot_is_refused_without_the_flag_naming_it(base, data4, tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"gives `action` of shape \(4,\).*--policy.new_embodiment=true"):
        lerobot_train(monkeypatch, *fine_tune_args(base, data4, tmp_path / "out", "--peft.r=4"))


@pytest.mark.slow
def test_a_new_embodiment_fine_tunes_with_the_flag_and_its_adapter_runs_in_lerobot_eval_and_rollout(
    moved, data4, tmp_path, monkeypatch
):
    config = json.loads((moved / "config.json").read_text())
    assert config["new_embodiment"] is True and config["output_features"]["action"]["shape"] == [4]
    assert config["input_features"]["observation.state"]["shape"] == [4]
    pre = json.loads((moved / "policy_preprocessor.json").read_text())
    check = next(s for s in pre["steps"] if s.get("class", "").endswith("PatchWAMFeatureCheckStep"))
    assert check["config"]["state_dim"] == 4
    stats = load_file(next(moved.glob("policy_preprocessor_step_*_normalizer_processor.safetensors")))
    meta = LeRobotDatasetMetadata("local/tiny", root=data4)
    torch.testing.assert_close(
        stats["observation.state.mean"], torch.as_tensor(meta.stats["observation.state"]["mean"]).float()
    )
    # lerobot-eval's loader and lerobot-rollout's give the same policy under different seeds: the base's
    # re-initialised layers are replaced by the adapter's trained copies, no random weight is left
    from lerobot.rollout.context import _load_pretrained_policy

    obs, noise = observation(B=1, state_dim=4), torch.randn(1, 16 + 16, 192)
    cfg = PreTrainedConfig.from_pretrained(moved)
    cfg.pretrained_path = moved
    torch.manual_seed(1)
    rollout_policy = _load_pretrained_policy(cfg).eval()
    chunks = [
        p.predict_action_chunk(dict(obs), noise=noise) for p in (load_adapter(moved, data4), rollout_policy)
    ]
    torch.testing.assert_close(chunks[0], chunks[1])
    lerobot_eval(
        monkeypatch,
        f"--policy.path={moved}",
        "--env.type=patchwam_metaworld",
        "--env.observation_height=32",
        "--env.observation_width=32",
        "--env.episode_length=4",
        '--rename_map={"observation.image": "observation.images.top"}',
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        f"--output_dir={tmp_path / 'eval'}",
    )
    assert json.loads((tmp_path / "eval" / "eval_info.json").read_text())["overall"]["n_episodes"] == 1
