"""The kitchenette's policy: a small Octo trained by behaviour cloning on expert demos.

Data flow:
  ``collect_demos``  vmapped expert rollouts (noisy execution, clean labels: the expert's
                     action at every visited state, so the data shows recoveries) ->
                     frames uint8[N, H, W, 3], action chunks f32[N, T, 7] + pad masks,
                     task ids.
  ``action_stats``   Octo-format dataset statistics (translations normalised, the
                     gripper dimension masked out as in Bridge's statistics).
  ``build_model``    an Octo from ``octo_config`` (primary camera only, window 1, a
                     tiny random frozen T5, a word-level tokenizer built offline).
  ``train``          optax AdamW on Octo's diffusion loss (the T5 stays frozen).
  ``save``           ``OctoModel.save`` + ``tokenizer/``: a checkpoint ``load_octo``
                     reads like any released Octo.

The loop, the model and the statistics are the project's trainer (``byovla_jax.training``);
this module holds the kitchenette's dataset and binds the trainer to it. The shipped
checkpoint (``SHIPPED_CHECKPOINT``) is reproduced by
``experiments/train_kitchenette_policy.py``.
"""

from __future__ import annotations

import functools
import json

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import paths
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, expert, protocol, render, trials
from byovla_jax.kitchenette.policy import DATASET_NAME, SHIPPED_CHECKPOINT, load_model  # noqa: F401 - re-exported
from byovla_jax.models.octo import OctoModel
from byovla_jax.rng import named_keys
from byovla_jax.training import loop
from byovla_jax.training import model as model_lib
from byovla_jax.training.loop import TrainResult, batch_indices, milestone_params, save  # noqa: F401 - re-exported
from byovla_jax.training.model import (  # noqa: F401 - re-exported
    TEXT_LENGTH,
    action_stats,
    normalize_actions,
    octo_config,
)


def build_tokenizer():
    """A word-level tokenizer over the task vocabulary (HF ``PreTrainedTokenizerFast``)."""
    return model_lib.word_tokenizer(
        {w for s in cat.INSTRUCTIONS for w in s.lower().split()}
        | {w for n in cat.OBJECT_NAMES for w in n.split()}
        | {"put", "the", "on", "in", "place", "move", "to", "into", "pick", "up"}
    )


# --------------------------------------------------------------------------------------
# Demonstrations


@functools.partial(jax.jit, static_argnames=("steps", "horizon", "size", "noise_std"))
def _demo_batch(keys, tasks, steps, horizon, size, noise_std):
    """Expert episodes: frames [B, T, H, W, 3], label chunks [B, T, h, 7], masks, success.

    Each episode's scene comes from the protocol's training distribution, drawn from the
    stream "scene" of its root key and reset with the stream "reset" (the shipped
    checkpoint's data; evaluation trials use the root key for both, ``trials.py``).
    """

    def one(key, task):
        k_scene, k_reset = trials.reset_keys(key, "streams")
        (k_noise,) = named_keys(key, "execution_noise")
        state = env.reset(k_reset, protocol.training_scene(k_scene, task))

        def body(s, k):
            label = expert.expert_action(k, s, 0.0)
            noisy = label.at[:3].add(noise_std * jax.random.normal(k, (3,)))
            return env.step(s, noisy), (render.render(s, size), label, env.success(s))

        final, (frames, labels, succ) = jax.lax.scan(body, state, jax.random.split(k_noise, steps))
        # Episode ends a few steps after first success (the rest is idle waiting).
        first = jnp.where(succ.any(), jnp.argmax(succ), steps)
        length = jnp.minimum(first + 3, steps)
        t = jnp.arange(steps)
        idx = jnp.minimum(t[:, None] + jnp.arange(horizon)[None], steps - 1)  # [T, h]
        chunks = labels[idx]  # [T, h, 7]
        chunk_mask = (t[:, None] + jnp.arange(horizon)[None]) < length
        return frames, chunks, chunk_mask, t < length, env.success(final)

    return jax.vmap(one)(keys, tasks)


def collect_demos(config: ml_collections.ConfigDict, batch: int = 32) -> dict:
    """Rolls out ``config.num_episodes`` noisy expert episodes (both tasks, alternating).

    Episode i uses the protocol's training seed ``episode_seed("train", i, config.seed)``,
    so the data is a function of the config alone (a resumed run sees the same data).

    Returns numpy arrays: ``images`` uint8[N, H, W, 3], ``actions`` f32[N, h, 7] (label
    chunks), ``action_mask`` bool[N, h], ``task`` int32[N], plus ``episode_success``.
    """
    out = {k: [] for k in ("images", "actions", "action_mask", "task")}
    succ = []
    n = config.num_episodes
    for start in tqdm(range(0, n, batch), desc="expert demos"):
        b = min(batch, n - start)
        idx = [min(i, n - 1) for i in range(start, start + batch)]  # pad the last batch
        keys = protocol.episode_keys("train", idx, config.seed)
        tasks = (jnp.asarray(idx) % len(cat.TASKS)).astype(jnp.int32)
        frames, chunks, cmask, valid, ok = jax.device_get(
            _demo_batch(
                keys,
                tasks,
                config.episode_steps,
                config.action_horizon,
                config.image_size,
                config.expert_noise,
            )
        )
        for i in range(b):
            v = valid[i]
            out["images"].append(frames[i][v])
            out["actions"].append(chunks[i][v])
            out["action_mask"].append(cmask[i][v])
            out["task"].append(np.full(v.sum(), int(tasks[i]), np.int32))
            succ.append(bool(ok[i]))
    data = {k: np.concatenate(v) for k, v in out.items()}
    data["episode_success"] = np.asarray(succ)
    return data


def cached_demos(config: ml_collections.ConfigDict, workdir=None) -> dict:
    """``collect_demos(config)``, cached as ``workdir/demos.npz`` (they depend on the config
    alone, so a resumed run reuses them); no cache without ``workdir``."""
    keys = ("images", "actions", "action_mask", "task", "episode_success")
    fields = ("seed", "num_episodes", "episode_steps", "expert_noise", "image_size")
    meta = json.dumps({k: config[k] for k in (*fields, "action_horizon")})
    cache = paths.local_path(workdir) / "demos.npz" if workdir is not None else None
    if cache is not None and cache.exists():
        with np.load(cache) as z:
            if str(z["meta"]) == meta:
                return {k: z[k] for k in keys}
    data = collect_demos(config)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, meta=meta, **data)
        tmp.replace(cache)
    return data


def train(
    key: jax.Array,
    model: OctoModel,
    data: dict,
    config: ml_collections.ConfigDict,
    progress: bool = True,
    workdir=None,
    resume: bool = False,
) -> TrainResult:
    """The trainer's ``train`` on kitchenette demos: task ids index ``cat.INSTRUCTIONS``, the
    statistics are the kitchenette's (see ``byovla_jax.training.loop.train``)."""
    return loop.train(
        key,
        model,
        data,
        config,
        instructions=cat.INSTRUCTIONS,
        dataset_name=DATASET_NAME,
        progress=progress,
        workdir=workdir,
        resume=resume,
    )


def build_model(
    key: jax.Array, config: ml_collections.ConfigDict, tokenizer, stats: dict
) -> OctoModel:
    """A freshly initialised kitchenette Octo (``byovla_jax.training.model.build_model``)."""
    return model_lib.build_model(key, config, tokenizer, stats, DATASET_NAME)
