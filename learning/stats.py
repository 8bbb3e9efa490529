"""Success rates with 95% confidence intervals, as the paper's Table 1 reports them.

The paper gives mean ± half-width; its numbers match the normal-approximation (Wald)
interval: A, task-driven imagination, 96.4% of N = 250 -> 1.96 * sqrt(0.964 * 0.036 / 250)
= 2.3 points, as printed. We use the same interval so the columns compare.

Every imagination method starts from the same infeasible tool on the same instances, so two
methods are also compared pair by pair (``paired_difference``): the difference of their rates
with the normal-approximation interval of a paired difference (Agresti, "Categorical Data
Analysis", 3rd ed., §11.1) and McNemar's exact test on the instances where they disagree.
Two overlapping intervals of the rates do not mean the difference is unclear.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from scipy.stats import binomtest

from learning.errors import LearningError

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
    if len(success) != len(types):
        raise LearningError(f"{len(success)} outcomes for {len(types)} types")
    out: dict[str, Rate] = {}
    for t in sorted(set(types)):
        s = [bool(x) for x, tt in zip(success, types) if tt == t]
        out[t] = Rate(sum(s), len(s))
    out["total"] = Rate(sum(bool(x) for x in success), len(success))
    return out


@dataclass(frozen=True)
class PairedDifference:
    """Rate of ``a`` minus rate of ``b`` on the same ``n`` instances: ``a_only`` instances where
    only ``a`` succeeded, ``b_only`` where only ``b`` did."""

    a_only: int
    b_only: int
    n: int

    @property
    def mean(self) -> float:
        return (self.a_only - self.b_only) / self.n if self.n else float("nan")

    @property
    def ci95(self) -> float:
        """Half-width: z · sqrt(a_only + b_only - (a_only - b_only)² / n) / n."""
        if not self.n:
            return float("nan")
        d = self.a_only - self.b_only
        return Z_95 * math.sqrt(max(self.a_only + self.b_only - d * d / self.n, 0.0)) / self.n

    @property
    def p_value(self) -> float:
        """McNemar's exact two-sided test: the discordant instances split as a fair coin would."""
        k = self.a_only + self.b_only
        return binomtest(self.a_only, k, 0.5).pvalue if k else 1.0

    def percent(self) -> str:
        """``"+2.5 ± 1.8"`` (points)."""
        return f"{100 * self.mean:+.1f} ± {100 * self.ci95:.1f}" if self.n else "n/a"

    def to_dict(self) -> dict[str, float]:
        return {"a_only": self.a_only, "b_only": self.b_only, "n": self.n, "mean": self.mean, "ci95": self.ci95,
                "p_value": self.p_value}


def paired_difference(a: Sequence[bool], b: Sequence[bool]) -> PairedDifference:
    """``a``'s successes against ``b``'s on the same instances, in the same order."""
    if len(a) != len(b):
        raise LearningError(f"paired outcomes must cover the same instances, got {len(a)} and {len(b)}")
    return PairedDifference(sum(bool(x) and not y for x, y in zip(a, b)),
                            sum(bool(y) and not x for x, y in zip(a, b)), len(a))


def paired_by_type(a: Sequence[bool], b: Sequence[bool], types: Sequence[str]) -> dict[str, PairedDifference]:
    """``paired_difference`` per type and ``"total"``."""
    if not len(a) == len(b) == len(types):
        raise LearningError(f"paired outcomes {len(a)} and {len(b)} for {len(types)} types")
    out = {t: paired_difference([x for x, tt in zip(a, types) if tt == t], [y for y, tt in zip(b, types) if tt == t])
           for t in sorted(set(types))}
    out["total"] = paired_difference(a, b)
    return out
