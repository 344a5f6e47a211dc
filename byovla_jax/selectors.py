"""The selectors of Algorithm 1: which task-irrelevant regions are edited on a probe frame.

    SELECTORS       the registry of selectors by name ("probe", "all", "gradcam")
    probe_selector  "probe" (BYOVLA): the visual sensitivity probe, Delta >= tau; it
                    batches many episodes' frames (``ProbeSelector.select_batch``)
    probe_select    the probe selector for many frames (one batched probe call, and at most
                    one more for the group rule)
    all_selector    "all" (BYOVLA\\Sens): every task-irrelevant region, no probe
    objects_all_selector  "objects_all": every object; the backgrounds left to the probe
    not_edited      the decision "leave this region as it is"
    make_selector   the ``Selector`` a ``PartSpec`` names, with its options bound

A selector is a ``selection.Selector``: called as ``selector(key, policy, image, regions,
instruction, config)`` with the episode's ``ByovlaConfig``, it returns one ``RegionResult``
per region; it declares whether frames of many episodes share one call (``batch_key``,
``select_batch``). A registered plain function of that signature is a selector too
(``selection.FunctionSelector``).

The group rule (``ProbeConfig(group=True)``). The probe then also measures each region kind
with two or more regions perturbed together (``ProbeResult.group_deltas``). When a kind's
group Delta reaches its tau and none of its members' Deltas does, the effect is cumulative
and has no single culprit, so BYOVLA edits members until the rest no longer matters:

  1. the kind's members ordered by descending Delta (non-finite Deltas last);
  2. for k = 1 .. n - 1, the rest after the top k: one region, the union of the others' masks;
  3. every rest of every such kind probed in ONE more batched call (``run_probe_batch``, no
     group rows) with the frame's probe key, so its row 0 is the first call's original
     (common random numbers);
  4. the top k* members edited, k* the smallest k whose rest's Delta is below tau (all n
     when none is; none, with the reason, when a rest's Delta is not finite).

A frame costs at most one extra policy call ((n - 1) rows per such kind, padded to a bucket),
only when the rule fires; a batched step makes it one call for all its episodes. The rest is
perturbed on the original frame, the chosen members as they are: it approximates "does the
rest still matter once the top k are edited" without a call per k. Every region of a frame
carries ``extra["extra_probe_calls"]`` (0 or 1; ``ProbeReport.extra_probe_calls``) and a
group kind's members ``extra["group_delta"]``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Sequence

import jax
import numpy as np

from byovla_jax.batched import run_probe_batch
from byovla_jax.config import ByovlaConfig
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeResult
from byovla_jax.registry import Registry
from byovla_jax.selection import FunctionSelector, Selector
from byovla_jax.settings import PartSpec
from byovla_jax.types import Region, RegionResult

SELECTORS: Registry[Selector] = Registry(
    "selector",
    {
        "probe": "byovla_jax.selectors:probe_selector",
        "all": "byovla_jax.selectors:all_selector",
        "objects_all": "byovla_jax.selectors:objects_all_selector",
        "gradcam": "byovla_jax.gradcam.selector:gradcam_selector",
    },
)


def not_edited(region: Region, tau: float, why: str, extra: dict | None = None) -> RegionResult:
    """The decision "leave this region as it is" (not probed or no usable Delta)."""
    return RegionResult(region.name, region.kind, None, tau, False, False, why, dict(extra or {}))


class ProbeSelector(Selector):
    """BYOVLA: edit the regions whose Delta (Eq. 1, one batched probe) reaches tau (with the
    group probe, also the members the group rule picks; the module docstring). The frames
    of many episodes with one policy, probe settings and thresholds share one probe call."""

    def __call__(self, key, policy, image, regions, instruction, config) -> list[RegionResult]:
        """The decisions of one frame: ``probe_select`` of one."""
        return probe_select(policy, [key], [image], [regions], [instruction], config)[0]

    def select_batch(self, keys, policy, images, regions, instructions, config):
        """The decisions of every frame: ``probe_select`` (one batched probe call)."""
        return probe_select(policy, keys, images, regions, instructions, config)

    def batch_key(self, config: ByovlaConfig) -> Hashable:
        """Frames with the same probe settings and thresholds share one call."""
        return config.probe, (config.tau("object"), config.tau("background"))


probe_selector = ProbeSelector()


def probe_select(
    policy: Policy,
    keys: Sequence[jax.Array],
    images: Sequence[np.ndarray],
    regions: Sequence[Sequence[Region]],
    instructions: Sequence[str],
    config: ByovlaConfig,
) -> list[list[RegionResult]]:
    """``probe_selector`` of every frame f (key, image, regions, instruction f): the probe of
    all of them in one batched call, then the group rule's rests in at most one more."""
    results = run_probe_batch(policy, keys, images, regions, instructions, config.probe)
    out = [probe_decisions(r, res, config) for r, res in zip(regions, results, strict=True)]
    if not config.probe.group:
        return out
    plans = [_group_plans(r, res, config) for r, res in zip(regions, results, strict=True)]
    todo = [f for f, p in enumerate(plans) if p]
    rests = [[rest for plan in plans[f] for rest in _rests(regions[f], plan)] for f in todo]
    if todo:
        rest_results = run_probe_batch(
            policy,
            [keys[f] for f in todo],
            [images[f] for f in todo],
            rests,
            [instructions[f] for f in todo],
            dataclasses.replace(config.probe, group=False),
        )
        for f, rest in zip(todo, rest_results, strict=True):
            out[f] = _apply_rule(out[f], plans[f], rest.deltas.tolist(), config)
    for f, (r, res) in enumerate(zip(regions, results, strict=True)):
        calls = int(f in todo)
        out[f] = [_with_group(c, region, res, calls) for c, region in zip(out[f], r, strict=True)]
    return out


@dataclasses.dataclass(frozen=True)
class _GroupPlan:
    kind: str
    order: tuple[int, ...]  # the kind's member indices, by descending Delta
    delta: float  # the group's


def _group_plans(regions, result: ProbeResult, config) -> list[_GroupPlan]:
    """The kinds whose group reaches tau while none of their members does."""
    plans, d = [], np.asarray(result.deltas, np.float64)
    for kind, group_delta in result.group_deltas.items():
        tau = config.tau(kind)
        members = [i for i, r in enumerate(regions) if r.kind == kind]
        if not group_delta >= tau or any(d[i] >= tau for i in members):  # NaN: not >= tau
            continue
        order = sorted(members, key=lambda i: (not np.isfinite(d[i]), -np.nan_to_num(d[i])))
        plans.append(_GroupPlan(kind, tuple(order), float(group_delta)))
    return plans


def _rests(regions, plan: _GroupPlan) -> list[Region]:
    """The rest after the top k members, k = 1 .. n - 1 (the union of the others' masks)."""
    masks = [np.asarray(regions[i].mask, bool) for i in plan.order]
    return [
        Region(f"{plan.kind}s but the top {k}", plan.kind, np.logical_or.reduce(masks[k:]))
        for k in range(1, len(masks))
    ]


def _apply_rule(decisions, plans, rest_deltas: list[float], config) -> list[RegionResult]:
    out, offset = list(decisions), 0
    for plan in plans:
        tau, n = config.tau(plan.kind), len(plan.order)
        rest = rest_deltas[offset : offset + n - 1]
        offset += n - 1
        head = f"group of {n} {plan.kind}s: Delta {plan.delta:.3g} >= tau {tau:g}, no member"
        if not all(np.isfinite(rest)):
            for i in plan.order:  # the rest's actions were non-finite: the rule cannot tell
                why = f"{out[i].why}; {head}, but a rest's Delta is not finite: rule not applied"
                out[i] = dataclasses.replace(out[i], why=why)
            continue
        k = next((j + 1 for j, x in enumerate(rest) if x < tau), n)
        after = f"the rest after them {rest[k - 1]:.3g} < tau" if k < n else "every rest >= tau"
        for rank, i in enumerate(plan.order[:k]):
            why = f"{head}; member {rank + 1} of the top {k} by Delta ({after})"
            out[i] = dataclasses.replace(out[i], sensitive=True, why=why)
    return out


def _with_group(c: RegionResult, region: Region, result: ProbeResult, calls: int):
    extra = {**c.extra, "extra_probe_calls": calls}
    if region.kind in result.group_deltas:
        extra["group_delta"] = result.group_deltas[region.kind]
    return dataclasses.replace(c, extra=extra)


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


class AllSelector(Selector):
    """BYOVLA\\Sens: edit every task-irrelevant region, no probe."""

    def __call__(self, key, policy, image, regions, instruction, config) -> list[RegionResult]:
        """Every region selected (``sensitive``), no Delta."""
        del key, policy, image, instruction
        why = "selector 'all' edits every task-irrelevant region"
        return [
            RegionResult(r.name, r.kind, None, config.tau(r.kind), True, False, why)
            for r in regions
        ]


all_selector = AllSelector()


class ObjectsAllSelector(ProbeSelector):
    """Every task-irrelevant object edited, no probe; the backgrounds decided by the probe
    (Delta >= tau, the group rule with ``ProbeConfig.group``), on the backgrounds alone.

    The v3 decomposition's rule: at the paper's scale editing every object costs little
    and the probe selects too few, while every background edit costs. The probe's rows are
    the backgrounds' only; a frame without backgrounds makes no policy call.
    """

    def __call__(self, key, policy, image, regions, instruction, config) -> list[RegionResult]:
        """The decisions of one frame: ``select_batch`` of one."""
        return self.select_batch([key], policy, [image], [regions], [instruction], config)[0]

    def select_batch(self, keys, policy, images, regions, instructions, config):
        """The decisions of every frame: objects selected, one batched probe of the
        backgrounds of the frames that have any."""
        why = "selector 'objects_all' edits every task-irrelevant object"
        out = [
            [
                RegionResult(r.name, r.kind, None, config.tau(r.kind), True, False, why)
                if r.kind == "object"
                else None
                for r in rs
            ]
            for rs in regions
        ]
        backgrounds = [[r for r in rs if r.kind == "background"] for rs in regions]
        todo = [f for f, b in enumerate(backgrounds) if b]
        if todo:
            probed = probe_select(
                policy,
                [keys[f] for f in todo],
                [images[f] for f in todo],
                [backgrounds[f] for f in todo],
                [instructions[f] for f in todo],
                config,
            )
            for f, results in zip(todo, probed, strict=True):
                it = iter(results)
                out[f] = [next(it) if c is None else c for c in out[f]]
        return out


objects_all_selector = ObjectsAllSelector()


def make_selector(spec: PartSpec) -> Selector:
    """The ``Selector`` ``spec`` names, with its options bound (``Selector.with_options``; a
    registered plain function becomes a ``FunctionSelector``). An unknown option fails here
    with ValueError, not inside the robot's fallback at the first probe."""
    entry = SELECTORS.get(spec.name)
    selector = entry if isinstance(entry, Selector) else FunctionSelector(entry)
    if not spec.options:
        return selector
    try:
        return selector.with_options(**spec.kwargs)
    except TypeError as e:
        raise ValueError(
            f"selector {spec.name!r} does not take the options {spec.kwargs}: {e}"
        ) from e
