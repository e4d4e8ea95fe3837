"""PatchWAM's frozen text encoders: one instruction to ``(n, width)`` features.

- :class:`Qwen3TextEncoder`: Qwen3 through transformers as FLUX.2 [klein] does it (chat template,
  hidden states of layers 9, 18, 27 concatenated: 3 x 2560 = 7680 for Qwen3-4B).
- :class:`HashedWordTextEncoder`: a fixed random embedding per word, derived from the word itself;
  no download, no parameters, and different instructions get different features.
- :class:`WordLlamaTextEncoder`: WordLlama's pretrained token embeddings (Llama-2's 32,000
  sub-word tokens, 256 wide, trained for sentence similarity), which ship inside the ``wordllama``
  package on PyPI: a pretrained text model at laptop scale with nothing to download from the Hub.

Both are frozen: the policy keeps them out of its state dict and its optimizer, and they are
rebuilt from their own sources when a checkpoint loads.
"""

from __future__ import annotations

import logging
import re
import zlib
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import Tensor, nn

from .loading import load_or_explain


class HashedWordTextEncoder(nn.Module):
    """One fixed Gaussian vector per word, seeded by the word's CRC32: no weights to download.

    Word order reaches the backbone through the text tokens' rotary index, so "open the drawer" and
    "drawer the open" differ; distinct words give nearly orthogonal features.
    """

    def __init__(self, width: int, max_tokens: int, seed: int = 0):
        super().__init__()
        self.width, self.max_tokens, self.seed = width, max_tokens, seed

    def tokens(self, text: str) -> list[str]:
        """Every word of ``text``, uncut (the encoder keeps the first ``max_tokens``)."""
        return re.findall(r"\w+|[^\w\s]", text.lower())

    def forward(self, text: str) -> Tensor:
        rows = []
        for word in self.tokens(text)[: self.max_tokens]:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + zlib.crc32(word.encode()))
            rows.append(torch.randn(self.width, generator=g))
        return torch.stack(rows) if rows else torch.zeros(0, self.width)


class WordLlamaTextEncoder(nn.Module):
    """WordLlama's token embeddings (``l2_supercat``, 256 wide), one row per sub-word token.

    The weights are the ones inside the ``wordllama`` wheel (``pip install
    'lerobot_policy_patchwam[text]'``); nothing is downloaded. WordLlama trains its embedding as
    nested (Matryoshka) widths, so ``width`` 64 or 128 keeps the first columns, as
    ``WordLlama.load(trunc_dim=...)`` does. Unlike the hashed words, related words and sub-words
    ("drawer"/"drawers", "open"/"close") get related features.
    """

    def __init__(self, width: int, max_tokens: int):
        super().__init__()
        from ..presets import WORDLLAMA_WIDTHS

        if width not in WORDLLAMA_WIDTHS:
            raise ValueError(
                f"The wordllama text encoder is 256 wide and can be cut to {list(WORDLLAMA_WIDTHS)}, "
                f"not {width}: set `--policy.text_width` to one of those."
            )
        import importlib.util

        spec = importlib.util.find_spec("wordllama")
        if spec is None:
            raise ImportError(
                "`--policy.text_encoder=wordllama` needs the wordllama package: "
                "pip install 'lerobot_policy_patchwam[text]'."
            )
        from safetensors.torch import load_file
        from tokenizers import Tokenizer

        # The files inside the wheel, read directly: WordLlama.load (0.4) looks for the tokenizer in
        # `tokenizer/` while the wheel ships it in `tokenizers/`, and so downloads it from the Hub.
        root = Path(spec.submodule_search_locations[0])
        self.tokenizer = Tokenizer.from_file(str(root / "tokenizers" / "l2_supercat_tokenizer_config.json"))
        table = load_file(root / "weights" / "l2_supercat_256.safetensors")["embedding.weight"]
        self.register_buffer("table", table[:, :width].float(), persistent=False)
        self.width, self.max_tokens = width, max_tokens

    def tokens(self, text: str) -> list[int]:
        """The sub-word token ids of ``text``, uncut (the encoder keeps the first ``max_tokens``)."""
        return self.tokenizer.encode(text, add_special_tokens=False).ids

    def forward(self, text: str) -> Tensor:
        ids = self.tokens(text)[: self.max_tokens]
        return self.table[torch.tensor(ids, dtype=torch.long)]


class Qwen3TextEncoder(nn.Module):
    """Qwen3 features as FLUX.2 [klein] computes them, for one instruction without padding.

    The instruction is wrapped in the chat template (generation prompt on, thinking off),
    truncated to ``max_tokens``, and the hidden states of ``layers`` are concatenated per token.
    """

    def __init__(self, model: nn.Module, tokenizer, layers: Sequence[int], max_tokens: int):
        super().__init__()
        num_layers = model.config.num_hidden_layers
        if not layers or max(layers) > num_layers or min(layers) < 0:
            raise ValueError(
                f"Text layers {list(layers)} must lie in [0, {num_layers}] for this Qwen3 model."
            )
        self.model = model.requires_grad_(False).eval()
        self.tokenizer = tokenizer
        self.layers = tuple(layers)
        self.max_tokens = max_tokens
        self.width = len(self.layers) * model.config.hidden_size

    @classmethod
    def from_pretrained(
        cls, path: str, model_subfolder: str, tokenizer_subfolder: str, layers, max_tokens: int, dtype
    ) -> Qwen3TextEncoder:
        from transformers import AutoModelForCausalLM, AutoTokenizer

        def load():
            tokenizer = AutoTokenizer.from_pretrained(path, subfolder=tokenizer_subfolder or "")
            model = AutoModelForCausalLM.from_pretrained(path, subfolder=model_subfolder or "", dtype=dtype)
            return tokenizer, model

        tokenizer, model = load_or_explain(
            load,
            "the Qwen3 text encoder",
            path,
            "--policy.text_encoder_path",
            f"{model_subfolder}, {tokenizer_subfolder}",
        )
        return cls(model, tokenizer, layers, max_tokens)

    def _prompt(self, text: str) -> str:
        return self.tokenizer.apply_chat_template(
            [{"role": "user", "content": text}],
            tokenize=False,
            add_generation_prompt=True,
            enable_thinking=False,
        )

    def tokens(self, text: str) -> list[int]:
        """The token ids of ``text`` in its chat template, uncut (the encoder keeps the first ``max_tokens``)."""
        return self.tokenizer(self._prompt(text))["input_ids"]

    @torch.no_grad()
    def forward(self, text: str) -> Tensor:
        prompt = self._prompt(text)
        ids = self.tokenizer(prompt, return_tensors="pt", truncation=True, max_length=self.max_tokens)
        ids = {k: v.to(self.model.device) for k, v in ids.items()}
        out = self.model(**ids, output_hidden_states=True, use_cache=False)
        feats = torch.cat([out.hidden_states[k][0] for k in self.layers], dim=-1)
        return feats.float()


MAX_TEXT_TOKENS_FLAG = "--policy.max_text_tokens"


def _shown(text: str, limit: int = 60) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "...")


class TextFeatureCache:
    """Encodes each distinct instruction once and pads a batch of them to ``max_tokens``.

    An instruction longer than the ``max_tokens`` text slots is cut: the first time it is seen a
    warning names the limit and the flag that raises it.
    """

    def __init__(self, encoder: nn.Module, max_tokens: int):
        self.encoder, self.max_tokens = encoder, max_tokens
        self._cache: dict[str, Tensor] = {}
        self._checked: set[str] = set()

    def check_instructions(self, texts: Sequence[str]) -> None:
        """Before training: refuse instructions two of which become the same once cut (the policy
        could not tell their tasks apart), and warn about each one that is cut."""
        seen: dict[tuple, str] = {}
        for text in texts:
            kept = tuple(self.encoder.tokens(text)[: self.max_tokens])
            if kept in seen and seen[kept] != text:
                raise ValueError(
                    f"The instructions {_shown(seen[kept])} and {_shown(text)} are the same in their first "
                    f"{self.max_tokens} tokens, all the policy keeps (`{MAX_TEXT_TOKENS_FLAG}`): it could not "
                    f"tell their tasks apart. Train with a larger `{MAX_TEXT_TOKENS_FLAG}`, or give the tasks "
                    "instructions that differ earlier."
                )
            seen[kept] = text
        for text in texts:
            self._check_length(text)

    def _check_length(self, text: str) -> None:
        if text not in self._checked:
            self._checked.add(text)
            n = len(self.encoder.tokens(text))
            if n > self.max_tokens:
                logging.warning(
                    "The instruction %s has %d tokens, but the policy keeps the first %d (`%s`): the rest "
                    "is ignored, so instructions that differ only after that are told apart by nothing. "
                    "Shorten it, or train with a larger `%s`.",
                    _shown(text),
                    n,
                    self.max_tokens,
                    MAX_TEXT_TOKENS_FLAG,
                    MAX_TEXT_TOKENS_FLAG,
                )

    def _encode(self, text: str) -> Tensor:
        if text not in self._cache:
            self._check_length(text)
            self._cache[text] = self.encoder(text)[: self.max_tokens].detach().cpu()
        return self._cache[text]

    def __call__(self, texts: Sequence[str], device) -> tuple[Tensor, Tensor]:
        """Returns features (B, max_tokens, width), zero past each length, and lengths (B,)."""
        feats = [self._encode(text) for text in texts]
        lengths = torch.tensor([f.shape[0] for f in feats], device=device)
        out = torch.zeros(len(feats), self.max_tokens, self.encoder.width, device=device)
        for i, f in enumerate(feats):
            out[i, : f.shape[0]] = f.to(device)
        return out, lengths


def build_text_encoder(config) -> nn.Module:
    """The frozen text encoder a PatchWAM config names."""
    if config.text_encoder == "hashed":
        return HashedWordTextEncoder(config.text_width, config.max_text_tokens)
    if config.text_encoder == "wordllama":
        return WordLlamaTextEncoder(config.text_width, config.max_text_tokens)
    return Qwen3TextEncoder.from_pretrained(
        config.text_encoder_path,
        config.text_encoder_subfolder,
        config.tokenizer_subfolder,
        config.text_layers,
        config.max_text_tokens,
        config.compute_dtype,
    )
