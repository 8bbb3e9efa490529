"""Success rates with 95% confidence intervals, as the paper's Table 1 reports them.

The paper gives mean ± half-width; its numbers match the normal-approximation (Wald)
interval: A, task-driven imagination, 96.4% of N = 250 -> 1.96 * sqrt(0.964 * 0.036 / 250)
= 2.3 points, as printed. We use the same interval so the columns compare.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z_95 = 1.959963984540054  # two-sided 95% normal quantile


@dataclass(frozen=True)
class Rate:
    """``successes`` out of ``n``; ``mean`` and ``ci95`` (half-width) in [0, 1]."""

    successes: int
    n: int

    @property
    def mean(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def ci95(self) -> float:
        return wald_halfwidth(self.successes, self.n)

    def percent(self) -> str:
        """``"96.4 ± 2.3"`` (points)."""
        return f"{100 * self.mean:.1f} ± {100 * self.ci95:.1f}" if self.n else "n/a"

    def to_dict(self) -> dict[str, float]:
        return {"successes": self.successes, "n": self.n, "mean": self.mean, "ci95": self.ci95}


def wald_halfwidth(successes: int, n: int, z: float = Z_95) -> float:
    """Half-width of the normal-approximation interval of a binomial proportion."""
    if n <= 0:
        return float("nan")
    p = successes / n
    return z * math.sqrt(p * (1 - p) / n)


def rates_by_type(success: Sequence[bool], types: Sequence[str]) -> dict[str, Rate]:
    """Per type and ``"total"``."""
    out: dict[str, Rate] = {}
    for t in sorted(set(types)):
        s = [bool(x) for x, tt in zip(success, types) if tt == t]
        out[t] = Rate(sum(s), len(s))
    out["total"] = Rate(sum(bool(x) for x in success), len(success))
    return out


def separated(a: Rate, b: Rate) -> bool:
    """True if the intervals of ``a`` and ``b`` do not overlap and ``a`` is below ``b``."""
    return a.mean + a.ci95 < b.mean - b.ci95
