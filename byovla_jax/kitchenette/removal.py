"""The kitchenette's side of the removal analysis (``benchmark/removal.py``): its frames and
their counterfactuals.

A region's counterfactual is the same simulator state without it
(``oracle_edit.counterfactual``: the object's ``present`` flag cleared, or the wall /
counter in its nominal look); the nominal wall and counter, the sink and the stove have
none. The counterfactual states of a batch of frames are rendered in fixed batches of
``RENDER_BATCH`` (one vmapped program).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.benchmark.environment import SET_NAME, RemovalFrame
from byovla_jax.kitchenette import env, render
from byovla_jax.kitchenette.oracle import irrelevant_labels, oracle_regions
from byovla_jax.kitchenette.oracle_edit import counterfactual
from byovla_jax.types import Region

DISTRACTION_CONDITIONS = ("objects", "background", "support")
RENDER_BATCH = 64  # counterfactual states per vmapped render


def _cases(state, host, regions) -> list[tuple[Region, env.State, list[str]]]:
    """(region, counterfactual state, members) of every region with a counterfactual, then
    the set of all object regions (when at least two) removed together."""
    label_of = {name: label for label, name, _ in irrelevant_labels(host)}
    cases = []
    for region in regions:
        cf = counterfactual(state, label_of[region.name])
        if cf is not None:
            cases.append((region, cf, [region.name]))
    objects = [r for r, _, _ in cases if r.kind == "object"]
    if len(objects) >= 2:
        union = Region(SET_NAME, "object", np.logical_or.reduce([r.mask for r in objects]))
        cf = counterfactual(state, [label_of[r.name] for r in objects])
        cases.append((union, cf, [r.name for r in objects]))
    return cases


def removal_frame(key, state, size: int, instruction: str) -> RemovalFrame:
    """The removal analysis' frame of one state: rendered at ``size``, its oracle regions
    (true masks) and the counterfactual case of each region that has one."""
    image, labels = (np.asarray(x) for x in render.render_with_labels(state, size))
    host = jax.device_get(state)
    regions = oracle_regions(host, size, label_map=labels)
    cases = _cases(state, host, regions) if regions else []
    return RemovalFrame(key, image, instruction, regions, cases)


def _render_states(states: list, size: int) -> list[np.ndarray]:
    """The images of ``states``, ``RENDER_BATCH`` at a time (the last batch padded)."""
    rendered = []
    for start in range(0, len(states), RENDER_BATCH):
        part = states[start : start + RENDER_BATCH]
        part = part + [part[-1]] * (RENDER_BATCH - len(part))
        batch = jax.tree.map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *part)
        rendered.extend(np.asarray(render.render_batch(batch, size)[0]))
    return rendered


def counterfactual_images(frames, rows: int) -> np.ndarray:
    """uint8[F, rows, H, W, 3]: frame f's image, then each of its cases' states rendered,
    padded with the image."""
    size = frames[0].image.shape[0]
    it = iter(_render_states([c[1] for f in frames for c in f.cases], size))
    out = np.empty((len(frames), rows, *frames[0].image.shape), np.uint8)
    for j, f in enumerate(frames):
        pad = [f.image] * (rows - 1 - len(f.cases))
        out[j] = [f.image, *(next(it) for _ in f.cases), *pad]
    return out
