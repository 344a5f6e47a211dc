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
backgrounds, the group rule on objects; ``_plus_choices``); a set row's probe Delta is the
probe's on the union of its members' masks (blurred together), its ``plus_delta`` the
group probe's object row, its ``member_*`` fields say whether any member is selected or
matters alone.
The summary and figures are in ``removal_summary.py``.

The frames go ``FRAME_BATCH`` at a time (``batch_rows``): the counterfactual renders (one
vmapped program), then the probe, the set probe, byovla_plus's probe and the counterfactual
rows of all of them, each in one batched policy call (``batched.run_probe_batch``,
``batched.rows_deltas_batch``), frame f with its own key and instruction; GradCAM runs frame by
frame. A frame's rows equal its own ``frame_rows`` (the batch of one) up to float rounding.

    rows = removal_rows(octo_policy, config, ["objects", "background", "support"], [0, 1])
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
from tqdm.auto import tqdm

from byovla_jax import batched, probe
from byovla_jax.benchmark.environment import (
    EDIT,
    SET_NAME,
    RemovalFrame,
    Simulator,
    frame_size,
    trial_key,
)
from byovla_jax.benchmark.episodes import raw_states
from byovla_jax.benchmark.methods import byovla_config
from byovla_jax.benchmark.removal_summary import format_summary, scatter_figure, summarize
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.probe import ProbeConfig
from byovla_jax.selectors import SELECTORS, probe_select
from byovla_jax.types import Region

__all__ = [  # the summary's functions too, as the notebook and the report use them
    "batch_rows",
    "format_summary",
    "frame_rows",
    "later_calls",
    "removal_rows",
    "scatter_figure",
    "summarize",
]

LATER_EVERY = 4  # policy calls between later frames
LATER_FRAMES = 3  # later frames per trial at most
# Frames per batched call: the evaluation's cells batch 50 episodes (padded to 64 rows), so
# the probe programs of a full batch are theirs.
FRAME_BATCH = 64


def probe_key(root: jax.Array, call: int = 0) -> jax.Array:
    """The key BYOVLA's probe gets on policy call ``call`` of an episode in the evaluation
    (``Byovla.edit(trial_key(root, EDIT, call))`` splits it into the probe's key)."""
    return jax.random.split(trial_key(root, EDIT, call))[0]


def later_calls(n_calls: int, every: int = LATER_EVERY, frames: int = LATER_FRAMES) -> list[int]:
    """The policy calls of the later frames: every ``every``-th call after the first, at most
    ``frames`` of them, within an episode's ``n_calls`` calls."""
    if every < 1 or frames < 0:
        raise ValueError(f"later frames need every >= 1 and frames >= 0, got {every}, {frames}")
    return [q for q in range(every, n_calls, every)][:frames]


def _probe(policy, frames: list[RemovalFrame], regions, pc) -> list[list[float]]:
    """Each frame's probe Deltas of ``regions[f]`` (one batched probe call)."""
    keys, images = [f.key for f in frames], [f.image for f in frames]
    texts = [f.instruction for f in frames]
    results = batched.run_probe_batch(policy, keys, images, regions, texts, pc)
    return [r.deltas.tolist() for r in results]


def _removal(
    policy, frames: list[RemovalFrame], simulator: Simulator, pc: ProbeConfig
) -> list[list[float]]:
    """Each frame's removal Deltas (one per case): every frame's rows in one policy call."""
    rows = max(probe.bucket_size(len(f.cases), pc.buckets) for f in frames) + 1
    keys, texts = [f.key for f in frames], [f.instruction for f in frames]
    images = simulator.counterfactual_images(frames, rows)  # uint8[F, rows, H, W, 3]
    try:
        deltas = batched.rows_deltas_batch(policy, keys, images, texts, pc)  # [F, rows - 1]
    except ValueError as e:
        raise ValueError(f"the removal analysis needs a policy with a pure JAX sampler: {e}") from e
    return [deltas[j, : len(f.cases)].tolist() for j, f in enumerate(frames)]


def _gradcam(policy, f: RemovalFrame, bc: ByovlaConfig) -> dict[str, bool]:
    """GradCAM's selection of the frame's regions and sets (``SELECTORS["gradcam"]``)."""
    gradcam = SELECTORS.get("gradcam")
    chosen = gradcam(f.key, policy, f.image, f.regions + f.sets, f.instruction, bc)
    return {r.name: bool(r.sensitive) for r in chosen}


def _probe_and_sets(policy, frames: list[RemovalFrame], pc: ProbeConfig) -> list[dict[str, float]]:
    """Each frame's probe Delta per region, and SET_NAME's: the probe on the union of its
    object regions (one batched call each)."""
    probed = _probe(policy, frames, [f.regions for f in frames], pc)
    deltas = [
        dict(zip([r.name for r in f.regions], d, strict=True))
        for f, d in zip(frames, probed, strict=True)
    ]
    with_sets = [j for j, f in enumerate(frames) if f.sets]
    if with_sets:
        chosen = [frames[j] for j in with_sets]
        set_deltas = _probe(policy, chosen, [f.sets for f in chosen], pc)
        for j, d in zip(with_sets, set_deltas, strict=True):
            deltas[j][SET_NAME] = float(d[0])
    return deltas


def _plus_choices(policy, frames: list[RemovalFrame], config) -> list[dict[str, tuple]]:
    """Per frame {name: (Delta, selected)} of ``byovla_plus``'s probe (its selector, the
    group rule included; all the frames in one batched probe), and SET_NAME: (its object
    group's Delta, group Delta >= tau)."""
    plus = byovla_config("byovla_plus", config)
    keys, images = [f.key for f in frames], [f.image for f in frames]
    regions, texts = [f.regions for f in frames], [f.instruction for f in frames]
    chosen_all = probe_select(policy, keys, images, regions, texts, plus)
    nan, outs = float("nan"), []
    for chosen in chosen_all:
        out = {c.name: (nan if c.delta is None else c.delta, bool(c.sensitive)) for c in chosen}
        group = [c.extra.get("group_delta") for c in chosen if c.kind == "object"]
        group = [g for g in group if g is not None]
        if group:
            out[SET_NAME] = (float(group[0]), bool(group[0] >= plus.tau("object")))
        outs.append(out)
    return outs


def _row(region: Region, members, deltas: dict, gradcam: dict, plus: dict, removal, bc) -> dict:
    """One row: a region's (or a set's) probe, removal, GradCAM and byovla_plus fields."""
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


def frames_rows(
    policy, frames: list[RemovalFrame], config, simulator: Simulator
) -> list[list[dict]]:
    """The rows of each frame (the module docstring): the probes, byovla_plus's probe and
    the removal Deltas of all the frames in one batched policy call each (GradCAM frame by
    frame)."""
    live = [f for f in frames if f.cases]
    if not live:
        return [[] for _ in frames]
    bc = ByovlaConfig.from_dict(config.byovla)
    deltas = _probe_and_sets(policy, live, bc.probe)
    plus = _plus_choices(policy, live, config)
    removal = _removal(policy, live, simulator, bc.probe)
    out = {}
    for f, d, p, rem in zip(live, deltas, plus, removal, strict=True):
        gradcam = _gradcam(policy, f, bc)
        rows = [
            _row(region, members, d, gradcam, p, r, bc)
            for (region, _, members), r in zip(f.cases, rem, strict=True)
        ]
        out[id(f)] = _with_members(rows)
    return [out.get(id(f), []) for f in frames]


def batch_rows(
    policy, keys, states, size: int, instructions, config, simulator: Simulator
) -> list[list[dict]]:
    """The rows of each frame of ``states[f]`` (the simulator's states) with probe key
    ``keys[f]``: ``frames_rows`` of the simulator's removal frames."""
    batched.check_same_length(keys=keys, states=states, instructions=instructions)
    frames = simulator.removal_frames(keys, states, size, instructions)
    return frames_rows(policy, frames, config, simulator)


def frame_rows(policy, key, state, size: int, instruction: str, config, simulator) -> list[dict]:
    """The rows of one frame of ``state`` with probe key ``key``: ``batch_rows`` of one."""
    return batch_rows(policy, [key], [state], size, [instruction], config, simulator)[0]


def _frames(policy, config, condition: str, indices, simulator: Simulator) -> list[tuple]:
    """(trial, policy call, state, root key, instruction) of the frames of one condition:
    each trial's first frame, then the later frames of its raw-policy episode
    (``later_calls``), in trial order."""
    n_calls = -(-int(config.max_steps) // policy.model.octo_config.head.action_horizon)
    calls = later_calls(
        n_calls,
        config.get("removal_later_every", LATER_EVERY),
        config.get("removal_later_frames", LATER_FRAMES),
    )
    first, later, about = {}, {}, {}
    groups: dict = {}
    for i in indices:
        groups.setdefault(simulator.batch_of(i), []).append(i)
    for g in sorted(groups):
        environment = simulator.environment(
            config.split, config.seed, condition, groups[g], frame_size(simulator, policy)
        )
        for b, i in enumerate(environment.trials):
            about[i] = (environment.root_keys[b], environment.instructions[b])
        first.update(zip(environment.trials, environment.states(), strict=True))
        if calls:
            later.update(raw_states(policy, environment, calls))
    out = [(i, 0, first[i], *about[i]) for i in indices]
    return out + [(i, q, later[i, q], *about[i]) for q in calls for i in indices if (i, q) in later]


def removal_rows(policy, config, conditions: Sequence[str], indices, simulator, progress=True):
    """Rows of every distraction condition's first and later frames for trials ``indices``
    (the simulator's trials of ``config.split`` and ``config.seed``), ``FRAME_BATCH``
    frames at a time (``batch_rows``)."""
    size = frame_size(simulator, policy)
    conditions = [c for c in conditions if c in simulator.distraction_conditions]
    rows = []
    for condition in conditions:
        frames = _frames(policy, config, condition, indices, simulator)
        desc = f"removal analysis ({condition}: first and later frames)"
        with tqdm(total=len(frames), desc=desc, disable=not progress) as bar:
            for start in range(0, len(frames), FRAME_BATCH):
                chunk = frames[start : start + FRAME_BATCH]
                keys = [probe_key(root, q) for _, q, _, root, _ in chunk]
                states, texts = [c[2] for c in chunk], [c[4] for c in chunk]
                got = batch_rows(policy, keys, states, size, texts, config, simulator)
                for (i, q, *_), frame_rows_ in zip(chunk, got, strict=True):
                    head = {"trial": int(i), "condition": condition, "task": simulator.task_of(i)}
                    head.update(frame="first" if q == 0 else "later", call=q)
                    rows += [{**head, **r} for r in frame_rows_]
                bar.update(len(chunk))
    return rows
