"""Where sweep frames come from: frame sources chosen by name (registry ``FRAME_SOURCES``).

A source is ``source(config, *, shard_index, num_shards) -> (dataset name, number of
episodes or None, iterator of Frame)``; it yields only the episodes with
``index % num_shards == shard_index`` (one share per host).

    "rlds"         frames of a TFDS RLDS dataset (``config.dataset``, ``config.frames``)
    "kitchenette"  first frames of simulated kitchenette episodes (``config.kitchenette``),
                   each with the oracle's task-irrelevant regions attached, so a sweep
                   with ``localizer.name = "source"`` probes the simulator's true masks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import cv2
import jax
import ml_collections
import numpy as np

from byovla_jax.data.rlds import RLDSDataset
from byovla_jax.registry import Registry
from byovla_jax.types import Region


@dataclasses.dataclass
class Frame:
    """One frame to probe; ``regions`` is set by sources that know them (simulator truth)."""

    dataset: str
    episode: int
    step: int
    image: np.ndarray  # uint8[H, W, 3]
    instruction: str
    regions: list[Region] | None = None


# name -> (config, *, shard_index, num_shards) -> (dataset name, episodes or None, frames)
FRAME_SOURCES: Registry = Registry("frame source")


def select_steps(spec: str, num_steps: int) -> list[int]:
    """Steps of an episode picked by ``spec``: "first", "all", "every:N" or "0,5,9"."""
    spec = spec.strip()
    if spec == "first":
        return [0] if num_steps else []
    if spec == "all":
        return list(range(num_steps))
    if spec.startswith("every:"):
        n = int(spec.split(":", 1)[1])
        if n < 1:
            raise ValueError(f"frames 'every:N' needs N >= 1, got {spec!r}")
        return list(range(0, num_steps, n))
    try:
        steps = [int(s) for s in spec.split(",") if s.strip()]
    except ValueError:
        raise ValueError(
            f"frames must be 'first', 'all', 'every:N' or a list of steps like '0,5'; got {spec!r}"
        ) from None
    return [s for s in steps if 0 <= s < num_steps]


def iter_frames(
    config: ml_collections.ConfigDict, *, shard_index: int = 0, num_shards: int = 1
) -> tuple[str, int | None, Iterator[Frame]]:
    """(dataset name, number of episodes if known, frame iterator) from an RLDS dataset."""
    dc = config.dataset
    if not dc.data_dir:
        raise ValueError("config.dataset.data_dir is empty: point it at a TFDS RLDS folder")
    ds = RLDSDataset(dc.data_dir, dc.split, keys=[dc.image_key, dc.instruction_key])
    name = dc.name or ds.name
    stop = None if dc.stop < 0 else int(dc.stop)
    total = ds.num_episodes
    if total is not None:
        total = max(0, min(total, stop if stop is not None else total) - int(dc.start))
        total = len(range(shard_index, total, num_shards))
    image_key = dc.image_key.removeprefix("steps/")
    text_key = dc.instruction_key.removeprefix("steps/")

    def frames() -> Iterator[Frame]:
        for ep in ds.episodes(
            start=int(dc.start), stop=stop, shard_index=shard_index, num_shards=num_shards
        ):
            images = ep.steps[image_key]
            texts = ep.steps[text_key]
            for s in select_steps(config.frames, len(images)):
                img = images[s]
                if config.image_size:
                    size = int(config.image_size)
                    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_LINEAR)
                yield Frame(name, ep.index, s, np.ascontiguousarray(img), str(texts[s]))

    return name, total, frames()


def kitchenette_frames(
    config: ml_collections.ConfigDict, *, shard_index: int = 0, num_shards: int = 1
) -> tuple[str, int | None, Iterator[Frame]]:
    """First frames of simulated episodes with their oracle regions.

    Episode e uses task ``e % len(TASKS)``. With ``kitchenette.split`` empty its key is
    ``fold_in(key(kitchenette.seed), e)`` (split into scene and reset keys) and its scene
    is ``kitchenette.condition``'s. With a protocol split ("calibration", "screening", ...)
    the frame is that of the protocol's episode e of run ``seed`` in that split, as the
    evaluation resets it: the training distribution for "train" and "calibration"
    (``protocol.training_scene``), else ``condition``'s test scene. The frames are the same
    on every run.
    """
    from byovla_jax.sim import catalogue as cat
    from byovla_jax.sim import env, protocol, render
    from byovla_jax.sim.oracle import oracle_regions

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
            yield Frame(name, e, 0, np.asarray(image), cat.TASKS[task].instruction, regions)

    return name, len(range(shard_index, n, num_shards)), frames()
