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
