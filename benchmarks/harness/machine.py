"""What a measurement ran on: the CPU model, the instructions that decide its speed, and its speed.

Wall-clock budgets are comparable only on one kind of machine: on a CPU without AMX, bf16 matrix
products run tens of times slower than fp32 where AMX makes them several times faster. Nor is one
CPU model string one speed: two leases of "AMD EPYC" (AVX2, 2 cores) ran the same trainings at
updates a second 1.8-2.2x apart. Every run of a wall-clock benchmark records the kind and a
measured speed (``fp32_gflops``: a cache-resident fp32 matrix product on the calling thread, the
median of several timings), and a table refuses to mix kinds or speeds (``same_machine``)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import torch

SPEED_TOLERANCE = 1.5  # runs whose hosts' fp32_gflops differ by more are not one table's


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(
                (ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), platform.processor()
            )
    except OSError:
        return platform.processor() or "unknown"


def fp32_gflops(n: int = 256, repeats: int = 7, min_s: float = 0.05) -> float:
    """This thread's fp32 matrix-product rate (GFLOP/s): ``n`` x ``n`` products (cache-resident,
    so a neighbour's memory traffic moves it little), the median of ``repeats`` timings of at
    least ``min_s`` each, on one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        a, b = torch.randn(n, n), torch.randn(n, n)
        a @ b
        rates = []
        for _ in range(repeats):
            count, t = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - t) < min_s:
                a @ b
                count += 1
            rates.append(2 * n**3 * count / elapsed / 1e9)
    finally:
        torch.set_num_threads(threads)
    return round(statistics.median(rates), 1)


def machine() -> dict:
    """``{"cpu", "capability", "amx", "avx512_bf16", "cores", "fp32_gflops"}`` of this machine."""
    return {
        "cpu": cpu_model(),
        "capability": torch.backends.cpu.get_cpu_capability(),
        "amx": bool(torch.cpu._is_amx_tile_supported()),
        "avx512_bf16": bool(torch.cpu._is_avx512_bf16_supported()),
        "cores": os.cpu_count(),
        "fp32_gflops": fp32_gflops(),
    }


def cpu_jiffies() -> dict[str, int]:
    """The kernel's time counters (``/proc/stat``: user, system, idle, steal, ... in clock ticks) of
    the one core this process is pinned to, or of all cores; ``{}`` where there is no ``/proc/stat``."""
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    name = f"cpu{next(iter(cores))}" if len(cores) == 1 else "cpu"
    fields = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    try:
        with open("/proc/stat") as f:
            line = next(ln for ln in f if ln.split()[0] == name)
    except (OSError, StopIteration):
        return {}
    return dict(zip(fields, map(int, line.split()[1:9]), strict=False))


def steal_share(before: dict[str, int], after: dict[str, int]) -> float | None:
    """The share of the core's time between two ``cpu_jiffies`` that the hypervisor gave another
    guest (``steal``): a virtual machine's slowdown that no benchmark inside it sees as its own."""
    if not before or not after:
        return None
    total = sum(after.values()) - sum(before.values())
    return round((after["steal"] - before["steal"]) / total, 4) if total > 0 else None


def kind(m: dict) -> tuple:
    """The part of ``machine()`` that must match for two wall-clock runs to be compared."""
    return m["cpu"], m["capability"], m["amx"], m["cores"]


def recorded_speeds(runs: list[dict]) -> list[float]:
    """The ``fp32_gflops`` of those ``runs`` whose machine recorded it."""
    return [r["machine"]["fp32_gflops"] for r in runs if "fp32_gflops" in r.get("machine", {})]


def same_machine(runs: list[dict], here: dict, where: str) -> None:
    """Refuses (``SystemExit``) to add runs made here to ``runs`` made on another kind of machine, or
    on one whose measured speed differs by more than ``SPEED_TOLERANCE`` from the median of those
    runs that recorded it (runs made before the speed was recorded are not checked)."""
    other = {kind(r["machine"]) for r in runs if "machine" in r} - {kind(here)}
    if other:
        raise SystemExit(
            f"{where} holds runs made on another kind of machine ({sorted(other)}; here: {kind(here)}). "
            "A wall-clock table is comparable only on one kind: continue it on such a machine, or start "
            "another --output here."
        )
    speeds = recorded_speeds(runs)
    if speeds and here.get("fp32_gflops"):
        ratio = here["fp32_gflops"] / statistics.median(speeds)
        if not 1 / SPEED_TOLERANCE <= ratio <= SPEED_TOLERANCE:
            raise SystemExit(
                f"{where} holds runs made on a host {1 / ratio:.1f}x as fast as this one (fp32 "
                f"{statistics.median(speeds):.0f} GFLOP/s there, {here['fp32_gflops']:.0f} here, one "
                "thread): the same minutes would be a different training. Continue it on a host of its "
                "speed, or start another --output here."
            )
