"""The selectors of Algorithm 1: which task-irrelevant regions ``Byovla`` edits on a probe frame.

    SELECTORS       the registry of selectors by name ("probe", "all", "gradcam")
    probe_selector  "probe" (BYOVLA): the visual sensitivity probe, Delta >= tau
    all_selector    "all" (BYOVLA\\Sens): every task-irrelevant region, no probe
    not_edited      the decision "leave this region as it is"
    make_selector   the selector a ``PartSpec`` names, with its options bound

A selector is called as ``selector(key, policy, image, regions, instruction, config)`` with
the ``ByovlaConfig`` of the wrapper and returns one ``RegionResult`` per region (``Selector``).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING

import jax
import numpy as np

from byovla_jax.policies.base import Policy
from byovla_jax.probe import run_probe
from byovla_jax.registry import Registry
from byovla_jax.settings import PartSpec
from byovla_jax.types import Region, RegionResult

if TYPE_CHECKING:
    from byovla_jax.byovla import ByovlaConfig


Selector = Callable[
    [jax.Array, Policy, np.ndarray, list[Region], str, "ByovlaConfig"], list[RegionResult]
]
SELECTORS: Registry[list[RegionResult]] = Registry(
    "selector",
    {
        "probe": "byovla_jax.selectors:probe_selector",
        "all": "byovla_jax.selectors:all_selector",
        "gradcam": "byovla_jax.gradcam.selector:gradcam_selector",
    },
)


def not_edited(region: Region, tau: float, why: str, extra: dict | None = None) -> RegionResult:
    """The decision "leave this region as it is" (not probed or no usable Delta)."""
    return RegionResult(region.name, region.kind, None, tau, False, False, why, dict(extra or {}))


def probe_selector(
    key, policy, image, regions, instruction, config: ByovlaConfig
) -> list[RegionResult]:
    """BYOVLA: edit the regions whose Delta (Eq. 1, one batched probe) reaches tau."""
    return probe_decisions(
        regions, run_probe(policy, key, image, regions, instruction, config.probe), config
    )


def probe_decisions(regions, result, config: ByovlaConfig) -> list[RegionResult]:
    """The probe selector's decision per region from a probe's ``ProbeResult``: edit where
    Delta >= tau; a non-finite Delta leaves the region as it is."""
    out = []
    for region, delta in zip(regions, result.deltas.tolist(), strict=True):
        tau = config.tau(region.kind)
        extra = {"batch_rows": result.batch_rows, "jitted": result.jitted}
        if not np.isfinite(delta):
            why = "the policy returned non-finite actions during the probe; not edited"
            out.append(not_edited(region, tau, why, extra))
            continue
        sensitive = delta >= tau
        why = f"Delta {delta:.3g} {'>=' if sensitive else '<'} tau {tau:g}"
        out.append(RegionResult(region.name, region.kind, delta, tau, sensitive, False, why, extra))
    return out


def all_selector(
    key, policy, image, regions, instruction, config: ByovlaConfig
) -> list[RegionResult]:
    """BYOVLA\\Sens: edit every task-irrelevant region, no probe."""
    del key, policy, image, instruction
    why = "selector 'all' edits every task-irrelevant region"
    return [
        RegionResult(r.name, r.kind, None, config.tau(r.kind), True, False, why) for r in regions
    ]


def make_selector(spec: PartSpec) -> Selector:
    """The selector ``spec`` names, with its options bound (an unknown option fails here,
    not inside the robot's fallback at the first probe). A selector that takes
    ``**options`` checks them with its ``check_options(**options)`` attribute, if any."""
    selector = SELECTORS.get(spec.name)
    if not spec.options:
        return selector
    try:
        inspect.signature(selector).bind_partial(**spec.kwargs)
        getattr(selector, "check_options", dict)(**spec.kwargs)
    except TypeError as e:
        raise ValueError(
            f"selector {spec.name!r} does not take the options {spec.kwargs}: {e}"
        ) from e
    return functools.partial(selector, **spec.kwargs)
