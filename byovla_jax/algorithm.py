"""Algorithm 1 (BYOVLA), one step of many episodes at once, over explicit episode states.

    edit(parts, states, keys, frames, instructions)
        -> (new states, [(edited uint8[H, W, 3], report)])
    act(parts, states, keys, frames, instructions, K)
        -> (new states, [(actions f32[K, T, A], edited, report)])

Episode b has its parts ``parts[b]`` (``episode.Parts``: policy, localizer, selector,
editors, config), its state ``states[b]`` (``episode.EpisodeState``: frame index, the last
probe's decisions), its own key, frame and instruction. The states given are not changed;
the new ones come back. Per frame (the stages are in ``stages.py``):

    localize     each episode's localizer on its frame; off a probe frame, the last
                 probe's decisions reused by region name and kind (``stages.begin``)
    select       on a probe frame, the selector: the frames of all the episodes whose
                 selectors declare the same ``batch_key`` (and share the policy) in ONE
                 ``select_batch`` (the probe: every probe row of all of them, padded to one
                 bucket, in one jitted policy call, and the group rule's rests in one
                 more); a selector without a key per episode, first
    inpaint      the selected objects of each frame in one object-editor call
    backgrounds  the selected backgrounds in order: between probes the colour found at
                 the probe re-painted (``BackgroundEditor.fill``); on a probe frame the k-th
                 search of all the episodes as one ``search_batch`` per ``batch_key``,
                 policy, instruction and probe settings (one policy call per round of
                 colours for all of them), a search without a key alone
    act          ONE policy call for the B edited frames, row b with its own key and
                 instruction (``batched.sample_rows``), grouped by policy

Keys: an episode's edit key is split into ``k_select`` (the selector) and ``k_background``
(the searches, one ``fold_in`` per background); its act key into the edit and the act
keys. With ``fold_in_step`` the edit key is first folded with the frame index.

Episodes not probed this frame cost only their edit and their row of the act. The B = 1
case is ``byovla.Byovla``; an episode's Deltas, decisions and actions in a batch equal its
own step alone up to float rounding (the rows of one vmapped program; about 1e-6 on a
Delta), with its own key: common random numbers within an episode, independent noise
between episodes. A failing batched selector or search falls back for every episode of
its group (each report says why); the other stages fail per episode.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from byovla_jax import stages
from byovla_jax.batched import check_same_length, sample_rows
from byovla_jax.episode import EpisodeState, Parts
from byovla_jax.stages import Frame, SearchJob
from byovla_jax.types import ProbeReport
from byovla_jax.validate import check_images, check_instruction, check_num_samples


def _checked(parts, states, keys, frames, instructions) -> None:
    check_same_length(
        parts=parts, states=states, keys=keys, frames=frames, instructions=instructions
    )
    for frame, text in zip(frames, instructions, strict=True):
        check_images(frame, name="frame", batched=False)
        check_instruction(text)


def _select_groups(flights: Sequence[Frame]) -> dict[tuple, list[int]]:
    """The probe frames whose selectors batch together: by selector type, its
    ``batch_key`` and the policy (a selector whose key is None is not in any)."""
    groups: dict[tuple, list[int]] = {}
    for i, f in enumerate(flights):
        if not f.probing:
            continue
        key = f.parts.selector.batch_key(f.parts.config)
        if key is not None:
            group = (type(f.parts.selector), key, id(f.parts.policy))
            groups.setdefault(group, []).append(i)
    return groups


def _select_all(flights: Sequence[Frame]) -> None:
    """The selector of every probe frame: alone first, in order; then one
    ``select_batch`` per group."""
    groups = _select_groups(flights)
    batched = {i for idx in groups.values() for i in idx}
    for i, f in enumerate(flights):
        if f.probing and i not in batched:
            stages.select(f)
    for idx in groups.values():
        fs = [flights[i] for i in idx]
        p = fs[0].parts
        try:
            chosen = p.selector.select_batch(
                [f.k_select for f in fs],
                p.policy,
                [f.image for f in fs],
                [f.present for f in fs],
                [f.instruction for f in fs],
                p.config,
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback, per episode
            for f in fs:
                stages.reject(f, err)
            continue
        for f, c in zip(fs, chosen, strict=True):
            stages.accept(f, c)


def _search_group(f: Frame) -> tuple | None:
    """Searches that one ``search_batch`` call can run together: same editor type and
    ``batch_key``, policy, instruction and probe settings (None: this search runs alone)."""
    editor = f.parts.background_editor
    key = editor.batch_key()
    if key is None:
        return None
    return (type(editor), key, id(f.parts.policy), f.instruction, f.parts.config.probe)


def _search_alone(f: Frame, job: SearchJob) -> None:
    """One background's search on its own (the editor's call)."""
    p = f.parts
    try:
        out = p.background_editor(
            job.key,
            p.policy,
            f.edited,
            job.region.mask,
            f.instruction,
            tau=job.tau,
            probe=p.config.probe,
        )
    except Exception as err:  # noqa: BLE001 - documented robot fallback
        out = err
    stages.searched(f, job, out)


def _search_together(flights: Sequence[Frame], members: list[tuple[int, SearchJob]]) -> None:
    """The searches of one group in one ``search_batch`` of the first member's editor."""
    f0 = flights[members[0][0]]
    p = f0.parts
    try:
        outs = p.background_editor.search_batch(
            [job.key for _, job in members],
            p.policy,
            [flights[i].edited for i, _ in members],
            [job.region.mask for _, job in members],
            f0.instruction,
            [job.tau for _, job in members],
            p.config.probe,
        )
    except Exception as err:  # noqa: BLE001 - documented robot fallback, per episode
        outs = [err] * len(members)
    for (i, job), out in zip(members, outs, strict=True):
        stages.searched(flights[i], job, out)


def _search_all(flights: Sequence[Frame], jobs: list[tuple[int, SearchJob]]) -> None:
    """Runs one background search of each episode in ``jobs``: those without a group
    alone, in order; then each group in one ``search_batch`` (a group of one alone)."""
    groups: dict[tuple, list[tuple[int, SearchJob]]] = {}
    for i, job in jobs:
        group = _search_group(flights[i])
        if group is None:
            _search_alone(flights[i], job)
        else:
            groups.setdefault(group, []).append((i, job))
    for members in groups.values():
        if len(members) == 1:  # alone: the editor's own call
            _search_alone(flights[members[0][0]], members[0][1])
        else:
            _search_together(flights, members)


def _finish_all(flights: Sequence[Frame]) -> list[tuple[EpisodeState, np.ndarray, ProbeReport]]:
    """Every episode's frame edited with its decisions: the objects, then the backgrounds
    in order, the k-th search of every episode in one batch; each closed."""
    for f in flights:
        stages.edit_objects(f)
    while True:
        jobs = []
        for i, f in enumerate(flights):
            job = stages.next_search(f)
            if job is not None:
                jobs.append((i, job))
        if not jobs:
            break
        _search_all(flights, jobs)
    return [stages.close(f) for f in flights]


def edit(
    parts: Sequence[Parts],
    states: Sequence[EpisodeState],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
) -> tuple[list[EpisodeState], list[tuple[np.ndarray, ProbeReport]]]:
    """rho(o_t) of every episode: the new states, and (edited frame uint8[H, W, 3], report)
    each; see the module docstring. ValueError on sequences of different lengths, a frame
    that is not uint8[H, W, 3] or an empty instruction (before any work)."""
    _checked(parts, states, keys, frames, instructions)
    flights = [
        stages.begin(p, s, k, frame, text)
        for p, s, k, frame, text in zip(parts, states, keys, frames, instructions, strict=True)
    ]
    _select_all(flights)
    closed = _finish_all(flights)
    return [c[0] for c in closed], [(c[1], c[2]) for c in closed]


def _act_rows(parts, keys, edited, instructions, num_samples: int) -> list[np.ndarray]:
    """f32[K, T, A] per episode: one ``sample_rows`` call per policy for its episodes."""
    actions: list[np.ndarray | None] = [None] * len(parts)
    by_policy: dict[int, list[int]] = {}
    for i, p in enumerate(parts):
        by_policy.setdefault(id(p.policy), []).append(i)
    for idx in by_policy.values():
        rows = sample_rows(
            parts[idx[0]].policy,
            [keys[i] for i in idx],
            np.stack([edited[i] for i in idx]),
            [instructions[i] for i in idx],
            num_samples,
        )
        for i, row in zip(idx, rows, strict=True):
            actions[i] = row
    return actions  # type: ignore[return-value]


def act(
    parts: Sequence[Parts],
    states: Sequence[EpisodeState],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
    num_samples: int = 1,
) -> tuple[list[EpisodeState], list[tuple[np.ndarray, np.ndarray, ProbeReport]]]:
    """Every episode's step: the new states, and (actions f32[K, T, A], edited frame,
    report) each; episode b's key is split into its edit and act keys."""
    num_samples = check_num_samples(num_samples)
    split = [tuple(jax.random.split(k)) for k in keys]  # unpacked: no indexing on device
    new_states, edits = edit(parts, states, [s[0] for s in split], frames, instructions)
    act_keys, edited = [s[1] for s in split], [e[0] for e in edits]
    actions = _act_rows(parts, act_keys, edited, instructions, num_samples)
    out = []
    for a, (image, report) in zip(actions, edits, strict=True):
        if not np.all(np.isfinite(a)):
            report.notes.append("the policy returned non-finite actions on the edited image")
        out.append((a, image, report))
    return new_states, out
