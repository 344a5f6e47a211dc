"""A batch of episodes in closed loop: render, edit, act, execute, record.

    environment = simulator.environment("evaluation", 0, "objects", [1, 3, 5], size)
    records = EpisodeBatch(policy, environment, wrappers).run(n_calls=15)
    # [{trial, success, ..., fallback_frames}]

Every policy call renders the B frames (``Environment.render``), edits the running
episodes' frames together, each with its own ``Byovla`` (``wrappers[b]``: one batched step,
``step.edit_batch``), samples one chunk for all B frames in one policy call (the one row
sampler, ``batched.sample_rows``: exactly B rows, each with its own key) and executes it
open loop (``Environment.step``: a finished episode stays frozen). The evaluation
(``benchmark.evaluation.run_cell``) runs one batch per instruction of a cell.

Keys (``benchmark.environment.trial_key``): policy call q of trial i draws its action noise
from ``trial_key(root_i, POLICY, q)`` and its BYOVLA step from ``trial_key(root_i, EDIT,
q)``, as the removal analysis assumes (``removal.probe_key``). ``step.act_batch`` would
split one key per episode into these two; the benchmark's trials keep the two streams of
their root key (the committed episodes drew them so), so the loop calls the batched step's
two halves, ``edit_batch`` and ``sample_rows``, itself.
"""

from __future__ import annotations

import numpy as np

from byovla_jax.batched import sample_rows
from byovla_jax.benchmark.environment import EDIT, POLICY, Environment, trial_keys
from byovla_jax.benchmark.report import example_record
from byovla_jax.step import edit_batch


class EpisodeBatch:
    """The B trials of ``environment`` in closed loop under ``policy``; ``wrappers``: one
    ``Byovla`` per episode (around ``policy``), or None for the raw policy (``method``
    and ``condition`` name the example record)."""

    def __init__(
        self, policy, environment: Environment, wrappers=None, method: str = "", condition=""
    ):
        self.env, self.policy, self.method, self.condition = environment, policy, method, condition
        self.n = len(environment.trials)
        if wrappers is not None and len(wrappers) != self.n:
            raise ValueError(f"{len(wrappers)} wrappers for {self.n} episodes")
        self.wrappers = wrappers
        self.fallbacks = np.zeros(self.n, int)

    def run(self, n_calls: int, progress=None, example: dict | None = None) -> list[dict]:
        """Runs up to ``n_calls`` policy calls (fewer once every episode succeeded).

        ``progress`` (a tqdm bar) advances by one per episode and call; ``example``, when an
        empty dict, receives the first probed first frame (``report.example_record``).
        Returns ``records()``.
        """
        for q in range(n_calls):
            self.step(q, example)
            if progress is not None:
                progress.update(self.n)
            if bool(np.asarray(self.env.done).all()):  # every episode succeeded
                if progress is not None:
                    progress.update(self.n * (n_calls - q - 1))
                break
        return self.records()

    def step(self, q: int, example: dict | None = None) -> None:
        """Policy call q: the frames (edited), one chunk per episode, executed open loop."""
        images = self.frames(q, example)
        keys = trial_keys(self.env.root_keys, POLICY, q)
        rows = sample_rows(  # f32[B, 1, T, A]: exactly B rows, one program per batch size,
            self.policy,  # vmapped even for one row (as every committed episode ran)
            keys,
            images,
            list(self.env.instructions),
            1,
            buckets=None,
            vmap_single=True,
        )
        self.env.step(rows[:, 0])

    def frames(self, q: int, example: dict | None = None) -> np.ndarray:
        """uint8[B, H, W, 3]: the rendered frames of call q, the running episodes' edited
        together (``step.edit_batch``: their probes in one policy call, their colour searches
        in one per round)."""
        images = self.env.render()
        if self.wrappers is None:
            return images
        running = np.flatnonzero(~np.asarray(self.env.done))
        if not running.size:
            return images.copy()
        frames = self.env.frames(images)
        keys = trial_keys(self.env.root_keys, EDIT, q)
        out = edit_batch(
            [self.wrappers[b] for b in running],
            [keys[b] for b in running],
            [frames[b] for b in running],
            [self.env.instructions[b] for b in running],
        )
        edited = images.copy()
        for b, (image, report) in zip(running, out, strict=True):
            edited[b] = image
            self.fallbacks[b] += report.fallback is not None
            if example is not None and not example and report.probed and q == 0:
                example.update(self._example(b, frames[b], image, report))
        return edited

    def _example(self, b: int, frame, edited, report) -> dict:
        """The example figure's record of episode b's probed first frame."""
        wrapper, instruction = self.wrappers[b], self.env.instructions[b]
        return example_record(
            self.method, self.condition, frame, edited, report, wrapper.localizer, instruction
        )

    def records(self) -> list[dict]:
        """Per episode: the environment's record (trial, success, ...) and its fallback
        frames (frames on which a BYOVLA stage failed and the policy saw unedited regions)."""
        return [
            {**r, "fallback_frames": int(f)}
            for r, f in zip(self.env.records(), self.fallbacks, strict=True)
        ]


def raw_states(policy, environment: Environment, calls) -> dict:
    """{(trial, q): state}: the raw policy's state at the start of policy call q, for each
    call of ``calls`` and each trial of ``environment`` whose episode is still running then.

    The episodes are the evaluation's raw-policy episodes (the same keys; an episode does
    not depend on the others of its batch), run to the last call asked for. States are the
    environment's host states (``Environment.states``).
    """
    calls = sorted({int(q) for q in calls})
    out: dict[tuple[int, int], object] = {}
    if not calls:
        return out
    batch = EpisodeBatch(policy, environment)
    for q in range(calls[-1] + 1):
        if q in calls:
            done = np.asarray(environment.done)
            states = environment.states()
            out.update({(i, q): states[b] for b, i in enumerate(environment.trials) if not done[b]})
        if q == calls[-1] or bool(np.asarray(environment.done).all()):
            break
        batch.step(q)
    return out
