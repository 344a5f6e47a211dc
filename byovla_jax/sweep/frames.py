"""Where sweep frames come from: frame sources chosen by name (registry ``FRAME_SOURCES``).

A source is ``source(config, *, shard_index, num_shards) -> (dataset name, number of
episodes or None, iterator of Frame)``; it yields only the episodes with
``index % num_shards == shard_index`` (one share per host).

    "rlds"         frames of a TFDS RLDS dataset (``config.dataset``, ``config.frames``)
    "kitchenette"  first frames of simulated kitchenette episodes (``config.kitchenette``),
                   each carrying the oracle's task-irrelevant regions
                   (``byovla_jax.kitchenette.frames``).

A source that knows the regions of its frames attaches them to the image
(``types.annotate(image, regions=...)``); the sweep's ``"client_regions"`` localizer reads them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import cv2
import ml_collections
import numpy as np

from byovla_jax.data.rlds import RLDSDataset
from byovla_jax.registry import Registry


@dataclasses.dataclass
class Frame:
    """One frame to probe.

    ``image`` is uint8[H, W, 3]; a source that knows the frame's regions passes an
    ``AnnotatedFrame`` carrying them (``types.annotate(image, regions=...)``).
    """

    dataset: str
    episode: int
    step: int
    image: np.ndarray
    instruction: str


# name -> (config, *, shard_index, num_shards) -> (dataset name, episodes or None, frames)
FRAME_SOURCES: Registry = Registry(
    "frame source",
    {
        "rlds": "byovla_jax.sweep.frames:iter_frames",
        "kitchenette": "byovla_jax.kitchenette.frames:kitchenette_frames",
    },
)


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
