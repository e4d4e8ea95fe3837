"""What a measurement ran on: the CPU model and the instructions that decide its speed.

Wall-clock budgets are comparable only on one kind of machine: on a CPU without AMX, bf16 matrix
products run tens of times slower than fp32 where AMX makes them several times faster. Every run of
a wall-clock benchmark records this, and a table refuses to mix kinds (``same_machine``)."""

from __future__ import annotations

import os
import platform

import torch


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(
                (ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), platform.processor()
            )
    except OSError:
        return platform.processor() or "unknown"


def machine() -> dict:
    """``{"cpu", "capability", "amx", "avx512_bf16", "cores"}`` of this machine."""
    return {
        "cpu": cpu_model(),
        "capability": torch.backends.cpu.get_cpu_capability(),
        "amx": bool(torch.cpu._is_amx_tile_supported()),
        "avx512_bf16": bool(torch.cpu._is_avx512_bf16_supported()),
        "cores": os.cpu_count(),
    }


def kind(m: dict) -> tuple:
    """The part of ``machine()`` that must match for two wall-clock runs to be compared."""
    return m["cpu"], m["capability"], m["amx"], m["cores"]


def same_machine(runs: list[dict], here: dict, where: str) -> None:
    """Refuses (``SystemExit``) to add runs made here to ``runs`` made on another kind of machine."""
    other = {kind(r["machine"]) for r in runs if "machine" in r} - {kind(here)}
    if other:
        raise SystemExit(
            f"{where} holds runs made on another kind of machine ({sorted(other)}; here: {kind(here)}). "
            "A wall-clock table is comparable only on one kind: continue it on such a machine, or start "
            "another --output here."
        )
