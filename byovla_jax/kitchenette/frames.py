"""Kitchenette frames for offline sweeps: the ``"kitchenette"`` frame source."""

from __future__ import annotations

from collections.abc import Iterator

import jax
import ml_collections
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render
from byovla_jax.kitchenette.oracle import oracle_regions
from byovla_jax.sweep.frames import Frame
from byovla_jax.types import annotate


def kitchenette_frames(
    config: ml_collections.ConfigDict, *, shard_index: int = 0, num_shards: int = 1
) -> tuple[str, int | None, Iterator[Frame]]:
    """First frames of simulated episodes, each carrying its oracle regions (``regions``).

    Episode e uses task ``e % len(TASKS)``. With ``kitchenette.split`` empty its key is
    ``fold_in(key(kitchenette.seed), e)`` (split into scene and reset keys) and its scene
    is ``kitchenette.condition``'s. With a protocol split ("calibration", "screening", ...)
    the frame is that of the protocol's episode e of run ``seed`` in that split, as the
    evaluation resets it: the training distribution for "train" and "calibration"
    (``protocol.training_scene``), else ``condition``'s test scene. The frames are the same
    on every run.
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
    training = split in ("train", "calibration")
    name = f"kitchenette-{split}" if training else f"kitchenette-{k.condition}"
    if split and not training:
        name += f"-{split}"

    def scene_and_reset_keys(e: int):
        if split:
            key = protocol.episode_keys(split, [e], int(k.seed))[0]
            return key, key  # the base scene and the reset share the trial's root key
        return jax.random.split(jax.random.fold_in(jax.random.key(int(k.seed)), e))

    def frames() -> Iterator[Frame]:
        for e in range(shard_index, n, num_shards):
            k_scene, k_reset = scene_and_reset_keys(e)
            task = e % len(cat.TASKS)
            if training:
                scene = protocol.training_scene(k_scene, task)
            else:
                scene = protocol.sample_scene(k_scene, task, k.condition)
            state = env.reset(k_reset, scene)
            image, labels = render.render_with_labels(state, int(k.size))
            state = jax.device_get(state)
            regions = oracle_regions(state, int(k.size), label_map=np.asarray(labels))
            image = annotate(np.asarray(image), regions=regions)
            yield Frame(name, e, 0, image, cat.TASKS[task].instruction)

    return name, len(range(shard_index, n, num_shards)), frames()
