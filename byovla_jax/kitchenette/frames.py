"""Kitchenette frames for offline sweeps: the ``"kitchenette"`` frame source."""

from __future__ import annotations

from collections.abc import Iterator

import jax
import ml_collections
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render, trials
from byovla_jax.kitchenette.oracle import oracle_regions
from byovla_jax.sweep.frames import Frame
from byovla_jax.types import annotate

# The splits whose frames come from the training distribution (``protocol.training_scene``).
TRAINING_SPLITS = ("train", "calibration")


def seeded_state(seed: int, episode: int, condition: str) -> env.State:
    """Frame source episode ``episode`` with no protocol split: not a protocol trial.

    Its root key is ``fold_in(key(seed), episode)``, with the key layout ``"split"``
    (``trials.reset_keys``; the protocol's trials use the layout ``"trial"``); the scene is
    ``condition``'s. Task ``episode % len(TASKS)``.
    """
    root = jax.random.fold_in(jax.random.key(int(seed)), episode)
    k_scene, k_reset = trials.reset_keys(root, "split")
    task = trials.trial_task(episode)
    return env.reset(k_reset, trials.episode_scene(k_scene, task, condition))


def source_state(split: str, seed: int, episode: int, condition: str) -> env.State:
    """The state at reset of the frame source's episode ``episode`` (``kitchenette_frames``)."""
    if not split:
        return seeded_state(seed, episode, condition)
    kind = trials.TRAINING if split in TRAINING_SPLITS else condition
    return trials.trial_state(split, episode, seed, kind)


def kitchenette_frames(
    config: ml_collections.ConfigDict, *, shard_index: int = 0, num_shards: int = 1
) -> tuple[str, int | None, Iterator[Frame]]:
    """First frames of simulated episodes, each carrying its oracle regions (``regions``).

    Episode e uses task ``e % len(TASKS)``. With ``kitchenette.split`` empty its state is
    ``seeded_state(kitchenette.seed, e, kitchenette.condition)``. With a protocol split
    ("calibration", "screening", ...) it is the protocol's trial e of run ``seed`` in that
    split, as the evaluation resets it (``trials.trial_state``): the training distribution
    for "train" and "calibration" (``protocol.training_scene``), else ``condition``'s test
    scene. The frames are the same on every run.
    """
    k = config.kitchenette
    n = int(k.num_episodes)
    if n < 1:
        raise ValueError(f"kitchenette.num_episodes must be >= 1, got {n}")
    split = str(k.get("split", "") or "")
    if split and split not in protocol.SEED_RANGES:
        raise ValueError(
            f"unknown kitchenette.split {split!r}; known: '', {', '.join(protocol.SEED_RANGES)}"
        )
    training = split in TRAINING_SPLITS
    name = f"kitchenette-{split}" if training else f"kitchenette-{k.condition}"
    if split and not training:
        name += f"-{split}"

    def frames() -> Iterator[Frame]:
        for e in range(shard_index, n, num_shards):
            state = source_state(split, int(k.seed), e, k.condition)
            image, labels = render.render_with_labels(state, int(k.size))
            state = jax.device_get(state)
            regions = oracle_regions(state, int(k.size), label_map=np.asarray(labels))
            image = annotate(np.asarray(image), regions=regions)
            instruction = cat.TASKS[trials.trial_task(e)].instruction
            yield Frame(name, e, 0, image, instruction)

    return name, len(range(shard_index, n, num_shards)), frames()
