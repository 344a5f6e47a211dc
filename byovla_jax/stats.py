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


def _average_ranks(x) -> list[float]:
    """1-based ranks of ``x``, ties sharing the mean of their ranks."""
    order = sorted(range(len(x)), key=lambda i: x[i])
    ranks = [0.0] * len(x)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and x[order[j + 1]] == x[order[i]]:
            j += 1
        for k in range(i, j + 1):
            ranks[order[k]] = (i + j) / 2 + 1
        i = j + 1
    return ranks


def spearman(x, y) -> float | None:
    """Spearman's rank correlation (Pearson's r of the average ranks); None when undefined
    (fewer than two pairs, or one side constant)."""
    if len(x) != len(y):
        raise ValueError(f"x and y differ in length: {len(x)} != {len(y)}")
    if len(x) < 2:
        return None
    rx, ry = _average_ranks(list(x)), _average_ranks(list(y))
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry, strict=True))
    sxx = sum((a - mx) ** 2 for a in rx)
    syy = sum((b - my) ** 2 for b in ry)
    if sxx == 0 or syy == 0:
        return None
    return sxy / math.sqrt(sxx * syy)


def selection_scores(selected, truth) -> dict:
    """Precision, recall and agreement of boolean ``selected`` against boolean ``truth``.

    Returns {"tp", "fp", "fn", "tn", "precision", "recall", "agreement"}; precision
    (recall) is None when nothing was selected (nothing is true).
    """
    if len(selected) != len(truth):
        raise ValueError(f"selected and truth differ in length: {len(selected)} != {len(truth)}")
    pairs = [(bool(s), bool(t)) for s, t in zip(selected, truth, strict=True)]
    tp = sum(s and t for s, t in pairs)
    fp = sum(s and not t for s, t in pairs)
    fn = sum(t and not s for s, t in pairs)
    tn = len(pairs) - tp - fp - fn
    return {
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "precision": tp / (tp + fp) if tp + fp else None,
        "recall": tp / (tp + fn) if tp + fn else None,
        "agreement": (tp + tn) / len(pairs) if pairs else None,
    }
