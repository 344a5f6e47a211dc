"""Choosing the sensitivity threshold tau from offline sweep results.

Two rules, both computed per region kind ("object", "background") and over all rows:

- **Third quartile** (the paper): tau = the 0.75 quantile of the Deltas of the probed
  task-irrelevant regions (numpy's default linear interpolation between order
  statistics).
- **Split conformal**: given n Deltas of regions labelled innocuous ("the policy should
  not react here", e.g. regions whose removal does not change success in the simulator),
  take the k-th smallest, k = ceil((n + 1)(1 - alpha)): the ceil((n+1)(1-alpha))/n
  empirical quantile q. For a new innocuous region exchangeable with the calibration
  ones, P(Delta > q) <= alpha. The library flags a region when Delta >= tau, so the
  reported ``tau`` is the next float above q (Delta >= tau  <=>  Delta > q); ties at q,
  common when an insensitive policy gives Delta = 0 exactly, are then not flagged.
  When n < 1/alpha - 1 no order statistic is high enough: tau = inf (never flag) and
  the report says so.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from byovla_jax.sweep.results import read_results


def _finite(deltas: Iterable[float | None]) -> np.ndarray:
    arr = np.asarray([np.nan if d is None else float(d) for d in deltas], dtype=np.float64)
    return arr[np.isfinite(arr)]


def quartile_tau(deltas: Sequence[float | None], q: float = 0.75) -> dict[str, Any]:
    """The paper's rule: the q-quantile (default third quartile) of the finite Deltas.

    Returns:
      {"tau": float | None, "n": int, "q": q}; tau is None when there is no finite Delta.
    """
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1], got {q}")
    x = _finite(deltas)
    return {"tau": float(np.quantile(x, q)) if x.size else None, "n": int(x.size), "q": q}


def conformal_rank(n: int, alpha: float) -> int:
    """k = ceil((n + 1)(1 - alpha)), the rank of the conformal order statistic (1-based)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    # A tiny tolerance keeps exact products such as 10 * 0.9 = 9.000000000000002 at 9.
    return int(math.ceil((n + 1) * (1.0 - alpha) - 1e-9))


def conformal_tau(innocuous_deltas: Sequence[float | None], alpha: float) -> dict[str, Any]:
    """Split-conformal threshold from Deltas of regions labelled innocuous.

    Returns:
      {"tau", "quantile", "k", "n", "alpha", "calibration_flag_rate", "note"}: quantile is
      the k-th smallest Delta (inf when k > n), tau the next float above it (flag when
      Delta >= tau), calibration_flag_rate the share of calibration Deltas >= tau.
    """
    x = np.sort(_finite(innocuous_deltas))
    n = int(x.size)
    k = conformal_rank(n, alpha)
    note = ""
    if n == 0:
        quantile = math.inf
        note = "no innocuous Deltas: never flag"
    elif k > n:
        quantile = math.inf
        note = (
            f"n = {n} innocuous Deltas is too few for alpha = {alpha} "
            f"(need n >= {math.ceil(1 / alpha) - 1}): never flag"
        )
    else:
        quantile = float(x[k - 1])
    tau = float(np.nextafter(quantile, math.inf)) if math.isfinite(quantile) else math.inf
    rate = float(np.mean(x >= tau)) if n else None
    return {
        "tau": tau,
        "quantile": quantile,
        "k": k,
        "n": n,
        "alpha": alpha,
        "calibration_flag_rate": rate,
        "note": note,
    }


def _group(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    groups: dict[str, list[dict[str, Any]]] = {"all": list(rows)}
    for r in rows:
        groups.setdefault(str(r["kind"]), []).append(r)
    return groups


def calibrate(
    rows: Sequence[dict[str, Any]],
    *,
    alpha: float = 0.1,
    q: float = 0.75,
    innocuous: set[tuple] | None = None,
    label_key=None,
) -> dict[str, Any]:
    """Both thresholds, per region kind and overall, with their sample sizes.

    Args:
      rows: sweep result rows (see ``results.py``), already filtered to one policy.
      alpha: conformal miscoverage level.
      q: the quantile of the paper's rule.
      innocuous: keys (as produced by ``label_key(row)``) of rows labelled innocuous; when
        None, rows carrying ``"innocuous": true`` are used. With no labels at all the
        conformal section is absent and says why.
      label_key: row -> key for ``innocuous`` (default (dataset, episode, step, region)).

    Returns:
      {"quartile": {kind: {...}}, "conformal": {kind: {...}} | None, "conformal_note": str}
    """
    if label_key is None:

        def label_key(r):
            return (str(r["dataset"]), int(r["episode"]), int(r["step"]), str(r["region"]))

    out: dict[str, Any] = {"quartile": {}, "conformal": None, "conformal_note": ""}
    for kind, group in _group(rows).items():
        out["quartile"][kind] = quartile_tau([r["delta"] for r in group], q)
    if innocuous is None:
        labelled = [r for r in rows if r.get("innocuous") is True]
        has_labels = any("innocuous" in r for r in rows)
    else:
        labelled = [r for r in rows if label_key(r) in innocuous]
        has_labels = True
    if not has_labels:
        out["conformal_note"] = "no innocuous labels given: conformal threshold not computed"
        return out
    out["conformal"] = {
        kind: conformal_tau([r["delta"] for r in group], alpha)
        for kind, group in _group(labelled).items()
    }
    return out


def load_labels(path: str) -> set[tuple]:
    """Innocuous-region labels from JSON Lines or a JSON list of objects.

    Each entry names a region: ``episode``, ``step``, ``region`` and optionally
    ``dataset``; ``innocuous`` (default true) says whether it counts. Entries without a
    dataset match that (episode, step, region) in any dataset.
    """
    with open(path, encoding="utf-8") as f:
        text = f.read()
    stripped = text.lstrip()
    if stripped.startswith("["):
        entries = json.loads(text)
    else:
        entries = [json.loads(line) for line in text.splitlines() if line.strip()]
    keys: set[tuple] = set()
    for i, e in enumerate(entries):
        try:
            base = (int(e["episode"]), int(e["step"]), str(e["region"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(
                f"{path}: label {i} needs episode, step and region, got {e!r}"
            ) from err
        if e.get("innocuous", True):
            keys.add(((str(e["dataset"]),) if "dataset" in e else ("*",)) + base)
    return keys


def select_rows(
    rows: Sequence[dict[str, Any]], policy: str | None, config_hash: str | None
) -> list[dict[str, Any]]:
    """Rows of one (policy, config_hash); raises ValueError when the choice is ambiguous."""
    if policy:
        rows = [r for r in rows if r["policy"] == policy]
    if config_hash:
        rows = [r for r in rows if r["config_hash"] == config_hash]
    combos = sorted({(r["policy"], r["config_hash"]) for r in rows})
    if not rows:
        raise ValueError(f"no result rows for policy={policy!r}, config_hash={config_hash!r}")
    if len(combos) > 1:
        raise ValueError(
            "results mix several (policy, config_hash) pairs; choose one with --policy / "
            f"--config_hash: {combos}"
        )
    return list(rows)


def run_calibration(
    results_path: str,
    out_path: str | None = None,
    *,
    alpha: float = 0.1,
    q: float = 0.75,
    labels_path: str | None = None,
    policy: str | None = None,
    config_hash: str | None = None,
) -> dict[str, Any]:
    """Reads sweep results, computes both thresholds, writes them as JSON (when asked).

    ``results_path``: a results file, a folder or a glob (the per-process files of a
    multi-host sweep: ``results.read_results``).

    Infinite thresholds (never flag) are written as null; ``note`` says why.
    """
    files, rows = read_results(results_path)
    rows = select_rows(rows, policy, config_hash)
    innocuous = None
    label_key = None
    if labels_path:
        innocuous = load_labels(labels_path)

        def label_key(r):
            base = (int(r["episode"]), int(r["step"]), str(r["region"]))
            exact = (str(r["dataset"]),) + base
            return exact if exact in innocuous else ("*",) + base

    report = calibrate(rows, alpha=alpha, q=q, innocuous=innocuous, label_key=label_key)
    report.update(
        {
            "results": os.fspath(results_path),
            "results_files": files,
            "labels": os.fspath(labels_path) if labels_path else None,
            "policy": rows[0]["policy"],
            "config_hash": rows[0]["config_hash"],
            "num_rows": len(rows),
        }
    )
    if out_path:
        os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
        with open(out_path, "w", encoding="utf-8") as f:
            json.dump(_finite_json(report), f, indent=2)
    return report


def _finite_json(x):
    """Strict JSON: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_json(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
