"""The full BYOVLA step of the probe benchmark, timed stage by stage, and the matmul rate.

``timed_step`` builds a ``Byovla`` whose selector (the probe), object editor (OpenCV
inpainting), background editor (the colour search) and policy (the final act) are wrapped
in timers; each call of the returned function is one ``Byovla.act`` and appends the seconds
of every stage to ``stages``: probe, inpaint, colour_search, act, and other (localizer,
checks, bookkeeping: the rest of the step's wall time).

Every region is selected (tau = 0 for the probe's decision), so every region is edited; the
colour search runs with its own ``search_tau`` (default inf: the first colour tried passes,
the search's cheapest case; with tau = 0 no colour can pass and the search tries its whole
budget, ``RecolorConfig.max_candidates`` colours, 2 rows each).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import probe, xla
from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.base import OBJECT_EDITORS, FunctionBackgroundEditor
from byovla_jax.editors.recolor import NeutralRecolor, RecolorConfig
from byovla_jax.localize import FixedLocalizer
from byovla_jax.policies.base import Policy
from byovla_jax.selection import FunctionSelector
from byovla_jax.selectors import make_selector
from byovla_jax.settings import PartSpec

STAGES = ("probe", "inpaint", "colour_search", "act")
MATMUL_N = 2048


def _block(x):
    return jax.tree.map(lambda a: np.asarray(a) if isinstance(a, jax.Array) else a, x)


class _Timer:
    """Wraps a callable; adds its (blocked) wall time to ``self.seconds``."""

    def __init__(self, fn: Callable[..., Any]):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = _block(self.fn(*args, **kwargs))
        self.seconds += time.perf_counter() - t0
        return out

    def __getattr__(self, name):  # e.g. the background editor's ``fill``
        return getattr(self.fn, name)


class _TimedPolicy(Policy):
    """The policy with its ``sample_actions`` (Byovla's final act) timed."""

    def __init__(self, inner: Policy):
        self.inner, self.deterministic = inner, inner.deterministic
        self.timer = _Timer(inner.sample_actions)

    def sample_actions(self, key, images, instruction, num_samples):
        return self.timer(key, images, instruction, num_samples)

    def pure_sampler(self, instruction, num_samples):
        return self.inner.pure_sampler(instruction, num_samples)

    def reset(self):
        self.inner.reset()


def timed_step(
    policy: Policy,
    regions,
    key,
    image,
    instruction: str,
    num_samples: int,
    recolor: RecolorConfig,
    search_tau: float,
    stages: list[dict[str, float]],
    infos: list[list[dict[str, Any]]],
) -> Callable[[], Any]:
    """One BYOVLA step per call (probe + inpaint + colour search + act with one sample)."""
    timed = _TimedPolicy(policy)
    search = NeutralRecolor(recolor)

    def background(key, policy, image, mask, instruction, *, tau, probe):
        del tau  # the probe's tau (0) selects every region; the search uses its own
        return search(key, policy, image, mask, instruction, tau=search_tau, probe=probe)

    bcfg = ByovlaConfig(
        tau_object=0.0,
        tau_background=0.0,
        probe_every=1,
        probe=probe.ProbeConfig(num_samples=num_samples),
        background_editor=PartSpec("neutral_search", dataclasses.asdict(recolor)),
    )
    timers = {
        "probe": _Timer(make_selector(bcfg.selector)),
        "inpaint": _Timer(bcfg.object_editor.create(OBJECT_EDITORS)),
        "colour_search": _Timer(background),
        "act": timed.timer,
    }
    byovla = Byovla(
        timed,
        FixedLocalizer(regions),
        bcfg,
        selector=FunctionSelector(timers["probe"]),
        object_editor=timers["inpaint"],
        background_editor=FunctionBackgroundEditor(timers["colour_search"]),
    )

    def fn():
        for t in timers.values():
            t.seconds = 0.0
        t0 = time.perf_counter()
        actions, edited, report = byovla.act(key, image, instruction, 1)
        total = time.perf_counter() - t0
        row = {name: t.seconds for name, t in timers.items()}
        row["other"] = total - sum(row.values())
        stages.append(row)
        infos.append([r.extra["recolor"] for r in report.regions if "recolor" in r.extra])
        return actions, edited

    return fn


def stage_medians(stages: list[dict[str, float]], repeats: int) -> dict[str, float]:
    """Median seconds per stage over the last ``repeats`` calls (the timed rounds)."""
    timed = stages[-repeats:]
    return {k: float(np.median([s[k] for s in timed])) for k in (*STAGES, "other")}


def matmul_fn(seed: int = 0) -> tuple[Callable[[], Any], float]:
    """An f32 ``MATMUL_N``^3 matmul and its FLOPs (2 N^3): the machine's dense rate."""
    ka, kb = jax.random.split(jax.random.key(seed))
    a = jax.random.normal(ka, (MATMUL_N, MATMUL_N), jnp.float32)
    b = jax.random.normal(kb, (MATMUL_N, MATMUL_N), jnp.float32)
    mm = jax.jit(jnp.matmul)
    return (lambda: mm(a, b)), 2.0 * MATMUL_N**3


def machine() -> dict[str, Any]:
    """Where the figures come from: OS, devices, JAX, and the model programs' XLA options."""
    return {
        "platform": platform.platform(),
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
        "compiler_options": xla.compiler_options(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def compiled_flops(jitted, *args) -> float | None:
    """XLA's FLOP count of ``jitted(*args)`` (its cost analysis), None where unavailable."""
    try:
        cost = jitted.lower(*args).compile().cost_analysis()
    except Exception:  # noqa: BLE001 - a backend without cost analysis
        return None
    if isinstance(cost, (list, tuple)):
        cost = cost[0] if cost else {}
    flops = (cost or {}).get("flops")
    return float(flops) if flops else None
