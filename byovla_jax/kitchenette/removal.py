"""Does the probe measure what matters? The counterfactual ("removal") effect of each distraction.

For a frame of trial i in each distraction condition, every region that has a
counterfactual gets one (``oracle_edit.counterfactual``): the same simulator state
re-rendered without that object (its ``present`` flag cleared), or with the wall / counter in
its nominal look. Its removal Delta is Eq. 1 between K action chunks on the original frame
and K on the counterfactual frame, drawn with the probe's own policy key (common random
numbers), so it differs from the probe's Delta only in how the region is changed: removed
instead of blurred or noised. Regions without a counterfactual (the nominal wall and
counter, the sink, the stove) are probed as BYOVLA probes them but are not rows.

Rows (``kind``): one per region ("object", "background"), and one per frame with at least
two object regions for the set of them all removed together ("object_set": does the set
matter when no member does?). The frames: each trial's first frame (``frame: "first"``,
call 0), and later frames of the raw policy's own episode (``frame: "later"``): the state
at the start of every ``later_every``-th policy call, at most ``later_frames`` of them per
trial (default calls 4, 8 and 12 of the 15), for the episodes still running then, so what
matters is also measured where the policy fails, not only at t = 0. A later frame's probe
key is the one BYOVLA's probe would get on that call (``probe_key(root, q)``).

Per row: the probe's Delta, the removal Delta, tau, GradCAM's selection on the same frame,
and ``byovla_plus``'s probe Delta and selection (``plus_*``: the recolour probe on
backgrounds, the group rule on objects; ``plus_choices``); a set row's probe Delta is the
probe's on the union of its members' masks (blurred together), its ``plus_delta`` the
group probe's object row, its ``member_*`` fields say whether any member is selected or
matters alone.
The summary and figures are in ``removal_summary.py``.

    rows = removal_rows(octo_policy, config, ["objects", "background", "support"], [0, 1])
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import probe, xla
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render, trials
from byovla_jax.kitchenette.episodes import raw_states
from byovla_jax.kitchenette.methods import byovla_config
from byovla_jax.kitchenette.oracle import irrelevant_labels, oracle_regions
from byovla_jax.kitchenette.oracle_edit import counterfactual
from byovla_jax.kitchenette.removal_summary import format_summary, scatter_figure, summarize
from byovla_jax.probe import ProbeConfig
from byovla_jax.rng import named_key
from byovla_jax.selectors import SELECTORS, probe_selector
from byovla_jax.types import Region

__all__ = [  # the summary's functions too, as the notebook and the report use them
    "counterfactual",
    "format_summary",
    "frame_rows",
    "later_calls",
    "removal_rows",
    "scatter_figure",
    "summarize",
]

DISTRACTION_CONDITIONS = ("objects", "background", "support")
LATER_EVERY = 4  # policy calls between later frames
LATER_FRAMES = 3  # later frames per trial at most
SET_NAME = "all objects"


@functools.partial(jax.jit, static_argnums=(1,))
def _render(state, size):
    return render.render_with_labels(state, size)


_render_batch = jax.jit(jax.vmap(render.render_with_labels, in_axes=(0, None)), static_argnums=1)


@functools.partial(xla.jit, static_argnames=("fn", "config"))
def removal_deltas(fn, params, key, images, config: ProbeConfig):
    """f32[N - 1]: Eq. 1 between row 0 (original) and each counterfactual row of ``images``.

    The policy gets the probe's policy key for every row (``probe.probe_keys(key)[1]``).
    """
    _, k_policy = probe.probe_keys(key)
    actions = probe.trim_horizon(fn(params, k_policy, images), config)
    return probe.deltas_from_actions(actions, jnp.asarray(config.weights, jnp.float32))


def probe_key(root: jax.Array, call: int = 0) -> jax.Array:
    """The key BYOVLA's probe gets on policy call ``call`` of an episode in the evaluation
    (``Byovla.edit(fold_in(named_key(root, "edit"), call))`` splits it into the probe's key)."""
    return jax.random.split(jax.random.fold_in(named_key(root, "edit"), call))[0]


def later_calls(n_calls: int, every: int = LATER_EVERY, frames: int = LATER_FRAMES) -> list[int]:
    """The policy calls of the later frames: every ``every``-th call after the first, at most
    ``frames`` of them, within an episode's ``n_calls`` calls."""
    if every < 1 or frames < 0:
        raise ValueError(f"later frames need every >= 1 and frames >= 0, got {every}, {frames}")
    return [q for q in range(every, n_calls, every)][:frames]


def frame_probe(policy, key, image, regions: Sequence[Region], instruction, pc) -> np.ndarray:
    """The probe's Deltas f32[R] on one frame: one call (a batched probe can replace it)."""
    return probe.run_probe(policy, key, image, regions, instruction, pc).deltas


def _counterfactual_frames(image, states: list, size: int, rows: int) -> np.ndarray:
    """uint8[rows, H, W, 3]: the original, then each state rendered (one vmapped render),
    padded with the original (rows the probe's bucket + 1: one compile per bucket)."""
    batch = jax.tree.map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *states)
    rendered = np.asarray(_render_batch(batch, size)[0])
    pad = [image] * (rows - 1 - len(states))
    return np.stack([image, *rendered, *pad])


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


def frame_rows(policy, key, state, size: int, instruction: str, config) -> list[dict]:
    """The rows of one frame of ``state`` with probe key ``key`` (the module docstring)."""
    image, labels = (np.asarray(x) for x in _render(state, size))
    host = jax.device_get(state)
    regions = oracle_regions(host, size, label_map=labels)
    cases = _cases(state, host, regions) if regions else []
    if not cases:
        return []
    bc = ByovlaConfig.from_dict(config.byovla)
    pc = bc.probe
    deltas = dict(zip([r.name for r in regions], frame_probe(
        policy, key, image, regions, instruction, pc).tolist(), strict=True))  # fmt: skip
    sets = [c[0] for c in cases if c[0].name == SET_NAME]
    if sets:
        deltas[SET_NAME] = float(frame_probe(policy, key, image, sets, instruction, pc)[0])
    gradcam = SELECTORS.get("gradcam")(key, policy, image, regions + sets, instruction, bc)
    gradcam = {r.name: bool(r.sensitive) for r in gradcam}
    plus = plus_choices(policy, key, image, regions, instruction, config)
    rows = probe.bucket_size(len(cases), pc.buckets) + 1
    frames = _counterfactual_frames(image, [c[1] for c in cases], size, rows)
    sampler = policy.pure_sampler(instruction, pc.num_samples)
    removal = np.asarray(removal_deltas(sampler.fn, sampler.params, key, frames, pc)).tolist()
    out = [_row(region, members, deltas, gradcam, plus, rem, bc) for (region, _, members), rem
           in zip(cases, removal, strict=False)]  # fmt: skip
    return _with_members(out)


def plus_choices(policy, key, image, regions, instruction, config) -> dict[str, tuple]:
    """{name: (Delta, selected)} of ``byovla_plus``'s probe on one frame (its selector, the
    group rule included), and SET_NAME: (its object group's Delta, group Delta >= tau)."""
    pc = byovla_config("byovla_plus", config)
    chosen = probe_selector(key, policy, image, regions, instruction, pc)
    nan = float("nan")
    out = {c.name: (nan if c.delta is None else c.delta, bool(c.sensitive)) for c in chosen}
    group = [c.extra.get("group_delta") for c in chosen if c.kind == "object"]
    group = [g for g in group if g is not None]
    if group:
        out[SET_NAME] = (float(group[0]), bool(group[0] >= pc.tau("object")))
    return out


def _row(region: Region, members, deltas: dict, gradcam: dict, plus: dict, removal, bc) -> dict:
    tau = bc.tau(region.kind)
    delta = deltas[region.name]
    plus_delta, plus_selected = plus.get(region.name, (float("nan"), False))
    return {
        "region": region.name,
        "kind": "object_set" if region.name == SET_NAME else region.kind,
        "area": int(region.area),
        "probe_delta": float(delta),
        "removal_delta": float(removal),
        "tau": tau,
        "probe_selected": bool(delta >= tau),
        "removal_matters": bool(removal >= tau),
        "gradcam_selected": gradcam[region.name],
        "plus_delta": plus_delta,
        "plus_selected": plus_selected,
        **({"members": list(members)} if region.name == SET_NAME else {}),
    }


def _with_members(rows: list[dict]) -> list[dict]:
    """A set row gains what its members say: any selected by the probe / GradCAM, any that
    matters alone, and the largest member removal Delta."""
    single = {r["region"]: r for r in rows if r["kind"] != "object_set"}
    for r in rows:
        if r["kind"] == "object_set":
            members = [single[m] for m in r["members"]]
            r["member_probe_selected"] = any(m["probe_selected"] for m in members)
            r["member_gradcam_selected"] = any(m["gradcam_selected"] for m in members)
            r["member_plus_selected"] = any(m["plus_selected"] for m in members)
            r["member_matters"] = any(m["removal_matters"] for m in members)
            r["max_member_removal_delta"] = max(m["removal_delta"] for m in members)
    return rows


def _frames(octo_policy, config, condition: str, indices) -> list[tuple[int, int, env.State]]:
    """(trial, policy call, state) of the frames of one condition: each trial's first frame,
    then the later frames of its raw-policy episode (``later_calls``)."""
    out = [(i, 0, trials.trial_state(config.split, i, config.seed, condition)) for i in indices]
    horizon = octo_policy.model.octo_config.head.action_horizon
    n_calls = -(-int(config.max_steps) // horizon)
    calls = later_calls(
        n_calls,
        config.get("removal_later_every", LATER_EVERY),
        config.get("removal_later_frames", LATER_FRAMES),
    )
    if calls:
        later = raw_states(octo_policy, config.split, config.seed, condition, indices, calls)
        out += [(i, q, later[i, q]) for q in calls for i in indices if (i, q) in later]
    return out


def removal_rows(octo_policy, config, conditions: Sequence[str], indices, progress=True):
    """Rows of every distraction condition's first and later frames for trials ``indices``
    (``trials.trial_state`` of ``config.split`` and ``config.seed``)."""
    size = octo_policy.image_size[0]
    conditions = [c for c in conditions if c in DISTRACTION_CONDITIONS]
    roots = dict(zip(indices, trials.trial_keys(config.split, indices, config.seed), strict=True))
    rows = []
    for condition in conditions:
        frames = _frames(octo_policy, config, condition, indices)
        desc = f"removal analysis ({condition}: first and later frames)"
        for i, q, state in tqdm(frames, desc=desc, disable=not progress):
            task = trials.trial_task(i)
            key = probe_key(roots[i], q)
            for r in frame_rows(octo_policy, key, state, size, cat.INSTRUCTIONS[task], config):
                frame = "first" if q == 0 else "later"
                rows.append({"trial": int(i), "condition": condition, "task": task,
                             "frame": frame, "call": q, **r})  # fmt: skip
    return rows
