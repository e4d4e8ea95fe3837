"""Which compute dtype is fast here: ``--policy.dtype=auto``.

bf16 autocast pays only where the hardware multiplies bf16 natively: a CUDA GPU that supports it,
or a CPU with AMX tiles (Intel Sapphire Rapids and later). A CPU without them (AVX2, or AVX-512
without AMX) converts around every product, and there bf16 runs slower than fp32, measured at
25x slower for a 512 x 512 product on an AVX2 AMD EPYC (``benchmarks/RESULTS.md``, "bf16 on a CPU
with AMX"). ``auto`` picks bf16 where it is native and fp32 elsewhere, and says which and why.
"""

from __future__ import annotations

import torch


def native_bf16(device: str) -> tuple[bool, str]:
    """Whether ``device`` multiplies bf16 natively, and the reason in words."""
    kind = torch.device(device).type
    if kind == "cuda":
        ok = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return ok, "the GPU supports bf16" if ok else "the GPU lacks bf16"
    if kind == "cpu":
        ok = bool(torch.cpu._is_amx_tile_supported())
        return ok, "this CPU has AMX" if ok else "this CPU has no AMX (bf16 would run slower than fp32)"
    return False, f"bf16 autocast is not chosen automatically on {kind}"


def resolve_dtype(name: str, device: str | None) -> tuple[str, str]:
    """``(dtype name, reason)``: ``name`` itself unless it is ``auto``, which becomes ``bfloat16``
    where ``device`` multiplies bf16 natively and ``float32`` elsewhere."""
    if name != "auto":
        return name, "set explicitly"
    ok, why = native_bf16(device or "cpu")
    return ("bfloat16" if ok else "float32"), f"dtype=auto: {why}"
