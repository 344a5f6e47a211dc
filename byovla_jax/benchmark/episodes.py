"""A batch of kitchenette episodes in closed loop: render, edit, act, execute, record.

    batch = EpisodeBatch(octo_policy, "evaluation", 0, "objects", [1, 3, 5], wrappers)
    records = batch.run(n_calls=15)      # [{trial, task, success, object_goal_cm, ...}]

Every call renders the B frames (each carrying its simulator state, ``render.frames``),
edits the running episodes' frames together, each with its own ``Byovla`` (``wrappers[b]``:
one batched step, ``step.edit_batch``), samples one
chunk for all B frames in one policy call (``Actor``: independent diffusion noise per
episode) and executes it open loop (``_execute``: a finished episode stays frozen). The
evaluation (``evaluation.run_cell``) runs one batch per task of a cell.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import xla
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render, trials
from byovla_jax.kitchenette.report import example_record
from byovla_jax.rng import named_key
from byovla_jax.step import edit_batch

# Batched simulation pieces (jitted once per batch shape)


def _frozen_where_done(done, new, old):
    """``old`` for the finished episodes of ``done`` [B], ``new`` for the others."""
    return jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), old, new)


@jax.jit
def _execute(states, chunks, done):
    """Executes chunks f32[B, T, 7] open loop; finished episodes stay frozen."""

    def body(carry, a):
        s, d = carry
        nxt = jax.vmap(env.step)(s, a)
        nxt = jax.tree.map(functools.partial(_frozen_where_done, d), nxt, s)
        d = d | jax.vmap(env.success)(nxt)
        return (nxt, d), None

    (states, done), _ = jax.lax.scan(body, (states, done), jnp.moveaxis(chunks, 1, 0))
    return states, done


class Actor:
    """One policy call for B frames with independent diffusion noise per episode."""

    def __init__(self, octo_policy, instruction: str):
        sampler = octo_policy.pure_sampler(instruction, 1)
        self.params = sampler.params
        self._fn = _vmapped_sampler(sampler.fn)

    def __call__(self, keys, images: np.ndarray) -> np.ndarray:
        """keys [B]: one per episode (its outcome never depends on its batch)."""
        return np.asarray(self._fn(self.params, keys, jnp.asarray(images)))  # [B, T, A]


@functools.cache
def _vmapped_sampler(fn):
    """Row b gets its own key: ``fn(params, keys[b], images[b][None])``; cached per ``fn``."""

    def one(params, key, image):
        return fn(params, key, image[None])[0, 0]

    return xla.jit(jax.vmap(one, in_axes=(None, 0, 0)))


class EpisodeBatch:
    """The trials ``idx`` (all of one task) of ``split`` and run ``seed`` in ``condition``,
    simulated together; ``wrappers``: one ``Byovla`` per episode, or None for the raw policy
    (``method`` names the example record).

    Keys: trial i's root key (``trials.trial_keys``) gives its policy stream
    (``named_key(root, "policy")``, folded with the policy call q) and its edit stream
    (``named_key(root, "edit")``, folded with q), as the removal analysis assumes
    (``removal.probe_key``).
    """

    def __init__(
        self, octo_policy, split: str, seed: int, condition: str, idx, wrappers=None, method=""
    ):
        tasks = {trials.trial_task(i) for i in idx}
        if len(tasks) != 1:
            raise ValueError(f"an episode batch holds the trials of one task, got tasks {tasks}")
        if wrappers is not None and len(wrappers) != len(idx):
            raise ValueError(f"{len(wrappers)} wrappers for {len(idx)} episodes")
        self.method, self.condition, self.idx, self.n = method, condition, list(idx), len(idx)
        self.size = (
            octo_policy.image_size[0] if hasattr(octo_policy, "image_size") else render.DEFAULT_SIZE
        )
        self.instruction = cat.INSTRUCTIONS[trials.trial_task(idx[0])]
        keys = trials.trial_keys(split, idx, seed)
        self.states = trials.trial_states(split, idx, seed, condition)
        self.done = jnp.zeros(self.n, bool)
        self.fallbacks = np.zeros(self.n, int)
        self.policy_keys = jax.vmap(lambda k: named_key(k, "policy"))(keys)
        self.edit_keys = [named_key(k, "edit") for k in keys]
        self.actor = Actor(octo_policy, self.instruction)
        self.wrappers = wrappers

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
            if bool(self.done.all()):  # every episode succeeded: skip the remaining calls
                if progress is not None:
                    progress.update(self.n * (n_calls - q - 1))
                break
        return self.records()

    def step(self, q: int, example: dict | None = None) -> None:
        """Policy call q: the frames (edited), one chunk per episode, executed open loop."""
        frames = self.frames(q, example)
        call_keys = jax.vmap(functools.partial(jax.random.fold_in, data=q))(self.policy_keys)
        chunks = self.actor(call_keys, frames)
        self.states, self.done = _execute(self.states, jnp.asarray(chunks), self.done)

    def frames(self, q: int, example: dict | None = None) -> np.ndarray:
        """uint8[B, H, W, 3]: the rendered frames of call q, the running episodes' edited
        together (``step.edit_batch``: their probes in one policy call, their colour searches
        in one per round)."""
        images, labels = map(np.asarray, render.render_batch(self.states, self.size))
        if self.wrappers is None:
            return images
        edited = images.copy()
        running = np.flatnonzero(~np.asarray(self.done))
        if not running.size:
            return edited
        frames = render.frames(self.states, images, labels)
        keys = [jax.random.fold_in(self.edit_keys[b], q) for b in running]
        out = edit_batch(
            [self.wrappers[b] for b in running],
            keys,
            [frames[b] for b in running],
            [self.instruction] * running.size,
        )
        for b, (image, report) in zip(running, out, strict=True):
            edited[b] = image
            self.fallbacks[b] += report.fallback is not None
            if example is not None and not example and report.probed and q == 0:
                example.update(
                    example_record(
                        self.method,
                        self.condition,
                        frames[b],
                        image,
                        report,
                        self.wrappers[b].localizer,
                        self.instruction,
                    )
                )
        return edited

    def records(self) -> list[dict]:
        """Per episode: trial, task, success, object-goal distance (cm), fallback frames."""
        final = jax.device_get(self.states)
        dist = trials.object_goal_distance(final)
        done = np.asarray(self.done)
        return [
            {
                "trial": i,
                "task": trials.trial_task(i),
                "success": bool(d),
                "object_goal_cm": round(float(x) * 100, 3),
                "fallback_frames": int(f),
            }
            for i, d, x, f in zip(self.idx, done, dist, self.fallbacks, strict=True)
        ]


def raw_states(octo_policy, split: str, seed: int, condition: str, idx, calls) -> dict:
    """{(trial, q): state}: the raw policy's state at the start of policy call q, for each
    call of ``calls`` and each trial of ``idx`` whose episode is still running then.

    The episodes are the evaluation's ``vla`` episodes (the same keys; an episode does not
    depend on the others of its batch), run to the last call asked for. States are host
    arrays, unbatched (``render.unbatch``).
    """
    calls = sorted({int(q) for q in calls})
    out: dict[tuple[int, int], env.State] = {}
    for task in range(len(cat.TASKS)):
        sub = [i for i in idx if trials.trial_task(i) == task]
        if not sub or not calls:
            continue
        batch = EpisodeBatch(octo_policy, split, seed, condition, sub)
        for q in range(calls[-1] + 1):
            if q in calls:
                host, done = jax.device_get(batch.states), np.asarray(batch.done)
                out.update(
                    {(i, q): render.unbatch(host, b) for b, i in enumerate(sub) if not done[b]}
                )
            if q == calls[-1] or bool(batch.done.all()):
                break
            batch.step(q)
    return out
