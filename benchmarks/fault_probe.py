"""Fault probe: bad inputs and faults as a new user meets them, each run the way the user would, and
what the user sees (a clear error, a warning, or nothing).

    python -m benchmarks.fault_probe --output benchmarks/results/fault_probe.json

Each case builds what it needs (a tiny dataset or checkpoint, ``tiny`` preset, CPU) and reports a
verdict (``refused``, ``warned``, ``fixed`` where the behaviour itself was wrong, or ``silent``) and the
first line of the message a user gets. The cases reach the same code the commands named in the table
run: ``lerobot-train`` in this process (``lerobot.scripts.lerobot_train.train``), ``lerobot-eval``'s
loading through ``from_pretrained`` with the overridden config, as ``make_policy`` does. Run it with
``PYTHONPATH=OTHER_CHECKOUT/src`` to probe another version of the package with today's module layout
(RESULTS.md's "before" column: the package at 73f24c8, probed by this script as of commit f11e6a5,
which used that layout's module paths).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch

from lerobot_patchwam.commands.runner import own_process_tmp

from .harness.tiny import (
    CAM,
    Warnings,
    batch,
    config,
    dataset,
    first_line,
    lerobot_train,
    policy,
    train_args,
    zero_velocity,
)

ROOT = Path(__file__).resolve().parents[1]
LONG = " ".join(["word"] * 20)


# ---- the cases: each returns (verdict, what the user sees) --------------------------------------
def padded_mask_under_rename(tmp: Path):
    from lerobot.processor import RenameObservationsProcessorStep
    from lerobot.processor.converters import batch_to_transition, transition_to_batch

    from lerobot_patchwam.data.reading import open_dataset

    root = dataset(tmp / "data", cam="cam_high")
    item = open_dataset(root, "local/probe", policy_config=config())[10]  # frame 10 + 16 is past the end
    rename = RenameObservationsProcessorStep({"observation.images.cam_high": CAM})
    renamed = transition_to_batch(rename(batch_to_transition(item)))
    b = {k: (v[None] if isinstance(v, torch.Tensor) else [v]) for k, v in renamed.items()}
    mask = policy()._future_is_pad(b)
    if mask is not None and bool(mask.all()):
        return "fixed", "the padded future frame is masked (read from the flag under the dataset's name)"
    return "silent", "the padded future frame enters the loss (no flag under the policy's camera name)"


def stride_on_fine_tune(tmp: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy
    from lerobot_patchwam.training.windows import strided_windows

    with strided_windows(4):
        policy(window_stride=4).save_pretrained(tmp / "ckpt")
    meta = LeRobotDatasetMetadata("local/probe", root=dataset(tmp / "data"))
    try:
        PatchWAMPolicy.from_pretrained(tmp / "ckpt", config=config(window_stride=4), dataset_meta=meta)
    except Exception as err:
        return "refused", first_line(err)
    return "silent", "loads and trains on every window start"


def bf16_targets(tmp: Path):
    p = policy(interface="learned_linear")
    p.model.velocity = zero_velocity

    def loss(dtype):
        p.config.dtype = dtype
        torch.manual_seed(0)
        return float(p.forward(batch())[0])

    fp32, bf16 = loss("float32"), loss("bfloat16")
    gap = abs(bf16 - fp32) / fp32
    verdict = "fixed" if gap < 1e-6 else "silent"
    return (
        verdict,
        f"learned-linear targets: loss under bf16 autocast off the fp32 one by {gap:.1e} (relative)",
    )


@functools.cache
def two_processes():
    """Both multi-process cases from one torchrun (``tests/distributed_worker.py``, two CPU
    processes): the draws of each process, and a NaN loss on one of them."""
    tmp = Path(tempfile.mkdtemp(prefix="fault-probe-ranks-"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {"OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "PYTHONPATH": ":".join(sys.path)}
    command = [str(Path(sys.executable).parent / "torchrun"), "--nproc_per_node=2", f"--master_port={port}"]
    try:
        proc = subprocess.run(
            [*command, str(ROOT / "tests" / "distributed_worker.py"), str(tmp)],
            env={**os.environ, **env},
            capture_output=True,
            text=True,
            timeout=120,
        )
    except subprocess.TimeoutExpired:
        return None
    finally:
        ranks = [json.loads(f.read_text()) for f in sorted(tmp.glob("rank*.json"))]
        shutil.rmtree(tmp, ignore_errors=True)
    return ranks if proc.returncode == 0 and len(ranks) == 2 else None


def same_noise_on_every_process(tmp: Path):
    ranks = two_processes()
    if ranks is None:
        return "silent", "the two-process run did not finish (see the non-finite case)"
    same = ranks[0]["sigma"] == ranks[1]["sigma"]
    return (
        ("silent", "both processes drew the same noise levels")
        if same
        else (
            "fixed",
            "each process draws its own noise levels, noise and augmentation",
        )
    )


def nan_on_one_process(tmp: Path):
    ranks = two_processes()
    if ranks is None:
        return "silent", "the two-process run did not finish in 120 s"
    if ranks[0]["stopped"] is None:
        return "silent", (
            "only the process with the NaN stops; the other goes on (in training it then waits in the next "
            "gradient all-reduce until the collective times out)"
        )
    return "refused", first_line(ranks[0]["stopped"])


def fsdp_reduce_dtype(tmp: Path):
    from accelerate.utils import DistributedType, FullyShardedDataParallelPlugin

    plugin = FullyShardedDataParallelPlugin(fsdp_version=1)
    plugin.set_mixed_precision("bf16")
    try:
        from lerobot_patchwam.training.distributed import reduce_gradients_in_fp32
    except ImportError:
        return "silent", "gradients reduce-scattered in torch.bfloat16, the batch cast to bf16"
    reduce_gradients_in_fp32(
        type("State", (), {"distributed_type": DistributedType.FSDP, "fsdp_plugin": plugin})
    )
    policy_ = plugin.mixed_precision_policy
    verdict = "fixed" if policy_.reduce_dtype == torch.float32 else "silent"
    return (
        verdict,
        f"gradients reduce-scattered in {policy_.reduce_dtype}, batch cast: {policy_.cast_root_forward_inputs}",
    )


def old_dual_checkpoint(tmp: Path):
    from lerobot.policies.factory import get_policy_class

    with Warnings() as w:
        p = get_policy_class("patchwam_dual").from_pretrained(
            ROOT / "tests" / "fixtures" / "patchwam_dual_tiny_7576c00"
        )
    p.save_pretrained(tmp / "resaved")
    saved = json.loads((tmp / "resaved" / "config.json").read_text())
    if saved.get("legacy_noisy_prefix"):
        return "warned", first_line(next(m for m in w.messages if "legacy_noisy_prefix" in m))
    return (
        "silent",
        f"loads without a word; saved again as prefix_conditioning={saved['prefix_conditioning']!r}",
    )


def long_instructions(tmp: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy

    from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig

    root = dataset(tmp / "data", tasks=[LONG + " open the drawer", LONG + " close the window"])
    meta = LeRobotDatasetMetadata("local/probe", root=root)
    try:
        make_policy(PatchWAMConfig(preset="tiny", device="cpu", push_to_hub=False), ds_meta=meta)
    except ValueError as err:
        return "refused", first_line(err)
    return "silent", "trains; the two tasks get bit-identical instructions"


def method_field_on_eval(tmp: Path):
    from lerobot.configs.policies import PreTrainedConfig

    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    policy().save_pretrained(tmp / "ckpt")
    overridden = PreTrainedConfig.from_pretrained(tmp / "ckpt")
    overridden.chunk_size = overridden.n_action_steps = 8
    try:
        PatchWAMPolicy.from_pretrained(tmp / "ckpt", config=overridden)
    except ValueError as err:
        return "refused", first_line(err)
    return "silent", "runs with H = 8 on a model trained with H = 16, exit 0"


def missing_codec_folder(tmp: Path):
    from lerobot_patchwam.commands.fit_codec import fit_codec
    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    fit_codec(dataset(tmp / "data"), tmp / "codec", token_dim=24)
    policy(image_codec="pca", vae_path=str(tmp / "codec")).save_pretrained(tmp / "ckpt")
    shutil.rmtree(tmp / "ckpt" / "image_codec")
    shutil.rmtree(tmp / "codec")
    try:
        PatchWAMPolicy.from_pretrained(tmp / "ckpt")
    except (OSError, ValueError) as err:
        message = first_line(err)
        return ("refused" if "image_codec/" in message else "misleading"), message
    return "silent", "loads"


def unwritable_output(tmp: Path):
    (tmp / "taken").write_text("a file")
    out = tmp / "taken" / "train"
    try:
        lerobot_train(*train_args(dataset(tmp / "data"), out))
    except Exception as err:
        trained = "before the first update" if "cannot be written" in str(err) else "at the first save"
        return ("refused" if trained.startswith("before") else "late"), f"{trained}: {first_line(err)}"
    return "silent", "trains"


def failed_push_without_checkpoint(tmp: Path):
    from types import SimpleNamespace

    from huggingface_hub import HfApi, ModelCard

    def fail(*a, **kw):
        raise ConnectionError("Failed to resolve 'huggingface.co'")

    patches = [
        (HfApi, "create_repo", lambda api, repo_id, **kw: SimpleNamespace(repo_id=repo_id)),
        (HfApi, "upload_folder", fail),
        (ModelCard, "validate", lambda *a, **kw: None),
    ]
    originals = [(o, n, getattr(o, n)) for o, n, _ in patches]
    for o, n, f in patches:
        setattr(o, n, f)
    try:
        with contextlib.suppress(RuntimeError):
            lerobot_train(
                *train_args(dataset(tmp / "data"), tmp / "out", "--save_checkpoint=false"),
                "--policy.push_to_hub=true",
                "--policy.repo_id=user/model",
            )
    finally:
        for o, n, f in originals:
            setattr(o, n, f)
    kept = tmp / "out" / "pretrained_model_not_pushed"
    if (kept / "policy_preprocessor.json").is_file():
        return "fixed", "weights, config, card and both processors kept in pretrained_model_not_pushed/"
    return "silent", "processors not kept: the suggested `hf upload` publishes a model lerobot-eval refuses"


def long_instruction_override(tmp: Path):
    p = policy()
    with Warnings() as w:
        p.text_features([LONG + " open the drawer"], "cpu")
    cut = [m for m in w.messages if "tokens, but the policy keeps" in m]
    return ("warned", first_line(cut[0])) if cut else ("silent", "cut to its first 16 words without a word")


def camera_of_another_name(tmp: Path):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import MetaworldEnv
    from lerobot.policies.factory import make_policy

    from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

    torch.manual_seed(0)
    cfg = config()
    cfg.input_features["observation.state"].shape, cfg.output_features["action"].shape = (4,), (4,)
    PatchWAMPolicy(cfg).save_pretrained(tmp / "ckpt")
    loaded = PreTrainedConfig.from_pretrained(tmp / "ckpt")
    loaded.pretrained_path = tmp / "ckpt"
    try:
        make_policy(loaded, env_cfg=MetaworldEnv(task="metaworld-drawer-open-v3"))
    except ValueError as err:
        text = " ".join(str(err).split())
        fits = '"observation.image": "observation.images.top"' in text
        return ("refused" if fits else "generic"), text[:300]
    return "silent", "runs"


def metaworld_episode_length(tmp: Path):
    from lerobot.envs.configs import MetaworldEnv
    from lerobot.envs.metaworld import MetaworldEnv as Env

    cfg = MetaworldEnv(task="metaworld-drawer-open-v3", episode_length=100)
    steps = Env(cfg.task, **cfg.gym_kwargs)._max_episode_steps
    verdict = "LeRobot's" if steps != cfg.episode_length else "honoured"
    return verdict, f"--env.episode_length=100 gives episodes of {steps} steps (docs/simulators.md says so)"


CASES: list[tuple[str, str, Callable]] = [
    ("padded future frame under --rename_map", "lerobot-train ... --rename_map='{\"observation.images.cam_high\": \"observation.images.top\"}'", padded_mask_under_rename),
    ("window stride on fine-tune / resume", "lerobot-train --policy.path=CKPT_TRAINED_WITH_STRIDE_4 ...", stride_on_fine_tune),
    ("bf16 regression targets", "lerobot-train --policy.interface=learned_linear --policy.dtype=bfloat16 ...", bf16_targets),
    ("the same noise on every process", "accelerate launch --num_processes=2 lerobot-train ...", same_noise_on_every_process),
    ("non-finite loss on one process", "accelerate launch --num_processes=2 lerobot-train ... (NaN on one process)", nan_on_one_process),
    ("FSDP gradient reduction in bf16", "accelerate launch --config_file configs/accelerate_fsdp.yaml lerobot-train ...", fsdp_reduce_dtype),
    ("old dual-expert checkpoint", "lerobot-eval --policy.path=DUAL_CKPT_SAVED_BEFORE_THE_CLEAN_PREFIX ...", old_dual_checkpoint),
    ("instructions equal after the text slots", "lerobot-train on a dataset of two 24-word instructions differing after word 20", long_instructions),
    ("method field changed on a checkpoint", "lerobot-eval --policy.path=CKPT --policy.chunk_size=8 --policy.n_action_steps=8", method_field_on_eval),
    ("checkpoint missing its image_codec/", "lerobot-eval --policy.path=PCA_CKPT_WITHOUT_IMAGE_CODEC ...", missing_codec_folder),
    ("unwritable output folder", "lerobot-train ... --output_dir=A_FILE/train", unwritable_output),
    ("instruction longer than the text slots", "lerobot-eval --policy.path=CKPT ... with a 23-word --env.task instruction", long_instruction_override),
    ("camera of another name at evaluation", "lerobot-eval --policy.path=CKPT_WITH_observation.images.top --env.type=metaworld", camera_of_another_name),
    ("LeRobot's metaworld env and --env.episode_length", "lerobot-eval --env.type=metaworld --env.episode_length=100 ...", metaworld_episode_length),
    ("failed push, --save_checkpoint=false", "lerobot-train ... --policy.push_to_hub=true --save_checkpoint=false (Hub unreachable)", failed_push_without_checkpoint),
]  # fmt: skip


def table(before: list[dict], after: list[dict]) -> str:
    """The two runs side by side: case, command, verdict before and after, what a user now sees."""
    rows = ["| case | command | before | after | what the user sees now |", "|---|---|---|---|---|"]
    earlier = {c["case"]: c for c in before}
    for c in after:
        old = earlier.get(c["case"], {"verdict": "-"})
        seen = c["seen"].replace("|", "\\|")
        rows.append(f"| {c['case']} | `{c['command']}` | {old['verdict']} | {c['verdict']} | {seen} |")
    return "\n".join(rows)


@own_process_tmp()
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--output", type=Path, default=Path("outputs/fault_probe.json"))
    p.add_argument("--only", nargs="*", help="names of cases to run (default: all)")
    p.add_argument(
        "--table",
        nargs=2,
        type=Path,
        metavar=("BEFORE", "AFTER"),
        help="print the Markdown table of two runs",
    )
    args = p.parse_args()
    if args.table:
        print(table(*(json.loads(path.read_text())["cases"] for path in args.table)))
        return
    torch.set_num_threads(1)
    import lerobot_patchwam

    results = []
    for name, command, case in CASES:
        if args.only and name not in args.only:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            try:
                verdict, seen = case(Path(tmp))
            except Exception as err:  # a case that itself fails is reported as such
                verdict, seen = "error", f"{type(err).__name__}: {first_line(err)}"
        print(f"{name}: {verdict}: {seen}", flush=True)
        results.append({"case": name, "command": command, "verdict": verdict, "seen": seen})
    args.output.parent.mkdir(parents=True, exist_ok=True)
    payload = {"package": str(Path(lerobot_patchwam.__file__).parent), "cases": results}
    args.output.write_text(json.dumps(payload, indent=1) + "\n")


if __name__ == "__main__":
    main()
