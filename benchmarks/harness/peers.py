"""The models compared and the tasks they are compared on: PatchWAM's and the peers' settings, the
``lerobot-train`` command of each, and in-process builders of each at CPU size."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.metaworld import DIFFICULTY_TO_TASKS, TASK_DESCRIPTIONS
from lerobot.policies.factory import get_policy_class
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

import lerobot_patchwam  # noqa: F401  (registers the policy types)
from lerobot_patchwam.commands.runner import bin_path
from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig
from lerobot_patchwam.patchwam_dual.configuration_patchwam_dual import PatchWAMDualConfig
from lerobot_patchwam.sim.libero import CAMERAS as LIBERO_CAMERAS
from lerobot_patchwam.sim.libero_expert import parse_task
from lerobot_patchwam.sim.record import evaluation_episode_length, record
from lerobot_patchwam.sim.tasks import FETCH_TASKS, is_libero, task_spec

ROOT = Path(__file__).resolve().parents[2]


PATCHWAM_CONFIG = ROOT / "configs" / "demo_drawer_open.json"
# The demo's configuration before the tuning sweep chose its setting (``clean`` at K = 2, replanning
# every 4): the tuning sweep's declared PatchWAM base, and what the earlier benchmarks on top of the
# demo's configuration (the prefix modes, the world-model sweep, the first comparison table) ran.
EARLIER_DEMO = {
    "policy.prefix_conditioning": "noisy",
    "policy.num_inference_steps": "5",
    "policy.n_action_steps": "2",
}
# its updates, pinned here so that the benchmarks on it stay as published if the demo changes
EARLIER_DEMO_STEPS = 1300
# Every benchmark's PatchWAM computes in float32, as the peers do (LeRobot's ``use_amp`` off) and as
# every published table was measured; the demo's configuration says ``auto``.
FLOAT32 = {"policy.dtype": "float32"}


# Two easy, two medium and two hard tasks of LeRobot's MetaWorld difficulty groups, and Fetch.
TASKS = (
    "drawer-open-v3",
    "button-press-topdown-v3",
    "basketball-v3",
    "peg-insert-side-v3",
    "pick-place-v3",
    "assembly-v3",
    "FetchPickAndPlace",
)


# What a careful CPU user would pick for 64x64 images, trained from scratch (no pretrained
# backbone); everything else is LeRobot's default. `--peer-flags act:--policy.X=Y` overrides.
PEERS = {
    "ACT": (
        "act",
        {
            "dim_model": 256,
            "n_encoder_layers": 2,
            "n_decoder_layers": 2,
            "dim_feedforward": 1024,
            "chunk_size": 20,
            "n_action_steps": 20,
            "pretrained_backbone_weights": "null",
        },
    ),
    "Diffusion Policy": (
        "diffusion",
        {
            "down_dims": "[256,512,1024]",
            "horizon": 16,
            "n_action_steps": 8,
            "noise_scheduler_type": "DDIM",
            "num_inference_steps": 10,
            "crop_shape": "null",
            "pretrained_backbone_weights": "null",
        },
    ),
}


MODELS = ("PatchWAM", *PEERS)
POLICY_TYPES = {"PatchWAM": "patchwam", **{m: t for m, (t, _) in PEERS.items()}}  # model -> --policy.type


# Updates between checkpoints: the stop loses at most this many updates. On a busy 2-core machine
# ACT did about 2 updates/s and Diffusion Policy 0.5; `--peer-flags diffusion:--save_freq=N` changes one.
SAVE_EVERY = {"PatchWAM": 50, "ACT": 100, "Diffusion Policy": 50}


MAX_STEPS = 10_000_000  # "train until stopped"; LeRobot's schedules then see a very long run


def difficulty(task: str) -> str:
    if is_libero(task):
        return parse_task(task)[0]  # the suite
    if task in FETCH_TASKS:
        return "fetch"
    return next((g for g, tasks in DIFFICULTY_TO_TASKS.items() if task in tasks), "-")


def env_type(task: str) -> str:
    if is_libero(task):
        return "libero"  # LeRobot's own
    return "patchwam_fetch" if task in FETCH_TASKS else "patchwam_metaworld"


def description(task: str) -> str:
    if is_libero(task):
        from lerobot_patchwam.sim.libero import task_description

        return task_description(task)
    if task in FETCH_TASKS:
        from lerobot_patchwam.sim.fetch import DESCRIPTIONS

        return DESCRIPTIONS[task]
    return TASK_DESCRIPTIONS[task]


def episode_length(task: str, longest_demonstration: int) -> int:
    """An evaluation episode's step limit: the task's longest demonstration plus 50%
    (``evaluation_episode_length``), on LIBERO its suite's limit in LeRobot's env (280 steps for
    LIBERO-Object, which its longest scripted demonstrations nearly fill)."""
    if is_libero(task):
        return task_spec(task).max_steps
    return evaluation_episode_length(longest_demonstration)


# A setting's one key that is no ``lerobot-train`` flag: its frames are recorded and evaluated at
# this multiple of the comparison's size, each rendered pixel repeated (``--env.upsample``): a larger
# input with no more detail, for a peer whose network downsamples too far (ACT's ResNet-18 ends at
# 2x2 on 64x64 frames). PatchWAM's codec is fitted at the comparison's size, so it takes none.
UPSAMPLE = "upsample"


def upsample_of(model: str, flags: dict[str, str]) -> int:
    """The ``UPSAMPLE`` among ``model``'s flags (1: none)."""
    up = int(flags.get(UPSAMPLE, 1))
    if up != 1 and model == "PatchWAM":
        raise SystemExit(
            f"`{UPSAMPLE}` {up} for PatchWAM: its codec is fitted at the comparison's frame size."
        )
    return up


def training_flags(args, policy_type: str) -> dict[str, str]:
    """The ``lerobot-train`` flags this comparison's setting gives a policy type (its ``--settings``
    choice under its ``--peer-flags``), without ``UPSAMPLE``, which sets the recording instead."""
    return {k: v for k, v in args.flags[policy_type].items() if k != UPSAMPLE}


def recording(root: Path, tasks, episodes: int, image_size: int, upsample: int = 1, **options) -> Path:
    """The demonstrations of ``tasks`` at ``root`` (``record``ed at the first call, ``options``
    passed on), or with ``upsample`` the same episodes (the same seeds and noise) enlarged by it,
    beside them at ``ROOT_xN``."""
    if upsample != 1:
        root = root.with_name(f"{root.name}_x{upsample}")
    if not root.exists():
        record(tasks, root, episodes, image_size * upsample, upsample=upsample, **options)
    return root


def parse_flags(flags: list[str]) -> dict[str, dict[str, str]]:
    """``MODEL:--policy.X=Y`` (MODEL: patchwam, act, diffusion) -> {policy type: {"policy.X": "Y"}}."""
    types = {"patchwam": "patchwam", **{t: t for t, _ in PEERS.values()}}
    out: dict[str, dict[str, str]] = {t: {} for t in types}
    for flag in flags:
        model, sep, rest = flag.partition(":")
        if not sep or model not in types or not rest.startswith("--") or "=" not in rest:
            raise SystemExit(
                f"Bad --peer-flags entry {flag!r}: write MODEL:--key=value with MODEL one of {', '.join(types)}."
            )
        key, value = rest[2:].split("=", 1)
        out[model][key] = value
    return out


def tuned_flags(sweep_json: Path, budget_minutes: float) -> dict[str, dict[str, str]]:
    """The ``lerobot-train`` flags a tuning sweep chose for each model (``chosen`` in its
    ``sweep.json``), by policy type, with the wall-clock schedule set to this comparison's budget.
    Refused where the file chose nothing."""
    try:
        chosen = json.loads(Path(sweep_json).read_text())["chosen"]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"--settings {sweep_json}: not a tuning sweep's sweep.json ({e}).") from None
    if not chosen:
        raise SystemExit(
            f"--settings {sweep_json}: the sweep has chosen no setting yet (no model scored on both tasks)."
        )
    out = {}
    for model, c in chosen.items():
        flags = dict(c["flags"])
        if "scheduler.budget_s" in flags:
            flags["scheduler.budget_s"] = str(60 * budget_minutes)
        out[POLICY_TYPES[model]] = flags
    return out


class Frame(NamedTuple):
    """PatchWAM's composed image: its size, its rows' heights and its camera layout (None: the
    policy's defaults), named as ``fit_codec`` takes them."""

    image_size: list[int]
    row_heights: list[int] | None = None
    camera_layout: list[list[str]] | None = None


def patchwam_frame(image_size: int, cameras: str = "", task: str = "", below: int | None = None) -> Frame:
    """PatchWAM's composed image for the recorded cameras (``--cameras``): the square frame, or
    with several cameras the paper's layout, the first at full size over the others side by side at
    half height (64: a 64 x 64 scene over a 32 x 64 wrist view), or ``below`` rows high; on LIBERO,
    whose recordings hold the agent and wrist views, the paper's LIBERO layout, the two side by side
    at full size."""
    if is_libero(task):
        return Frame([image_size, 2 * image_size], camera_layout=[list(LIBERO_CAMERAS)])
    if len([c for c in cameras.split(",") if c.strip()]) <= 1:
        return Frame([image_size, image_size])
    below = below or image_size // 2
    return Frame([image_size + below, image_size], [image_size, below])


def compact(value) -> str:
    """A list as a ``lerobot-train`` flag's value: JSON without spaces."""
    return json.dumps(value, separators=(",", ":"))


def train_command(
    model: str,
    data: Path,
    codec: Path | None,
    run_dir: Path,
    seed: int,
    args,
    pretrained: Path | None = None,
    task: str = "",
) -> list[str]:
    """``lerobot-train`` flags of one model (a dict, so that ``--peer-flags`` replaces a default).

    ``pretrained``: fine-tune that checkpoint (``--policy.path``), its policy fields and PatchWAM's
    codec kept; ``codec`` is then unused. ``task``: one of the dataset's tasks (its env decides
    PatchWAM's camera layout, ``patchwam_frame``)."""
    flags: dict[str, str] = {}
    policy_type = POLICY_TYPES[model]
    if pretrained is not None:
        flags |= {"policy.path": str(pretrained), "num_workers": "1", "wandb.enable": "false"}
        flags |= {"policy.device": "cpu", "policy.push_to_hub": "false", "log_freq": "50"}
    elif model == "PatchWAM":
        flags |= {"config_path": str(PATCHWAM_CONFIG), "policy.vae_path": str(codec)}
        flags |= FLOAT32
        frame = patchwam_frame(
            args.image_size, getattr(args, "cameras", ""), task, getattr(args, "lower_row_height", None)
        )
        flags |= {"policy.image_size": compact(frame.image_size)}
        flags |= {"policy.camera_row_heights": compact(frame.row_heights)} if frame.row_heights else {}
        flags |= {"policy.camera_layout": compact(frame.camera_layout)} if frame.camera_layout else {}
    else:
        _, fields = PEERS[model]
        flags |= {"policy.type": policy_type, **{f"policy.{k}": str(v) for k, v in fields.items()}}
        flags |= {"policy.device": "cpu", "policy.push_to_hub": "false", "num_workers": "1"}
        flags |= {"log_freq": "50", "wandb.enable": "false"}
    flags |= {
        "dataset.repo_id": f"local/{data.name}",
        "dataset.root": str(data),
        "steps": str(MAX_STEPS),
        "save_freq": str(SAVE_EVERY[model]),
        "batch_size": str(args.batch_size),
        "seed": str(seed),
        "output_dir": str(run_dir / "train"),
    }
    flags |= training_flags(args, policy_type)
    return [bin_path("lerobot-train"), *(f"--{k}={v}" for k, v in flags.items())]


IMAGE, STATE, ACT_DIM = 64, 4, 4


INPUTS = {
    OBS_IMAGE: PolicyFeature(FeatureType.VISUAL, (3, IMAGE, IMAGE)),
    OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE,)),
}


OUTPUTS = {ACTION: PolicyFeature(FeatureType.ACTION, (ACT_DIM,))}


def peer_fields(name: str) -> tuple[str, dict]:
    """The policy type and fields of a peer, from the comparison's settings (its CLI strings parsed)."""
    policy_type, fields = PEERS[name]
    parse = lambda v: json.loads(v) if isinstance(v, str) and (v == "null" or v.startswith("[")) else v  # noqa: E731
    return policy_type, {k: parse(v) for k, v in fields.items()}


def observation(batch: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        OBS_IMAGE: torch.rand(batch, 3, IMAGE, IMAGE, generator=g),
        OBS_STATE: torch.randn(batch, STATE, generator=g),
        "task": ["Open the drawer"] * batch,
    }


def build(name: str, K: int, **overrides):
    """A model of ``--models`` in eval mode; ``overrides`` are PatchWAM config fields (e.g. ``dtype``)."""
    torch.manual_seed(0)
    if name.startswith("PatchWAM") or name == "dual expert":
        cls = PatchWAMDualConfig if name == "dual expert" else PatchWAMConfig
        mode = {"prefix_conditioning": "clean"} if name == "PatchWAM clean" else {}
        cfg = cls(
            preset="cpu-small",
            input_features=INPUTS,
            output_features=OUTPUTS,
            device="cpu",
            num_inference_steps=K,
            **mode,
            **overrides,
        )
        return get_policy_class(cfg.type)(cfg).eval()
    from lerobot.configs.policies import PreTrainedConfig

    kind, fields = peer_fields(name)
    if kind == "diffusion":
        fields["num_inference_steps"] = K
    cfg = PreTrainedConfig.get_choice_class(kind)(
        input_features=INPUTS, output_features=OUTPUTS, device="cpu", **fields
    )
    return get_policy_class(kind)(cfg).eval()
