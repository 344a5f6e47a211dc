"""One BYOVLA step for many episodes at once: ``edit_batch`` and ``act_batch``.

    act_batch(wrappers, keys, frames, instructions, K) -> [(actions f32[K, T, A], edited, report)]

Each episode has its own ``Byovla`` (its localizer, decisions and frame index), its own key,
frame and instruction. The step runs the stages for all of them together:

    localize           each episode's localizer on its frame (``Byovla._begin``)
    select             the episodes due a probe whose selector is the plain probe, grouped by
                       policy and probe settings: every probe row of all of them (R_b + 1
                       per episode, padded to one bucket) in ONE jitted policy call
                       (``batched.run_probe_batch``); any other selector per episode
    edit               each episode's frame edited with its decisions (``Byovla._finish``)
    act                ONE policy call for the B edited frames, row b with its own key and
                       instruction (``batched.sample_rows``), grouped by policy

Episodes that are not probed this frame cost only their edit and their row of the act.
``Byovla.edit`` / ``Byovla.act`` are the B = 1 case of this code (one frame's probe and act
are the plain ``probe.run_probe`` and ``policy.sample_actions``). An episode's Deltas,
decisions and actions in a batch equal its own ``Byovla.act`` loop up to float rounding (the
rows of one vmapped program; about 1e-6 on a Delta), with its own key: common random
numbers within an episode, independent noise between episodes. The background colour
searches still run episode by episode. A failing batched probe falls back for every
episode of its group (each report says why); the other stages fail per episode.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import jax
import numpy as np

from byovla_jax.batched import check_same_length, run_probe_batch, sample_rows
from byovla_jax.selectors import probe_decisions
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


def _checked(wrappers, keys, frames, instructions) -> None:
    n = check_same_length(wrappers=wrappers, keys=keys, frames=frames, instructions=instructions)
    if len({id(w) for w in wrappers}) != n:
        raise ValueError("an episode appears twice in one step: each needs its own Byovla")
    for frame, text in zip(frames, instructions, strict=True):
        check_images(frame, name="frame", batched=False)
        check_instruction(text)


def _probe_groups(wrappers, flights) -> dict[tuple, list[int]]:
    """Episodes due a plain probe, by (policy, probe settings): one batched call each."""
    groups: dict[tuple, list[int]] = {}
    for i, (w, f) in enumerate(zip(wrappers, flights, strict=True)):
        if f.probing and w.batches_probe:
            groups.setdefault((id(w.policy), w.config.probe), []).append(i)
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
            results = run_probe_batch(
                ws[0].policy,
                [f.k_select for f in fs],
                [f.image for f in fs],
                [f.present for f in fs],
                [f.instruction for f in fs],
                ws[0].config.probe,
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback, per episode
            for w, f in zip(ws, fs, strict=True):
                w._reject(f, err)
            continue
        for w, f, result in zip(ws, fs, results, strict=True):
            w._accept(f, probe_decisions(f.present, result, w.config))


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
    out = [w._finish(f) for w, f in zip(wrappers, flights, strict=True)]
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
    split = [jax.random.split(k) for k in keys]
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
