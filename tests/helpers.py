"""Tiny, seeded models and datasets built inside the tests (nothing is downloaded)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_patchwam.data.writing import atomic_dataset, write_episodes
from lerobot_patchwam.patchwam.configuration_patchwam import PatchWAMConfig
from lerobot_patchwam.patchwam.modeling_patchwam import PatchWAMPolicy

CAM = "observation.images.top"
BIN = Path(sys.executable).parent  # the environment's console scripts
CLI_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}


def cli(command: str, *args: str, check: bool = True, timeout: int = 600) -> subprocess.CompletedProcess:
    """Run one of the environment's CLIs (``lerobot-train``, ``patchwam-record``, ...); with ``check``,
    fail the test with the end of its output unless it exits 0. ``.output`` holds stdout + stderr."""
    proc = subprocess.run(
        [str(BIN / command), *args], env=CLI_ENV, capture_output=True, text=True, timeout=timeout
    )
    proc.output = proc.stdout + proc.stderr
    if check:
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (for a torchrun rendezvous or a server)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tiny_train_args(
    data: Path,
    out: Path,
    *extra: str,
    policy_type: str = "patchwam",
    repo_id: str = "local/tiny",
    steps: int = 2,
) -> list[str]:
    """``lerobot-train`` flags for a few updates of the tiny preset on a local dataset, on the CPU."""
    return [
        f"--policy.type={policy_type}",
        "--policy.preset=tiny",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={data}",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        f"--steps={steps}",
        "--batch_size=2",
        "--num_workers=0",
        f"--save_freq={steps}",
        "--wandb.enable=false",
        f"--output_dir={out}",
        *extra,
    ]


def policy_features(cams=(CAM,), action_dim=14, state_dim=14, hw=(32, 32)):
    inputs = {k: PolicyFeature(FeatureType.VISUAL, (3, *hw)) for k in cams}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (state_dim,))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}


def tiny_policy(action_dim=14, state_dim=14, hw=(32, 32), cams=(CAM,), **overrides):
    i, o = policy_features(cams=cams, action_dim=action_dim, state_dim=state_dim, hw=hw)
    cfg = PatchWAMConfig(preset="tiny", input_features=i, output_features=o, device="cpu", **overrides)
    torch.manual_seed(0)
    return PatchWAMPolicy(cfg)


def lerobot_train(monkeypatch, *args):
    """``lerobot-train ARGS`` in this process (so that a test can stand in for the Hub)."""
    import sys

    from lerobot.scripts.lerobot_train import train

    monkeypatch.setattr(sys, "argv", ["lerobot-train", *args])
    train()


def lerobot_eval(monkeypatch, *args):
    """``lerobot-eval ARGS`` in this process (its console script's ``main``)."""
    import sys

    from lerobot.scripts.lerobot_eval import main

    monkeypatch.setattr(sys, "argv", ["lerobot-eval", *args])
    main()


def zero_velocity(text_block, mask, x_ref, x, u, *sigmas):
    """A stand-in for ``PatchWAMModel.velocity`` that predicts zero: isolates the loss and the solver
    from the network."""
    return torch.zeros_like(x), torch.zeros_like(u)


def training_batch(B=2, cams=(CAM,), action_dim=14, state_dim=14, hw=(32, 32), H=16, tasks=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    batch = {k: torch.rand(B, 2, 3, *hw, generator=g) for k in cams}
    batch["observation.state"] = torch.randn(B, 2, state_dim, generator=g)
    batch["action"] = torch.randn(B, H, action_dim, generator=g)
    batch["action_is_pad"] = torch.zeros(B, H, dtype=torch.bool)
    batch["task"] = tasks or ["pick up the cube"] * B
    return batch


def observation(B=2, cams=(CAM,), state_dim=14, hw=(32, 32), tasks=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.rand(B, 3, *hw, generator=g) for k in cams}
    obs["observation.state"] = torch.randn(B, state_dim, generator=g)
    obs["task"] = tasks or ["pick up the cube"] * B
    return obs


def chunk_noise(policy, obs, seed=0):
    """The initial noise of one chunk ``[x_1 ; u_1]`` for ``obs`` (its frame tokens, then the actions),
    to pass as ``predict_action_chunk(obs, noise=...)``."""
    x_ref = policy.image_codec.encode(obs[CAM])
    shape = (x_ref.shape[0], x_ref.shape[1] + policy.config.chunk_size, x_ref.shape[2])
    return torch.randn(shape, generator=torch.Generator().manual_seed(seed))


def make_dataset(
    root: Path,
    episodes=2,
    length=24,
    action_dim=14,
    state_dim=14,
    hw=(32, 32),
    cam="top",
    seed=0,
    lengths=None,
    nan_in=None,
    tasks=None,
):
    """A LeRobotDataset v3 of random frames with aloha's feature names, stored as images.

    ``lengths`` gives each episode its own length; ``nan_in`` = ``(key, episode, frame)`` writes NaN
    into one value of that frame; ``tasks`` gives each episode its instruction.
    """
    lengths = lengths or [length] * episodes
    rng = np.random.default_rng(seed)
    features = {
        f"observation.images.{cam}": {
            "dtype": "image",
            "shape": (*hw, 3),
            "names": ["height", "width", "channel"],
        },
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": None},
    }

    def episode(index, n):
        frames = [
            {
                f"observation.images.{cam}": rng.integers(0, 255, (*hw, 3), dtype=np.uint8),
                "observation.state": rng.standard_normal(state_dim).astype(np.float32),
                "action": rng.standard_normal(action_dim).astype(np.float32),
                "task": tasks[index] if tasks else "insert the peg",
            }
            for _ in range(n)
        ]
        if nan_in is not None and nan_in[1] == index:
            frames[nan_in[2]][nan_in[0]][0] = np.nan
        return frames

    with atomic_dataset("local/tiny", root, fps=50, features=features) as ds:
        write_episodes(ds, (episode(i, n) for i, n in enumerate(lengths)))
    return root


def save_tiny_flux2_klein(root: Path, words=("pick", "up", "the", "cube", "open", "drawer")) -> Path:
    """A FLUX.2 [klein]-shaped folder (vae/, text_encoder/, tokenizer/) with tiny random models."""
    from diffusers import AutoencoderKLFlux2
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, Qwen3Config, Qwen3ForCausalLM

    torch.manual_seed(0)
    vae = AutoencoderKLFlux2(
        down_block_types=("DownEncoderBlock2D",) * 2,
        up_block_types=("UpDecoderBlock2D",) * 2,
        block_out_channels=(8, 16),
        layers_per_block=1,
        latent_channels=4,
        norm_num_groups=4,
    )
    vae.save_pretrained(root / "vae")

    specials = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "[UNK]", "user", "assistant"]
    vocab = {w: i for i, w in enumerate([*specials, *words])}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="<|endoftext|>")
    fast.chat_template = (
        "{% for m in messages %}<|im_start|> {{ m['role'] }} {{ m['content'] }} <|im_end|> {% endfor %}"
        "{% if add_generation_prompt %}<|im_start|> assistant {% endif %}"
    )
    fast.save_pretrained(root / "tokenizer")

    cfg = Qwen3Config(
        vocab_size=len(vocab),
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_key_value_heads=1,
        head_dim=16,
        max_position_embeddings=256,
    )
    Qwen3ForCausalLM(cfg).save_pretrained(root / "text_encoder")
    return root
