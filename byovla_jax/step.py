"""One BYOVLA step for many episodes at once: ``edit_batch`` and ``act_batch``.

    act_batch(wrappers, keys, frames, instructions, K) -> [(actions f32[K, T, A], edited, report)]

Each episode has its own ``Byovla`` (its localizer, decisions and frame index), its own key,
frame and instruction. The step runs the stages for all of them together:

    localize           each episode's localizer on its frame (``Byovla._begin``)
    select             the episodes due a probe whose selector is the plain probe, grouped by
                       policy, probe settings and thresholds: every probe row of all of
                       them (R_b + 1 per episode, padded to one bucket) in ONE jitted
                       policy call (``selectors.probe_select``; with the group probe, the
                       group rule's rests in one more); any other selector per episode
    edit               each episode's frame edited with its decisions (``finish_all``): the
                       objects, then the backgrounds in order; the k-th colour search of all
                       the episodes on a probe frame as one ``search_batch`` (one policy call
                       per round of colours for all of them), grouped by editor settings,
                       policy and instruction
    act                ONE policy call for the B edited frames, row b with its own key and
                       instruction (``batched.sample_rows``), grouped by policy

Episodes that are not probed this frame cost only their edit and their row of the act.
``Byovla.edit`` / ``Byovla.act`` are the B = 1 case of this code (one frame's probe and act
are the plain ``probe.run_probe`` and ``policy.sample_actions``). An episode's Deltas,
decisions and actions in a batch equal its own ``Byovla.act`` loop up to float rounding (the
rows of one vmapped program; about 1e-6 on a Delta), with its own key: common random
numbers within an episode, independent noise between episodes. A failing batched probe
falls back for every episode of its group (each report says why), as does a failing batched
colour search; the other stages fail per episode.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax
import numpy as np

from byovla_jax.batched import check_same_length, sample_rows
from byovla_jax.selectors import probe_select
from byovla_jax.types import ProbeReport
from byovla_jax.validate import check_images, check_instruction, check_num_samples

if TYPE_CHECKING:
    from byovla_jax.byovla import Byovla
    from byovla_jax.types import Region, RegionResult


@dataclasses.dataclass
class FrameInFlight:
    """One episode's frame between the stages of a step (``Byovla._begin`` -> the selector
    -> ``Byovla._finish``); a batched step holds one per episode."""

    k_select: jax.Array
    k_background: jax.Array
    image: np.ndarray
    instruction: str
    report: ProbeReport = None  # type: ignore[assignment]
    regions: list[Region] | None = None
    present: list[Region] = dataclasses.field(default_factory=list)
    results: dict[str, RegionResult] = dataclasses.field(default_factory=dict)
    probing: bool = False
    frame: np.ndarray | None = None  # the frame as passed (an ``AnnotatedFrame`` keeps its info)
    edited: np.ndarray | None = None  # the edit so far (``Byovla._edit_objects`` on)
    backgrounds: list[tuple[int, Region]] = dataclasses.field(default_factory=list)  # queued


@dataclasses.dataclass(frozen=True)
class SearchJob:
    """One background's colour search on a probe frame (``Byovla._next_search``)."""

    key: jax.Array
    region: Region
    tau: float


def _checked(wrappers, keys, frames, instructions) -> None:
    n = check_same_length(wrappers=wrappers, keys=keys, frames=frames, instructions=instructions)
    if len({id(w) for w in wrappers}) != n:
        raise ValueError("an episode appears twice in one step: each needs its own Byovla")
    for frame, text in zip(frames, instructions, strict=True):
        check_images(frame, name="frame", batched=False)
        check_instruction(text)


def _probe_groups(wrappers, flights) -> dict[tuple, list[int]]:
    """Episodes due a plain probe, by (policy, probe settings, thresholds): one batched call
    each (and one more for the group rule's rests)."""
    groups: dict[tuple, list[int]] = {}
    for i, (w, f) in enumerate(zip(wrappers, flights, strict=True)):
        if f.probing and w.batches_probe:
            taus = (w.config.tau("object"), w.config.tau("background"))
            groups.setdefault((id(w.policy), w.config.probe, taus), []).append(i)
    return groups


def _select_all(wrappers: Sequence[Byovla], flights: Sequence[FrameInFlight]) -> None:
    groups = _probe_groups(wrappers, flights)
    batched = {i for idx in groups.values() for i in idx}
    for i, (w, f) in enumerate(zip(wrappers, flights, strict=True)):
        if f.probing and i not in batched:
            w._select(f)
    for idx in groups.values():
        ws, fs = [wrappers[i] for i in idx], [flights[i] for i in idx]
        try:
            chosen = probe_select(
                ws[0].policy,
                [f.k_select for f in fs],
                [f.image for f in fs],
                [f.present for f in fs],
                [f.instruction for f in fs],
                ws[0].config,
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback, per episode
            for w, f in zip(ws, fs, strict=True):
                w._reject(f, err)
            continue
        for w, f, c in zip(ws, fs, chosen, strict=True):
            w._accept(f, c)


def _search_group(w: Byovla, f: FrameInFlight) -> tuple | None:
    """Searches that one ``search_batch`` call can run together: same editor type and
    settings, policy, instruction and probe settings (None: this editor searches alone)."""
    editor = w.background_editor
    if not hasattr(editor, "search_batch"):
        return None
    config = getattr(editor, "config", None)
    return (type(editor), config, id(w.policy), f.instruction, w.config.probe)


def _search_alone(w: Byovla, f: FrameInFlight, job: SearchJob) -> None:
    """One background's colour search on its own (the editor's call)."""
    try:
        out = w.background_editor(
            job.key, w.policy, f.edited, job.region.mask, f.instruction, tau=job.tau,
            probe=w.config.probe,
        )  # fmt: skip
    except Exception as err:  # noqa: BLE001 - documented robot fallback
        out = err
    w._searched(f, job, out)


def _search_all(wrappers, flights, jobs: list[tuple[int, SearchJob]]) -> None:
    """Runs one background search of each episode in ``jobs``: grouped (``_search_group``)
    into one ``search_batch`` each, the others one by one."""
    groups: dict[tuple, list[tuple[int, SearchJob]]] = {}
    for i, job in jobs:
        group = _search_group(wrappers[i], flights[i])
        if group is None:
            _search_alone(wrappers[i], flights[i], job)
        else:
            groups.setdefault(group, []).append((i, job))
    for members in groups.values():
        if len(members) == 1:  # alone: the editor's own call
            _search_alone(wrappers[members[0][0]], flights[members[0][0]], members[0][1])
            continue
        w0, f0 = wrappers[members[0][0]], flights[members[0][0]]
        try:
            outs = w0.background_editor.search_batch(
                [job.key for _, job in members],
                w0.policy,
                [flights[i].edited for i, _ in members],
                [job.region.mask for _, job in members],
                f0.instruction,
                [job.tau for _, job in members],
                w0.config.probe,
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback, per episode
            outs = [err] * len(members)
        for (i, job), out in zip(members, outs, strict=True):
            wrappers[i]._searched(flights[i], job, out)


def finish_all(wrappers, flights) -> list[tuple[np.ndarray, ProbeReport]]:
    """Every episode's frame edited with its decisions, and its report: the objects, then
    the backgrounds in order, the k-th colour search of every episode in one batch."""
    for w, f in zip(wrappers, flights, strict=True):
        w._edit_objects(f)
    while True:
        jobs = [(i, job) for i, (w, f) in enumerate(zip(wrappers, flights, strict=True))
                if (job := w._next_search(f)) is not None]  # fmt: skip
        if not jobs:
            break
        _search_all(wrappers, flights, jobs)
    return [w._close(f) for w, f in zip(wrappers, flights, strict=True)]


def edit_batch(
    wrappers: Sequence[Byovla],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
) -> list[tuple[np.ndarray, ProbeReport]]:
    """rho(o_t) of every episode: (edited frame, report) each; advances their frame indices."""
    _checked(wrappers, keys, frames, instructions)
    flights = [
        w._begin(k, frame, text, allow_probe=True)
        for w, k, frame, text in zip(wrappers, keys, frames, instructions, strict=True)
    ]
    _select_all(wrappers, flights)
    out = finish_all(wrappers, flights)
    for w in wrappers:
        w._step += 1
    return out


def act_batch(
    wrappers: Sequence[Byovla],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
    num_samples: int = 1,
) -> list[tuple[np.ndarray, np.ndarray, ProbeReport]]:
    """Every episode's step: (actions f32[K, T, A], edited frame, report); see the module
    docstring. Episode b's key is split into its edit and act keys as ``Byovla.act`` does."""
    num_samples = check_num_samples(num_samples)
    split = [tuple(jax.random.split(k)) for k in keys]  # unpacked: no indexing on device
    edits = edit_batch(wrappers, [s[0] for s in split], frames, instructions)
    actions: list[np.ndarray | None] = [None] * len(wrappers)
    by_policy: dict[int, list[int]] = {}
    for i, w in enumerate(wrappers):
        by_policy.setdefault(id(w.policy), []).append(i)
    for idx in by_policy.values():
        rows = sample_rows(
            wrappers[idx[0]].policy,
            [split[i][1] for i in idx],
            np.stack([edits[i][0] for i in idx]),
            [instructions[i] for i in idx],
            num_samples,
        )
        for i, row in zip(idx, rows, strict=True):
            actions[i] = row
    out = []
    for a, (edited, report) in zip(actions, edits, strict=True):
        if not np.all(np.isfinite(a)):
            report.notes.append("the policy returned non-finite actions on the edited image")
        out.append((a, edited, report))
    return out
