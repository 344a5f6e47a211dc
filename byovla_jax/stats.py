"""Small statistics shared by the benchmark and the analysis notebook."""

from __future__ import annotations

import math


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% by default)."""
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in [0, trials={trials}], got {successes}")
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(a, b) -> dict:
    """Exact two-sided McNemar test for paired binary outcomes ``a[i]``, ``b[i]``.

    Only the discordant pairs carry information: ``a_only`` (a succeeded, b failed) and
    ``b_only``. Under the null both are equally likely, so ``min(a_only, b_only)`` is
    Binomial(n, 1/2) with n = a_only + b_only and the two-sided p-value is
    ``min(1, 2 * P[X <= min])`` (1 when there is no discordant pair).

    Returns {"a_only", "b_only", "n_discordant", "p_value"}.
    """
    a, b = [bool(x) for x in a], [bool(x) for x in b]
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    if not a:
        raise ValueError("no paired outcomes")
    a_only = sum(x and not y for x, y in zip(a, b, strict=True))
    b_only = sum(y and not x for x, y in zip(a, b, strict=True))
    n = a_only + b_only
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n if n else 1.0
    return {
        "a_only": a_only,
        "b_only": b_only,
        "n_discordant": n,
        "p_value": min(1.0, 2 * tail) if n else 1.0,
    }
