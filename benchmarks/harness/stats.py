"""Intervals and pooled success rates, and how the tables write them."""

from __future__ import annotations

import math
import statistics
from collections import Counter

# Two-sided 95% quantiles of Student's t by degrees of freedom.
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95% t-interval over seeds."""
    m = statistics.fmean(values)
    if len(values) < 2:
        return m, float("nan")
    return m, T_975.get(len(values) - 1, 1.96) * statistics.stdev(values) / math.sqrt(len(values))


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a success rate ``successes / n``."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def percent(success: float, lo: float, hi: float) -> str:
    """A success rate and its interval as the tables write them: ``55% (34-74)``."""
    return f"{100 * success:.0f}% ({100 * lo:.0f}-{100 * hi:.0f})"


def pct(row: dict) -> str:
    """A result row's success and interval as the tables write them."""
    return percent(row["success"], *row["ci95"])


def pooled(rows: list[dict]) -> dict:
    """Success pooled over tasks, every task weighing the same: a task's runs (seeds) are averaged,
    each counting ``1 / runs`` of its episodes, so a model with more seeds on one task does not tilt
    the pool towards it (the seed spread is not in the interval). ``episodes``: those evaluated."""
    runs = Counter(r["task"] for r in rows)
    n = sum(r["episodes"] / runs[r["task"]] for r in rows)
    k = sum(r["success"] * r["episodes"] / runs[r["task"]] for r in rows)
    lo, hi = wilson_interval(k, round(n))
    return {"success": k / n, "episodes": sum(r["episodes"] for r in rows), "ci95": [lo, hi]}


def bootstrap_difference(
    a: dict[str, list[list[float]]],
    b: dict[str, list[list[float]]],
    resamples: int = 10_000,
    seed: int = 0,
) -> dict:
    """Success of ``a`` minus ``b``, pooled over the tasks both have (each task weighs the same), with
    a 95% percentile interval from a two-level bootstrap: in every resample each model's training
    runs of a task are drawn with replacement, then each drawn run's episodes with replacement.
    ``a[task]``: one list of per-episode successes (0 or 1) per training run. The interval thus holds
    the spread between training seeds as well as between episodes, which a Wilson interval of one
    pooled rate does not. Returns ``{"difference", "ci95", "tasks", "runs", "episodes"}``."""
    import numpy as np

    tasks = sorted(set(a) & set(b))
    if not tasks:
        raise ValueError("No task has runs of both models.")
    rng = np.random.default_rng(seed)

    def rate(runs: list[list[float]]) -> float:
        return statistics.fmean(statistics.fmean(r) for r in runs)

    def draw(runs: list[list[float]]) -> np.ndarray:
        """``resamples`` bootstrap success rates of one model on one task."""
        if len({len(r) for r in runs}) != 1:
            raise ValueError(f"Every run of a task needs the same episodes, got {[len(r) for r in runs]}.")
        m = np.asarray(runs, dtype=float)  # runs x episodes
        n_runs, n_eps = m.shape
        out = np.zeros(resamples)
        for _ in range(n_runs):  # each slot: a run drawn, then its episodes drawn
            run = rng.integers(0, n_runs, size=resamples)
            episodes = rng.integers(0, n_eps, size=(resamples, n_eps))
            out += m[run[:, None], episodes].mean(axis=1)
        return out / n_runs

    diffs = np.mean([draw(a[t]) - draw(b[t]) for t in tasks], axis=0)
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    point = statistics.fmean(rate(a[t]) - rate(b[t]) for t in tasks)
    return {
        "difference": point,
        "ci95": [float(lo), float(hi)],
        "tasks": tasks,
        "runs": [sum(len(a[t]) for t in tasks), sum(len(b[t]) for t in tasks)],
        "episodes": [sum(len(r) for t in tasks for r in a[t]), sum(len(r) for t in tasks for r in b[t])],
    }


def paired_difference(a: list[bool], b: list[bool], resamples: int = 10_000, seed: int = 0) -> tuple:
    """Mean of ``a`` minus mean of ``b`` over the same episodes (seeds), in points, with a 95%
    percentile interval from a bootstrap that draws the episodes jointly for both (where
    ``bootstrap_difference`` draws two models' runs and episodes apart)."""
    import numpy as np

    x = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    draws = x[np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(draws, [2.5, 97.5])
    return round(100 * x.mean()), round(100 * lo), round(100 * hi)


def verdict(difference: dict) -> str:
    """What a difference's interval supports: ``ahead``, ``behind`` or ``no detectable difference``."""
    lo, hi = difference["ci95"]
    return "ahead" if lo > 0 else "behind" if hi < 0 else "no detectable difference"
